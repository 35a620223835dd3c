"""Command line: ``python -m designkit recommend ...``, ``python -m designkit report ... --out FILE``,
``python -m designkit select`` and ``python -m designkit adaptive SWEEP --budget N --batch-dir DIR`` (an
initial sweep, then the acquisition rule's batches: :mod:`designkit.adaptive`); ``python -m designkit
initial-design --other-phis 20,25,35 --scaling holds --out FILE`` writes release v1's initial sweep.

Exit status: 0 on success (and after a ``--dry-run`` plan), 2 on invalid input (an argument out of range, a
release or store that cannot be read), 3 when ``--on-outside raise`` refuses a query outside the sampled region,
130 on Ctrl-C (fresh runs that finished are kept; the same command resumes).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path


def _ask(args):
    from . import recommend_slit

    retained = None if args.retained is None else tuple(args.retained)
    return recommend_slit(args.r_star, args.theta, args.phi, objective=args.objective, probability=args.probability,
                          holding=args.holding, retained=retained, E_K_level=args.ek_level,
                          on_outside=args.on_outside, release=args.release, root=args.root, fidelity=args.fidelity,
                          workers=args.workers, progress=True, dry_run=args.dry_run)  # on stderr: stdout keeps --json's


def _recommend(args) -> int:
    from .report import answer_text

    rec = _ask(args)
    if args.json:
        print(json.dumps(rec.to_dict(), indent=1))
        return 0
    print("\n".join(answer_text(rec)))
    return 0


def _report(args) -> int:
    from .report import REPORT_SUFFIXES, answer_text, write_report
    from .surrogate import load_surrogate

    out = Path(args.out)
    if out.suffix.lower() not in REPORT_SUFFIXES or out.is_dir() or not out.parent.is_dir():
        print(f"error: --out {args.out}: name a .png or .html file in an existing folder", file=sys.stderr)
        return 2
    rec = _ask(args)
    surrogate = load_surrogate(rec.release, root=rec.store)
    try:
        write_report(rec, surrogate, out)
    except OSError as exc:
        print(f"error: --out {args.out}: cannot write the report ({exc.strerror or exc})", file=sys.stderr)
        return 2
    print("\n".join(answer_text(rec)))
    print(f"report written to {out}")
    return 0


def _select(args) -> int:
    import pandas as pd

    from .data import training_table
    from .selection import choice_lines, choose_families, compare_families, families_in_use, reliability_of_choice
    from .stores import locate

    if args.out is not None:  # refused before the cross-validation, which takes a while
        out = Path(args.out)
        if out.is_dir() or not out.parent.is_dir():
            what = "is a folder" if out.is_dir() else f"is in {out.parent}, which is not a folder"
            print(f"error: --out {args.out}: {what}; name a CSV file in an existing folder", file=sys.stderr)
            return 2
    located = locate(args.release, args.root)
    table = training_table(located.release, root=located.root)
    kept: dict = {}
    scores = compare_families(table, keep=kept)
    with pd.option_context("display.width", 160, "display.max_columns", 20):
        print(f"release {located.release} of store {located.root} ({located.origin}): {len(table)} barrier runs, "
              f"{table['theta_over_phi'].round(6).nunique()} slopes; leave-one-theta/phi-out cross-validation")
        print(scores.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    if args.out:  # written before the choice, so that nothing computed is lost to it
        try:
            scores.to_csv(args.out, index=False)
        except OSError as exc:
            print(f"error: --out {args.out}: cannot write the table ({exc.strerror or exc})", file=sys.stderr)
            return 2
    choice = choose_families(scores)
    for line in choice_lines(choice):
        print(line)
    if "mechanism" in choice:
        print("reliability of the chosen mechanism probabilities, leave-one-theta/phi-out (per confidence bin: "
              "mean top-class probability and the frequency of that letter):")
        print(reliability_of_choice(table, choice, kept).round(3).to_string(index=False))
    print(families_in_use())
    return 0


def _path(text: str) -> str:
    """A path argument: refused when empty (it would be the current folder) or holding a NUL character."""
    if not text or "\0" in text:
        raise argparse.ArgumentTypeError(f"must be a path (non-empty, without NUL characters), got {text!r}")
    return text


def _query_arguments(p) -> None:
    from dem.constitutive import max_repose_angle, repose_angle_range

    from .common import FRACTION_CLIP
    from .recommend import FRESH_RUN_FIDELITIES, OBJECTIVE_DEFAULTS, OBJECTIVES, ON_OUTSIDE

    d = OBJECTIVE_DEFAULTS
    heaps_lo, heaps_hi = repose_angle_range("heaps")
    p.add_argument("--r-star", type=float, required=True,
                   help="radius of the smallest boulder to stop [m], 0.01 to 10 (required)")
    p.add_argument("--theta", type=float, required=True, help="channel slope [deg], 0 <= theta < 90 (required)")
    p.add_argument("--phi", type=float, required=True,
                   help=f"angle of repose of the material [deg] (required), inside the range of the material map "
                        f"of the release answering: this engine's heaps for physics 4, {heaps_lo:.2f}-{heaps_hi:.2f}; "
                        f"the article's Eq. 6 for physics 2 and 3, up to {max_repose_angle('eq6'):.2f}")
    p.add_argument("--objective", default="progressive", choices=OBJECTIVES,
                   help="design objective, each a rule with the parameters below (default progressive)")
    p.add_argument("--probability", type=float, default=None,
                   help=f"full_retention: least probability [-] that an opening stops the boulders, 0 < p <= 1 "
                        f"(default {d['full_retention']['probability']})")
    p.add_argument("--holding", type=float, default=None,
                   help=f"full_retention: least E_m [-] of a delayed clog (P or B) that counts as stopping them, "
                        f"0 to 1; the models predict at most {1 - FRACTION_CLIP:g} "
                        f"(default {d['full_retention']['holding']})")
    p.add_argument("--retained", type=float, nargs=2, metavar=("LOW", "HIGH"), default=None,
                   help=f"progressive: range of E_m [-] of an opening that keeps filtering, 0 <= LOW < HIGH <= 1 "
                        f"(default {d['progressive']['retained'][0]} {d['progressive']['retained'][1]})")
    p.add_argument("--ek-level", type=float, default=None,
                   help=f"energy_breaking: least E_K [-], 0 to 1; the models predict at most {1 - FRACTION_CLIP:g} "
                        f"(default {d['energy_breaking']['E_K_level']})")
    p.add_argument("--on-outside", default="simulate", choices=ON_OUTSIDE,
                   help="outside the sampled region: simulate (print the plan, run the DEM in a user store, then "
                        "answer) or raise (refuse) (default simulate)")
    p.add_argument("--dry-run", action="store_true",
                   help="outside the sampled region, print the plan of fresh runs (openings, seeds, estimated "
                        "wall time) and stop (default off)")
    p.add_argument("--fidelity", default="quick", choices=FRESH_RUN_FIDELITIES,
                   help="DEM preset of fresh runs, one the fidelity study accepted (default quick)")
    p.add_argument("--workers", type=int, default=None,
                   help="processes for fresh runs, >= 0, 0 runs in this process (default: one per CPU)")
    p.add_argument("--release", default=None,
                   help="database release (default: the newest shipped one, or the newest of --root that fresh "
                        "runs did not make; a release of the user store is read when named)")
    p.add_argument("--root", type=_path, default=None,
                   help="store folder to answer from and to store fresh runs in (default: answer from the "
                        "shipped store, store fresh runs in ~/.cache/slitdam/user_store)")


def _parser():
    import dem
    from dem.constitutive import repose_angle_range
    from dem.scenes.presets import SLIT_DAM_PRESETS
    from dem.scenes.slit_dam import MATERIAL_MAP_OF_PHYSICS

    phi_range = "; ".join(f"physics {v}: {lo:.2f} < phi <= {hi:.2f}"
                          for v, (lo, hi) in ((v, repose_angle_range(m)) for v, m in
                                              sorted(MATERIAL_MAP_OF_PHYSICS.items())))
    parser = argparse.ArgumentParser(prog="python -m designkit", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("recommend", help="recommended slit band for a boulder radius, slope and material")
    _query_arguments(rec)
    rec.add_argument("--json", action="store_true", help="print the result as JSON (default: text)")
    rep = sub.add_parser("report", help="the recommendation as one figure (.png) or page (.html)")
    _query_arguments(rep)
    rep.add_argument("--out", type=_path, required=True, help="the report file, .png or .html (required)")
    sel = sub.add_parser("select", help="cross-validated scores of the model families")
    sel.add_argument("--release", default=None, help="database release (default as for recommend)")
    sel.add_argument("--root", type=_path, default=None, help="store folder (default: the shipped store)")
    sel.add_argument("--out", type=_path, default=None, help="also write the table to this CSV file (default: none)")
    ada = sub.add_parser("adaptive", help="run an initial sweep, then batches placed by the acquisition rule")
    ada.add_argument("sweep", type=_path, help="the initial design, a sweep file (database.sweep) (required)")
    ada.add_argument("--budget", type=int, required=True, help="barrier runs in all, >= 1 (required)")
    ada.add_argument("--batch-dir", type=_path, required=True,
                     help="folder of the batch files, the campaign's record (required)")
    ada.add_argument("--max-batches", type=int, default=None,
                     help="stop after this many batches, >= 0 (default: no limit: until done or the budget is spent)")
    ada.add_argument("--root", type=_path, default=None, help="store folder (default: the repository's store)")
    where = ada.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None,
                       help="local processes, >= 0, 0 runs in this process (default: one per CPU)")
    where.add_argument("--scheduler", default=None,
                       help="address of a running Dask scheduler, e.g. tcp://host:8786 (default: none, local "
                            "processes)")
    ada.add_argument("--work-dir", type=_path, default=None,
                     help="keep each run's folder (and its checkpoints) here (default: temporary folders)")
    ini = sub.add_parser("initial-design",
                         help="write release v1's initial design (designkit.adaptive.initial_design) as a sweep file")
    ini.add_argument("--other-phis", required=True,
                     help=f"the angles of repose [deg] sampled beside --main-phi, comma-separated, each in the range "
                          f"of the material map of the runs' physics ({phi_range}) (required)")
    ini.add_argument("--scaling", required=True, choices=("holds", "refuted", "not-shown"),
                     help="the phi study's theta/phi claim: holds samples the other phi on the sparse grid, "
                          "refuted or not-shown on the full one (required)")
    ini.add_argument("--main-phi", type=float, default=30.0,
                     help="the fully sampled angle of repose [deg], in the same range (default 30)")
    ini.add_argument("--fidelity", default="quick", choices=sorted(SLIT_DAM_PRESETS),
                     help="the DEM preset of the campaign (default quick)")
    ini.add_argument("--physics-version", type=int, default=None, choices=sorted(MATERIAL_MAP_OF_PHYSICS),
                     help=f"physics version of the runs (default: this engine's, {dem.PHYSICS_VERSION})")
    ini.add_argument("--name", default="v1",
                     help="the sweep's name, a string, also the prefix of its batch files (default v1)")
    ini.add_argument("--out", type=_path, required=True, help="the sweep file to write; never overwritten (required)")
    return parser


def _initial_design(args) -> int:
    import dem
    from database.sweep import parse_sweep
    from dem.constitutive import repose_angle_range
    from dem.scenes.slit_dam import MATERIAL_MAP_OF_PHYSICS

    from .adaptive import initial_design, sweep_text

    try:
        others = [float(v) for v in args.other_phis.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"--other-phis: comma-separated angles [deg], got {args.other_phis!r}") from None
    out = Path(args.out)
    if out.exists():
        raise ValueError(f"--out: {out} exists; a campaign's initial design is never overwritten")
    physics = dem.PHYSICS_VERSION if args.physics_version is None else args.physics_version
    if physics not in MATERIAL_MAP_OF_PHYSICS:
        raise ValueError(f"--physics-version: one of {sorted(MATERIAL_MAP_OF_PHYSICS)}, got {physics}")
    lo, hi = repose_angle_range(MATERIAL_MAP_OF_PHYSICS[physics])
    outside = [p for p in [args.main_phi] + others if not lo < p <= hi]
    if outside:
        raise ValueError(f"--other-phis/--main-phi: {', '.join(f'{p:g}' for p in outside)} deg outside the range of "
                         f"physics {physics}'s material map ({MATERIAL_MAP_OF_PHYSICS[physics]}), "
                         f"{lo:.2f} < phi <= {hi:.2f} deg")
    design = initial_design(others, scaling_holds=args.scaling == "holds", main_phi=args.main_phi,
                            fidelity=args.fidelity, name=args.name)
    command = (f"python -m designkit initial-design --other-phis {args.other_phis} --scaling {args.scaling} "
               f"--main-phi {args.main_phi:g} --fidelity {args.fidelity} --physics-version {physics} "
               f"--name {args.name} --out {out.as_posix()}")
    comment = (f"Initial design of release {args.name} (designkit.adaptive.initial_design), written by\n  {command}\n"
               f"phi study's theta/phi claim: {args.scaling}; {len(design.points)} barrier runs, each (theta, phi) "
               f"with its undisturbed runs.")
    text = sweep_text(args.name, args.fidelity, design.points, physics, comment=comment)
    parse_sweep(text, source=str(out))  # refuse before writing what the runner would refuse
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "x", encoding="utf-8") as fh:
        fh.write(text)
    print(f"wrote {out}: {len(design.points)} barrier runs at phi = "
          f"{', '.join(f'{p:g}' for p in [args.main_phi] + others)} deg, physics {physics}, preset {args.fidelity}")
    return 0


def _adaptive(args) -> int:
    from .adaptive import adaptive_campaign

    report = adaptive_campaign(args.sweep, budget=args.budget, batch_dir=args.batch_dir, root=args.root,
                               max_batches=args.max_batches, workers=args.workers, scheduler=args.scheduler,
                               work_dir=args.work_dir)
    print(f"{len(report.batches)} sweep(s) run ({', '.join(Path(b).name for b in report.batches)}); "
          f"{report.barrier_runs} barrier runs; ended: {report.ended_by}")
    return 0


def main(argv=None) -> int:
    import database

    from .recommend import DryRun, FreshRunsInterrupted, OutsideSampledRegion

    args = _parser().parse_args(argv)
    said = logging.StreamHandler(sys.stderr)  # what a load fits instead of reading it from the caches
    said.setFormatter(logging.Formatter("designkit: %(message)s"))
    log = logging.getLogger("designkit")
    level = log.level
    log.addHandler(said)
    log.setLevel(logging.INFO)
    try:
        return {"recommend": _recommend, "report": _report, "select": _select,
                "adaptive": _adaptive, "initial-design": _initial_design}[args.command](args)
    except DryRun as exc:
        print(f"{exc}", file=sys.stderr)
        return 0
    except OutsideSampledRegion as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    except (ValueError, database.ReleaseError, database.SchemaVersionError) as exc:
        # invalid input, named in the message; a release that cannot be found, read or joined; a store of
        # another schema version
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except FreshRunsInterrupted as exc:
        print(f"\n{exc}\nto resume, run the same command again: {' '.join(['python -m designkit'] + _argv(argv))}",
              file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("\ninterrupted", file=sys.stderr)
        return 130
    finally:
        log.removeHandler(said)
        log.setLevel(level)


def _argv(argv) -> list[str]:
    import shlex

    return [shlex.quote(a) for a in (sys.argv[1:] if argv is None else list(argv))]


if __name__ == "__main__":
    sys.exit(main())
