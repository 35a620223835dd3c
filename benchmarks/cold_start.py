"""Cold start of ``python -m designkit recommend``: two versions of designkit side by side.

A cold start is a fresh Python process answering one query inside the sampled region: the imports, the load of
the release (its training table, the fitted models and the interval calibration) and the answer. Each run is
timed from outside, wall clock, from the start of the process to its exit. The two versions run interleaved
(before, after, before, after, ...) so that a load on the machine that comes and goes falls on both alike; the
medians and their ratio are printed, and whether the two printed the same answer.

``--before`` names a folder holding the designkit package to compare against, e.g. main's, made with
``git worktree add ../base main`` or ``mkdir /tmp/base && git archive main designkit | tar -x -C /tmp/base``;
``--after`` (default: this repository) likewise. Each version runs with its folder first on PYTHONPATH and
this repository after it, so both read the same database and dem packages and the same shipped store.

Caches: the runs share a temporary XDG_CACHE_HOME (the user's own caches are neither read nor written). A first
untimed run of each version fills it (the interval calibration, and designkit's model cache in a version that
has one) and compiles the byte code; the timed runs are then cold processes with warm caches. ``--refit``
empties the model cache before each run of both versions, so a version that has one fits its models each time
(a release's first load). No numba kernel is compiled on this path with the Gaussian-process, logistic or Bayesian
polynomial families; a random forest's answer calls one (designkit.fitted_forest), read from numba's cache once the
first untimed run has compiled it.

    python benchmarks/cold_start.py --before /tmp/base [--runs 5] [--refit] [-- --r-star 0.5 --theta 20 --phi 30]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parent.parent
QUERY = ["--r-star", "0.5", "--theta", "20", "--phi", "30"]


def _run(folder: Path, query: list[str], cache: Path) -> tuple[float, str]:
    """Wall time [s] of one fresh process answering ``query`` with the designkit of ``folder``, and its output."""
    env = dict(os.environ, XDG_CACHE_HOME=str(cache),
               PYTHONPATH=os.pathsep.join([str(folder), str(REPOSITORY)]))
    tic = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "designkit", "recommend", *query, "--on-outside", "raise"],
                          cwd=cache, env=env, capture_output=True, text=True)
    elapsed = time.perf_counter() - tic
    if done.returncode != 0:
        raise SystemExit(f"designkit of {folder} failed ({done.returncode}):\n{done.stderr}")
    return elapsed, done.stdout


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--before", type=Path, required=True, help="folder holding the designkit to compare against")
    parser.add_argument("--after", type=Path, default=REPOSITORY, help="folder holding the designkit to time "
                                                                       "(default: this repository)")
    parser.add_argument("--runs", type=int, default=5, help="timed runs of each version (default 5)")
    parser.add_argument("--refit", action="store_true", help="empty the model cache before each run")
    parser.add_argument("query", nargs="*", default=QUERY, help=f"recommend's arguments (default {' '.join(QUERY)})")
    args = parser.parse_args(argv)
    versions = {"before": args.before.resolve(), "after": args.after.resolve()}
    for name, folder in versions.items():
        if not (folder / "designkit" / "__init__.py").is_file():
            parser.error(f"--{name} {folder}: no designkit package there")
    times: dict = {name: [] for name in versions}
    with tempfile.TemporaryDirectory(prefix="designkit-cold-start-") as tmp:
        cache = Path(tmp)
        models = cache / "slitdam" / "designkit" / "models"
        answers = {name: _run(folder, args.query, cache)[1] for name, folder in versions.items()}  # fills the caches
        for _ in range(args.runs):
            for name, folder in versions.items():
                if args.refit:
                    shutil.rmtree(models, ignore_errors=True)
                times[name].append(_run(folder, args.query, cache)[0])
    medians = {name: statistics.median(t) for name, t in times.items()}
    print(f"python -m designkit recommend {' '.join(args.query)}: {args.runs} cold processes of each version, "
          f"interleaved; caches warm{', model cache emptied before each run' if args.refit else ''}")
    for name, folder in versions.items():
        print(f"  {name:6s} median {medians[name]:.2f} s   runs {', '.join(f'{t:.2f}' for t in times[name])}   "
              f"({folder})")
    print(f"  ratio before / after: {medians['before'] / medians['after']:.2f}")
    print(f"  answers {'identical' if answers['before'] == answers['after'] else 'DIFFER'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
