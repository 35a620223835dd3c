"""How long designkit takes to load and to answer inside the sampled region.

Loading = a fresh Python process importing designkit and fitting the surrogates of the release (the models
are fitted from the database at load, never unpickled); answering = ``recommend_slit`` for an in-region
query once loaded. Medians of ``--repeats`` fresh processes, and of 20 answers per process.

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
surrogate = designkit.load_surrogate({release!r})
loaded = time.perf_counter() - tic
answers = []
for objective in ("progressive", "full_retention") * 10:
    tic = time.perf_counter()
    designkit.recommend_slit(0.5, 20.0, 30.0, objective=objective, on_outside="raise", release={release!r})
    answers.append(time.perf_counter() - tic)
print(json.dumps({{"load_s": loaded, "answers_s": answers}}))
"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--release", default=None)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    loads, answers = [], []
    for _ in range(args.repeats):
        out = subprocess.run([sys.executable, "-c", CHILD.format(release=args.release)], capture_output=True,
                             text=True, check=True)
        data = json.loads(out.stdout.strip().splitlines()[-1])
        loads.append(data["load_s"])
        answers.append(statistics.median(data["answers_s"]))
    print(f"load (import + fit), median of {args.repeats} processes: {statistics.median(loads):.2f} s "
          f"(target < 3 s); runs {', '.join(f'{x:.2f}' for x in loads)}")
    print(f"in-region answer, median: {1e3 * statistics.median(answers):.1f} ms (target < 100 ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
