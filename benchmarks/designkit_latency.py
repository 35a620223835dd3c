"""How long designkit takes to load and to answer inside the sampled region.

Loading = a fresh Python process importing designkit (import; its modules load on first use, so this is
near zero and their cost moves into the load) and loading the surrogates of the release with their bootstrap
refits (fitted from the database on a first load, then read back from the model cache, :mod:`designkit.model_cache`,
never unpickled); answering =
``recommend_slit`` for in-region queries once loaded, at slopes between and on the sampled ones, for the three
objectives, the band's edge intervals included. Medians of ``--repeats`` fresh processes, and of 30 answers per
process.

    python benchmarks/designkit_latency.py [--release v0] [--repeats 3]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys

CHILD = r"""
import json, time
tic = time.perf_counter()
import designkit
imported = time.perf_counter() - tic
surrogate = designkit.load_surrogate({release!r})
surrogate.bootstrap()
loaded = time.perf_counter() - tic
answers = []
for theta in (20.0, 21.3, 24.7, 27.1, 30.0, 33.3, 35.0, 37.9, 12.2, 16.6):
    for objective in ("progressive", "full_retention", "energy_breaking"):
        tic = time.perf_counter()
        designkit.recommend_slit(0.5, theta, 30.0, objective=objective, on_outside="raise", release={release!r})
        answers.append(time.perf_counter() - tic)
print(json.dumps({{"import_s": imported, "load_s": loaded, "answers_s": answers}}))
"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--release", default=None)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    imports, loads, answers = [], [], []
    for _ in range(args.repeats):
        out = subprocess.run([sys.executable, "-c", CHILD.format(release=args.release)], capture_output=True,
                             text=True, check=True)
        data = json.loads(out.stdout.strip().splitlines()[-1])
        imports.append(data["import_s"])
        loads.append(data["load_s"])
        answers.append(statistics.median(data["answers_s"]))
    print(f"import, median of {args.repeats} processes: {statistics.median(imports):.2f} s")
    print(f"cold start (import + fit + bootstrap refits), median of {args.repeats} processes: {statistics.median(loads):.2f} s "
          f"(target < 3 s); runs {', '.join(f'{x:.2f}' for x in loads)}")
    print(f"in-region answer (warm), median: {1e3 * statistics.median(answers):.1f} ms (target < 100 ms); per "
          f"process {', '.join(f'{1e3 * x:.0f}' for x in answers)} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
