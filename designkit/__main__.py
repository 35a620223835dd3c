"""Command line: ``python -m designkit recommend ...`` and ``python -m designkit select``.

Exit status: 0 on success, 2 on invalid input (an argument out of range, a release or store that cannot be
read), 3 when ``--on-outside raise`` refuses a query outside the sampled region, 130 on Ctrl-C (fresh runs
that finished are kept; the same command resumes).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _recommend(args) -> int:
    from . import recommend_slit

    rec = recommend_slit(args.r_star, args.theta, args.phi, objective=args.objective, on_outside=args.on_outside,
                         threshold=args.threshold, release=args.release, root=args.root, fidelity=args.fidelity,
                         workers=args.workers, progress=not args.json)
    if args.json:
        print(json.dumps(rec.to_dict(), indent=1))
        return 0
    lo, hi = rec.E_m_interval
    klo, khi = rec.E_K_interval
    print(f"Slit for boulders of r* = {rec.r_star:g} m and larger, theta = {rec.theta:g} deg, phi = {rec.phi:g} deg, "
          f"objective {rec.objective}:")
    print(f"  S = {rec.s_min:.3g} to {rec.s_max:.3g} m   (S/r* = {rec.s_over_r_min:.3g} to {rec.s_over_r_max:.3g})")
    print(f"  mechanism {rec.mechanism} with probability {rec.probability:.2f}")
    print(f"  E_m = {rec.E_m:.2f} (90 % interval {lo:.2f} to {hi:.2f}), "
          f"E_K = {rec.E_K:.2f} (90 % interval {klo:.2f} to {khi:.2f})")
    data = "the shipped database" if rec.origin == "shipped" else "your own runs"
    how = "fresh DEM runs made now and " if rec.source == "dem" else ""
    print(f"  source: {how}{data}, release {rec.release} of store {rec.store}")
    for line in rec.warnings:
        print(f"  warning: {line}")
    return 0


def _select(args) -> int:
    import pandas as pd

    from .data import training_table
    from .selection import compare_families
    from .stores import locate

    if args.out is not None:  # refused before the cross-validation, which takes a while
        out = Path(args.out)
        if out.is_dir() or not out.parent.is_dir():
            what = "is a folder" if out.is_dir() else f"is in {out.parent}, which is not a folder"
            print(f"error: --out {args.out}: {what}; name a CSV file in an existing folder", file=sys.stderr)
            return 2
    located = locate(args.release, args.root)
    table = training_table(located.release, root=located.root)
    scores = compare_families(table)
    with pd.option_context("display.width", 160, "display.max_columns", 20):
        print(f"release {located.release} of store {located.root} ({located.origin}): {len(table)} barrier runs, "
              f"{table['theta_over_phi'].round(6).nunique()} slopes; leave-one-theta/phi-out cross-validation")
        print(scores.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    if args.out:
        try:
            scores.to_csv(args.out, index=False)
        except OSError as exc:
            print(f"error: --out {args.out}: cannot write the table ({exc.strerror or exc})", file=sys.stderr)
            return 2
    return 0


def _path(text: str) -> str:
    """A path argument: refused when empty (it would be the current folder) or holding a NUL character."""
    if not text or "\0" in text:
        raise argparse.ArgumentTypeError(f"must be a path (non-empty, without NUL characters), got {text!r}")
    return text


def _parser():
    from .recommend import FRESH_RUN_FIDELITIES, OBJECTIVES, ON_OUTSIDE

    parser = argparse.ArgumentParser(prog="python -m designkit", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("recommend", help="recommended slit band for a boulder radius, slope and material")
    rec.add_argument("--r-star", type=float, required=True,
                     help="radius of the smallest boulder to stop [m], 0.01 to 10")
    rec.add_argument("--theta", type=float, required=True, help="channel slope [deg], 0 <= theta < 90")
    rec.add_argument("--phi", type=float, required=True,
                     help="angle of repose of the material [deg], 0 < phi <= 35.95 (article Eq. 6)")
    rec.add_argument("--objective", default="progressive", choices=OBJECTIVES)
    rec.add_argument("--threshold", type=float, default=0.5,
                     help="probability the mechanism needs over the band, 0 < threshold < 1 (default 0.5)")
    rec.add_argument("--on-outside", default="simulate", choices=ON_OUTSIDE,
                     help="simulate (fresh DEM runs in a user store, then answer) or raise (refuse) outside the "
                          "sampled region")
    rec.add_argument("--fidelity", default="quick", choices=FRESH_RUN_FIDELITIES,
                     help="DEM preset of fresh runs, one the fidelity study accepted (default quick)")
    rec.add_argument("--workers", type=int, default=None, help="processes for fresh runs (default: CPU count)")
    rec.add_argument("--release", default=None,
                     help="database release (default: the newest shipped one, or the newest of --root that fresh "
                          "runs did not make; a release of the user store is read when named)")
    rec.add_argument("--root", type=_path, default=None,
                     help="store folder to answer from and to store fresh runs in (default: answer from the "
                          "shipped store, store fresh runs in ~/.cache/slitdam/user_store)")
    rec.add_argument("--json", action="store_true", help="print the result as JSON")
    sel = sub.add_parser("select", help="cross-validated scores of the model families")
    sel.add_argument("--release", default=None, help="database release (default as for recommend)")
    sel.add_argument("--root", type=_path, default=None, help="store folder (default: the shipped store)")
    sel.add_argument("--out", type=_path, default=None, help="also write the table to this CSV file")
    return parser


def main(argv=None) -> int:
    import database

    from .recommend import FreshRunsInterrupted, OutsideSampledRegion

    args = _parser().parse_args(argv)
    try:
        return _recommend(args) if args.command == "recommend" else _select(args)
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


def _argv(argv) -> list[str]:
    import shlex

    return [shlex.quote(a) for a in (sys.argv[1:] if argv is None else list(argv))]


if __name__ == "__main__":
    sys.exit(main())
