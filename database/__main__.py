"""Command line of the run store.

    python -m database campaign SWEEP.toml [--workers N | --scheduler ADDRESS] [--retry-failed]
    python -m database list [--runs] [--release NAME]
    python -m database verify
    python -m database clean [--min-age SECONDS] [--dry-run]
    python -m database release NAME [--physics-version N] [--note TEXT]
    python -m database schema

Every command but ``schema`` takes ``--root DIR`` (default: the repository's store, database/store; ``list``,
``verify`` and ``clean`` refuse a folder that does not exist). Exit status: 0 on success, 1 when ``verify``
finds a problem, a campaign stored failed runs, or what a command reads is damaged (IntegrityError), 2 on
invalid input.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import pandas as pd

from . import release as _release
from .campaign import run_campaign
from .schema import schema_markdown
from .store import DEFAULT_ROOT, SchemaVersionError, Store
from .sweep import SweepError
from .verify import verify

_LIST_COLUMNS = ["run_id", "theta", "phi", "s_over_r", "seed", "fidelity", "no_barrier", "status", "E_m", "E_K",
                 "mechanism", "ended_by", "final", "wall_seconds"]


def _parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--root", type=_path, default=str(DEFAULT_ROOT), help="store folder (default: %(default)s)")
    parser = argparse.ArgumentParser(prog="python -m database", description="Store of slit-check dam DEM runs.")
    commands = parser.add_subparsers(dest="command", required=True)

    campaign = commands.add_parser("campaign", parents=[common], help="run the missing runs of a sweep file")
    campaign.add_argument("sweep", type=_path, help="sweep TOML file (see database.sweep)")
    where = campaign.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_non_negative_int, default=None,
                       help="local worker processes, one engine thread each (default: CPU count; 0: in this "
                            "process)")
    where.add_argument("--scheduler", type=_address, default=None,
                       help="address of a Dask scheduler, e.g. tcp://host:8786")
    campaign.add_argument("--retry-failed", action="store_true", help="run again the runs that failed before")
    campaign.add_argument("--work-dir", type=_path, default=None,
                          help="keep each run's output folder here as <run_id>/; a run stopped part-way "
                               "continues from its checkpoint there")
    campaign.add_argument("--no-progress", action="store_true", help="no progress bar")

    listing = commands.add_parser("list", parents=[common], help="releases and stored runs")
    listing.add_argument("--runs", action="store_true", help="also print one line per run")
    listing.add_argument("--release", default=None,
                         help="with --runs: release to list (default: every stored run, failed included)")

    commands.add_parser("verify", parents=[common], help="check checksums, schema and releases")

    clean = commands.add_parser("clean", parents=[common],
                                help="remove the temporaries in tmp/ that killed writers left behind")
    clean.add_argument("--min-age", type=_non_negative_float, default=3600.0, metavar="SECONDS",
                       help="remove a temporary whose writer cannot be checked (another host, or not named after "
                            "a writer) once it is this old, by its modification time [s] (default: %(default)g); "
                            "one whose writer is a process of this host goes when that process has ended, "
                            "whatever its age, and never while it runs")
    clean.add_argument("--dry-run", action="store_true", help="only print what would be removed")

    rel = commands.add_parser("release", parents=[common], help="freeze the stored successful runs as a release")
    rel.add_argument("name", help="new release name, e.g. v0")
    rel.add_argument("--physics-version", type=int, default=None,
                     help="physics version to release (required when the store holds several)")
    rel.add_argument("--note", default="", help="free text kept in the manifest, e.g. 'development release'")
    rel.add_argument("--commit", default=None, metavar="SHA",
                     help="release only the runs recorded at this git commit (a prefix of 4 to 40 hex digits) from a "
                          "clean work tree, e.g. a campaign's (default: the runs of every commit)")

    commands.add_parser("schema", help="print the documented columns as Markdown")
    return parser


def _runs_of_commit(store, commit: str, physics_version: int | None) -> list[str]:
    """The successful runs of ``store`` recorded at git commit ``commit`` (a prefix of 4 to 40 lowercase hex
    digits naming one commit among the store's) from a clean work tree, of ``physics_version`` when given.
    Raises ValueError naming --commit for a malformed or ambiguous prefix, or one that names no clean run."""
    import re

    if not re.fullmatch(r"[0-9a-f]{4,40}", commit):
        raise ValueError(f"--commit: a git commit, 4 to 40 lowercase hex digits, got {commit!r}")
    runs = store.effective_runs()
    runs = runs[runs["status"] == "ok"]
    if physics_version is not None:
        runs = runs[runs["physics_version"] == physics_version]
    at = runs[runs["git_commit"].astype(str).str.startswith(commit)]
    commits = sorted(set(at["git_commit"].astype(str)))
    if len(commits) > 1:
        raise ValueError(f"--commit: {commit!r} names {len(commits)} commits of the store's runs "
                         f"({', '.join(c[:12] for c in commits)}); give more digits")
    clean = at[~at["git_dirty"].astype(bool)]
    if clean.empty:
        dirty = f" ({len(at)} from a work tree with changes, never released by commit)" if len(at) else ""
        raise ValueError(f"--commit: no successful run of {commit!r} from a clean work tree in the store{dirty}")
    return list(clean["run_id"])


def _list(args) -> int:
    store = Store(args.root)
    runs = store.effective_runs()
    print(f"store {store.root}: {len(runs)} runs ({int((runs['status'] == 'ok').sum())} ok, "
          f"{int((runs['status'] == 'failed').sum())} failed) in {len(store.part_names())} parts; "
          f"physics versions {sorted({int(v) for v in runs['physics_version'].dropna()})}")
    manifests, damaged = _release.scan_releases(store.root)
    released = set()
    for manifest in manifests:
        released |= {r["run_id"] for r in manifest["runs"]}
        path = _release.releases_dir(store.root) / f"{manifest['name']}.json"
        problems = _release.manifest_problems(manifest, path)
        flag = f"  INCONSISTENT: {'; '.join(problems)}" if problems else ""
        print(f"  release {manifest['name']:<8} {manifest['created_utc'][:19]}  physics {manifest['physics_version']}"
              f"  {manifest['n_runs']:>6} runs  {_not_final_text(store, manifest, problems)}  "
              f"{manifest.get('note', '')}{flag}")
    for path in damaged:
        print(f"  release {path.stem:<8} DAMAGED: {path} cannot be read; `{_release.verify_command(store.root)}` "
              f"says why")
    if not manifests and not damaged:
        print("  no release yet")
    ok_ids = set(runs.loc[runs["status"] == "ok", "run_id"])
    print(f"  {len(ok_ids - released)} successful runs not in any release")
    if args.runs:
        frame = runs if args.release in (None, _release.WORKING) else store.load(args.release)
        columns = [c for c in _LIST_COLUMNS if c in frame.columns]
        with pd.option_context("display.max_rows", None, "display.width", 200):
            print(frame[columns].to_string(index=False))
    return 0


def _not_final_text(store: Store, manifest: dict, problems: list[str]) -> str:
    """How many of a release's runs are not final (cut by the time limit while still moving): from its manifest,
    or from its rows for a release made before manifests recorded them."""
    not_final = _release.not_final_runs(manifest)
    if not_final is None and not problems:
        try:
            not_final = _release.not_final_runs(manifest, store.load(manifest["name"]))
        except _release.ReleaseError:
            not_final = None
    return f"{len(not_final):>3} not final" if not_final is not None else "  ? not final"


def _clean(args) -> int:
    store = Store(args.root)
    abandoned = store.abandoned_temporaries(args.min_age)
    if args.dry_run:
        for entry, reason in abandoned:
            print(f"would remove {entry.relative_to(store.root)}: {reason}")
        print(f"{len(abandoned)} abandoned temporaries in {store.tmp_dir} (dry run: nothing removed)")
        return 0
    reasons = dict(abandoned)
    removed = store.remove_stale_temporaries(args.min_age)
    for entry in removed:
        print(f"removed {entry.relative_to(store.root)}: {reasons.get(entry, 'abandoned')}")
    kept = len(list(store.tmp_dir.iterdir())) if store.tmp_dir.is_dir() else 0
    print(f"removed {len(removed)} abandoned temporaries from {store.tmp_dir}; {kept} left (writers at work, or "
          f"younger than {args.min_age:g} s)")
    return 0


def _path(text: str) -> str:
    """A path argument: refused when empty (it would be the current folder) or holding a NUL character."""
    if not text or "\0" in text:
        raise argparse.ArgumentTypeError(f"must be a path (non-empty, without NUL characters), got {text!r}")
    return text


def _address(text: str) -> str:
    """A Dask scheduler address: refused when empty or holding white space or a NUL character."""
    if not text or any(c.isspace() or c == "\0" for c in text):
        raise argparse.ArgumentTypeError(f"must be the address of a Dask scheduler, e.g. tcp://host:8786, got "
                                         f"{text!r}")
    return text


def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value >= 0.0:
        raise argparse.ArgumentTypeError(f"must be a number of seconds >= 0, got {text!r}")
    return value


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0 (0 runs in this process), got {text!r}")
    return value


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"warning: {message}", file=sys.stderr if file is None else file)


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command == "list" and args.release is not None and not args.runs:
        parser.error("argument --release: lists the runs of a release, so it needs --runs")
    if args.command in ("list", "verify", "clean") and args.root is not None and not Path(args.root).is_dir():
        print(f"error: --root {args.root}: no such store folder", file=sys.stderr)
        return 2
    if args.command in ("campaign", "release") and Path(args.root).exists() and not Path(args.root).is_dir():
        print(f"error: --root {args.root}: not a folder (a store root is a folder, or does not exist yet)",
              file=sys.stderr)
        return 2
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        return _run(args)


def _run(args) -> int:
    try:
        if args.command == "campaign":
            report = run_campaign(args.sweep, root=args.root, workers=args.workers, scheduler=args.scheduler,
                                  retry_failed=args.retry_failed, work_dir=args.work_dir,
                                  progress=not args.no_progress)
            print(report.summary())
            for run_id, error in report.failed.items():
                last = (error or "").strip().splitlines()
                print(f"  failed {run_id}: {last[-1] if last else 'no error text'}")
            if report.failed:
                print("failed runs are stored; run again with --retry-failed to retry them")
            return 1 if report.failed else 0
        if args.command == "list":
            return _list(args)
        if args.command == "verify":
            report = verify(args.root)
            print(report.summary())
            return 0 if report.ok else 1
        if args.command == "clean":
            return _clean(args)
        if args.command == "release":
            store = Store(args.root)
            run_ids = None if args.commit is None else _runs_of_commit(store, args.commit, args.physics_version)
            manifest = _release.create_release(store, args.name, physics_version=args.physics_version,
                                               note=args.note, run_ids=run_ids)
            print(f"release {manifest['name']}: {manifest['n_runs']} runs of physics version "
                  f"{manifest['physics_version']}, {len(manifest['files'])} files checksummed")
            return 0
        if args.command == "schema":
            print(schema_markdown(), end="")
            return 0
    except _release.IntegrityError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except (SweepError, _release.ReleaseError, SchemaVersionError, ValueError) as exc:
        # a malformed sweep, a release that cannot be made or found, a store of another schema version; invalid
        # input the argument checks cannot see (a work folder that is a file, a scheduler that cannot be
        # reached), named in the message
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:
        if args.command != "campaign":
            raise
        if exc.name == "distributed":
            print(f"error: --scheduler needs the distributed package ({exc}); install it, or run on local "
                  f"processes with --workers", file=sys.stderr)
        else:
            print(f"error: the slit-dam scene cannot be imported ({exc}); campaigns need dem.scenes.slit_dam",
                  file=sys.stderr)
        return 2
    raise AssertionError(f"unhandled command {args.command}")


if __name__ == "__main__":
    sys.exit(main())
