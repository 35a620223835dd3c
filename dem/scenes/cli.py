"""The command line of the scenes (``python -m dem``): ``python -m dem run slit-dam --theta 35 --phi 30 --s-over-r 6 --out DIR``.

Also ``python -m dem run heap --D 0.005 --out DIR`` (heap formation, SPEC 2a) and
``python -m dem run triaxial --mu-s 0.5 --mu-r 0.05 --out DIR`` (triaxial test, SPEC 2b).

Writes ``DIR/result.json`` (every measurement, all settings, provenance) and the time series beside it. A
barrier run also runs (or reuses) its undisturbed reference in ``DIR/undisturbed``. Ctrl-C writes a checkpoint
that ``--resume DIR`` continues.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys

from .. import constitutive
from ..constitutive import MATERIAL_MAPS, friction_from_repose_angle


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def _threads(text: str) -> int:
    from ..simulation import check_threads
    value = _positive_int(text)
    try:
        check_threads(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).replace("threads must be", "must be")) from None
    return value


def _positive_time(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite time > 0 [s], got {text!r}")
    return value


def _warn_without_checkpoint(folder) -> None:
    from pathlib import Path

    from .runner import CHECKPOINT
    # a barrier run stopped during its undisturbed reference has the checkpoint in undisturbed/
    if not any((Path(folder) / sub / CHECKPOINT).exists() for sub in (".", "undisturbed")):
        print(f"note: no checkpoint in {folder}: the run starts from the beginning", file=sys.stderr)


def _run(args, make_params, run, summary_keys) -> int:
    """The part every scene's subcommand shares: output folder, parameters, the run, its summary and exit code
    (0 ok, 1 the run failed, 2 bad input or a folder that cannot be used, 130 interrupted)."""
    from .runner import CheckpointMismatch, Interrupted, RunSetupError
    out = args.resume or args.out
    if out is None:
        print("error: --out DIR (or --resume DIR) is required", file=sys.stderr)
        return 2
    if args.resume is not None:
        _warn_without_checkpoint(args.resume)
    try:
        params = make_params()
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        result = run(params, out, threads=args.threads, progress=not args.no_progress, max_steps=args.max_steps,
                     resume=args.resume is not None)
    except Interrupted as exc:
        print(str(exc), file=sys.stderr)
        return 130
    except CheckpointMismatch as exc:  # nothing was run or overwritten
        print(f"error: {exc} (repeat the original run's options with --resume)", file=sys.stderr)
        return 2
    except RunSetupError as exc:  # the folder or its checkpoint cannot be used; nothing was run or overwritten
        print(f"error: {exc}", file=sys.stderr)
        return 2
    summary = {k: result.get(k) for k in summary_keys}
    if summary.get("wall_seconds"):
        summary["particle_steps_per_second"] = summary["particle_steps"] / summary["wall_seconds"]
    print(json.dumps({k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in summary.items()},
                     indent=1))
    for warning in result.get("warnings") or []:
        print(f"warning: {warning}", file=sys.stderr)
    print(f"written: {out}/result.json")
    return 0 if result["status"] == "ok" else 1


def _slit_dam(args) -> int:
    from .slit_dam import SlitDamParameters, run_slit_dam
    overrides = {k: v for k, v in {"dt": args.dt, "max_time": args.max_time, "n_grains": args.n_grains}.items()
                 if v is not None}

    def params():
        friction = {}
        if args.material_map is not None and args.material_map != constitutive.DEFAULT_MATERIAL_MAP:
            # another map than the scene's own: its friction for this phi, given explicitly
            friction["mu_s"], friction["mu_r"] = friction_from_repose_angle(args.phi, args.material_map)
        return SlitDamParameters(theta=args.theta, phi=args.phi, s_over_r=args.s_over_r, seed=args.seed,
                                 fidelity=args.fidelity, no_barrier=args.no_barrier, **overrides, **friction)

    def run(params, out, **kw):
        return run_slit_dam(params, out, vtk_every=args.vtk_every, **kw)

    return _run(args, params, run,
                ["status", "ended_by", "mechanism", "E_m", "E_K", "v_f", "h_f", "Fr", "t0", "m_tot", "m_stop",
                 "m_base", "wall_seconds", "particle_steps", "error"])


def _heap(args) -> int:
    from .heap import HeapParameters, production_heap_parameters, run_heap
    overrides = {k: v for k, v in {"mu_s": args.mu_s, "mu_r": args.mu_r, "k_n": args.k_n, "n_grains": args.n_grains,
                                   "thickness_in_D": args.thickness_in_d, "max_time": args.max_time,
                                   "t_open": args.t_open, "dt": args.dt, "seed": args.seed}.items() if v is not None}
    if args.production:
        if args.mu_s is None or args.mu_r is None:
            print("error: --production needs --mu-s and --mu-r (the material whose angle of repose is measured)",
                  file=sys.stderr)
            return 2
        declared_default = {f.name: f.default for f in dataclasses.fields(HeapParameters)}
        if args.D != declared_default["D"]:
            print("error: --production sets D = 0.1 m (the slit-dam scene's grains); leave out --D", file=sys.stderr)
            return 2
        # only what was given on the command line overrides the production grains (argparse fills the rest with
        # the declaration's defaults, which are those of the Table 1 heaps)
        given = {k: v for k, v in overrides.items()
                 if k not in ("mu_s", "mu_r", "seed") and v != declared_default[k]}

        def make():
            return production_heap_parameters(args.mu_s, args.mu_r, seed=args.seed, fidelity=args.fidelity, **given)
    else:
        def make():
            return HeapParameters(D=args.D, fidelity=args.fidelity, **overrides)
    return _run(args, make, run_heap,
                ["status", "ended_by", "phi_deg", "phi_left_deg", "phi_right_deg", "n_left", "n_grains", "t_end",
                 "wall_seconds", "particle_steps", "error"])


def _triaxial(args) -> int:
    from .triaxial import TriaxialParameters, run_triaxial
    overrides = {k: v for k, v in {"n_grains": args.n_grains, "inertial_number": args.inertial_number,
                                   "max_axial_strain": args.max_axial_strain, "k_n": args.k_n, "dt": args.dt,
                                   "seed": args.seed}.items() if v is not None}
    return _run(args, lambda: TriaxialParameters(mu_s=args.mu_s, mu_r=args.mu_r, fidelity=args.fidelity,
                                                 **overrides), run_triaxial,
                ["status", "ended_by", "psi_peak", "psi_res", "eta_peak", "eta_res", "eps_peak", "strain_rate",
                 "inertial_number", "inertial_number_measured", "n_grains", "wall_seconds", "particle_steps",
                 "error"])


#: the heap's setting flags, by field name; ``--thickness-in-d`` keeps the spelling (and dest) it had before
#: the flags were derived from the declaration
HEAP_FLAGS = ("D", "mu_s", "mu_r", "k_n", "n_grains", "thickness_in_D", "t_open", "max_time", "dt", "seed",
              "fidelity")
HEAP_FLAG_NAMES = {"thickness_in_D": "--thickness-in-d"}
#: the triaxial test's setting flags, by field name
TRIAXIAL_FLAGS = ("mu_s", "mu_r", "n_grains", "inertial_number", "max_axial_strain", "k_n", "dt", "seed",
                  "fidelity")


def _add_run_flags(parser, max_steps: str) -> None:
    """The flags every scene's run takes beside its settings: the step cap (``max_steps`` says what it caps),
    threads, progress bar, output folder and resumption."""
    import numba

    parser.add_argument("--max-steps", type=_positive_int,
                        help=f"{max_steps}, an integer >= 1 (default: no cap, the scene's stop rule or time limit)")
    parser.add_argument("--threads", type=_threads, default=None,
                        help=f"numba threads, 1 to {numba.config.NUMBA_NUM_THREADS} (this machine's cores) "
                             f"(default: all cores)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr (default: a bar)")
    parser.add_argument("--out", help="output folder, created if missing (required unless --resume)")
    parser.add_argument("--resume", metavar="DIR",
                        help="continue the interrupted run in DIR from its last checkpoint (default: a new run)")


def _add_heap_parser(scenes) -> None:
    from .heap import HeapParameters
    hp = scenes.add_parser("heap", help="heap formation after Zhou et al. 2002 (SPEC 2a)")
    add_setting_flags(hp, HeapParameters, HEAP_FLAGS, flags=HEAP_FLAG_NAMES)
    hp.add_argument("--production", action="store_true",
                    help="a heap of the slit-dam scene's grains (D = 0.1 m ± 5 %%, k_n = 1e6 N/m, c = 0.8, 7,640 "
                         "grains, walls 1.5 mu_s and 2 mu_r; dem.scenes.heap.production_heap_parameters); needs "
                         "--mu-s and --mu-r (default: the heap of the settings above)")
    _add_run_flags(hp, "stop after this many steps")


def _add_triaxial_parser(scenes) -> None:
    from .triaxial import TriaxialParameters
    tp = scenes.add_parser("triaxial", help="triaxial test: internal friction angle (SPEC 2b)")
    add_setting_flags(tp, TriaxialParameters, TRIAXIAL_FLAGS)
    _add_run_flags(tp, "cap on the steps of each phase")


def add_setting_flags(parser, params_cls, names, flags=None) -> None:
    """One ``--flag`` per declared setting of ``params_cls`` (:mod:`dem.scenes.parameters`): its type, choices,
    default, and a help text with its description, unit and range.

    A name's flag is ``--`` and the name with "-" for "_" (its dest the name), unless ``flags`` maps the name
    to another flag (its dest then the one argparse derives from that flag). A default of None is shown as
    the declaration's ``default_doc`` says it is filled (or "from the fidelity preset").
    """
    import dataclasses

    from .parameters import declared
    specs = declared(params_cls)
    defaults = {f.name: f.default for f in dataclasses.fields(params_cls)}
    flags = flags or {}
    for name in names:
        spec = specs[name]
        flag = flags.get(name, "--" + name.replace("_", "-"))
        if defaults[name] is None:
            filled = f" (default: {spec.default_doc or 'from the fidelity preset'})"
        else:
            filled = f" (default {defaults[name]})"
        if spec.choices is not None:
            parser.add_argument(flag, choices=list(spec.choices), default=defaults[name],
                                help=f"{spec.doc}{filled}".replace("%", "%%"))
            continue
        unit = f" [{spec.unit}]" if spec.unit not in ("", "-") else ""
        parser.add_argument(flag, type=spec.kind, default=defaults[name],
                            help=f"{spec.doc}{unit}, in {spec.interval()}{filled}".replace("%", "%%"))


def _warmup() -> int:
    import time

    import numpy as np

    from .. import Simulation
    tic = time.perf_counter()
    for threshold in (0, 10**9):  # threaded kernels, then serial ones
        sim = Simulation(gravity=(0.0, 0.0, -9.81), parallel_threshold=threshold)
        sim.set_contact(k_n=1e6, restitution=0.5, mu_s=0.5, mu_r=0.05)
        sim.add_plane((0, 0, 0), (0, 0, 1))
        sim.add_box((0.3, -0.2, 0.0), (0.5, 0.2, 0.3))
        sim.add_spheres(np.array([[0.0, 0.0, 0.06], [0.0, 0.0, 0.17], [0.11, 0.0, 0.06]]), radii=0.05,
                        density=2500.0, velocities=[[1.0, 0, 0], [0, 0, 0], [0, 0, 0]])
        sim.run(0.01)
        sim.remove_particles(np.array([False, False, True]))
        sim.total_energy()
    print(f"numba kernels compiled and cached in {time.perf_counter() - tic:.1f} s")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dem", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scene")
    scenes = run.add_subparsers(dest="scene", required=True)
    sd = scenes.add_parser("slit-dam", help="slit-check dam (SPEC 2c)")
    from .slit_dam import SlitDamParameters
    add_setting_flags(sd, SlitDamParameters, ("theta", "phi", "s_over_r", "seed", "fidelity", "dt", "max_time",
                                              "n_grains"))
    sd.add_argument("--material-map", choices=MATERIAL_MAPS, default=None,
                    help=f"how --phi becomes (mu_s, mu_r): 'eq6' (the article's Eq. 6) or 'heaps' (this engine's "
                         f"map of heaps); default {constitutive.DEFAULT_MATERIAL_MAP} (dem.constitutive)")
    sd.add_argument("--no-barrier", action="store_true",
                    help="the undisturbed reference run, without the barrier (default: with it)")
    sd.add_argument("--vtk-every", type=_positive_time,
                    help="write ParaView files every this many simulated seconds [s], > 0 (default: none)")
    _add_run_flags(sd, "stop after this many steps")
    _add_heap_parser(scenes)
    _add_triaxial_parser(scenes)
    sub.add_parser("warmup", help="compile and cache every numba kernel (serial and threaded) with a tiny run")
    args = parser.parse_args(argv)
    if args.command == "warmup":
        return _warmup()
    if args.command == "run" and args.scene == "slit-dam":
        return _slit_dam(args)
    if args.command == "run" and args.scene == "heap":
        return _heap(args)
    if args.command == "run" and args.scene == "triaxial":
        return _triaxial(args)
    parser.error("unknown command")
    return 2


if __name__ == "__main__":
    sys.exit(main())
