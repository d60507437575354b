# SPDX-License-Identifier: GPL-3.0-or-later
"""Run every benchmark (``make bench``): each bench/bench_*.py in turn.

Each benchmark measures its baseline in the same run and prints ratios; none
of them asserts a time. Results are written to bench/results/ and summarised
by hand in BENCHMARKS.md.
"""

import glob
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))


def main(argv):
    only = set(argv)
    failed = []
    for script in sorted(glob.glob(os.path.join(HERE, "bench_*.py"))):
        name = os.path.basename(script)[len("bench_"):-3]
        if only and name not in only:
            continue
        print(f"== {name}", flush=True)
        if subprocess.call([sys.executable, script]) != 0:
            failed.append(name)
    if failed:
        print("failed:", ", ".join(failed))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
