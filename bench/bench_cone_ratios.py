# SPDX-License-Identifier: GPL-3.0-or-later
"""CONE's cone map bake (core/distance.cone_ratios): the steepest rise over blocks of rows in the
cache, on worker threads, against the former whole-map passes of distance over rise, in the same run.

For each generated map (tests/support/relief_maps.py, ``--size`` texels a side, radius 32 texels,
the material's default, repeat wrap) both are timed, interleaved, best of ``--repeat``; the ratio
(new over former) is what to compare across machines. The two give the same ratios (checked here).

    .venv/bin/python bench/bench_cone_ratios.py [--size 256] [--repeat 3] [--maps walls,noise]
"""

import os
import sys

import numpy as np

import common  # noqa: F401  (paths)

sys.path.insert(0, os.path.join(common.ROOT, "tests", "support"))

import relief_maps  # noqa: E402
from addon.core import distance  # noqa: E402

RADIUS = 32


def run(size, repeat, maps):
    rows = []
    for name in maps:
        h = relief_maps.MAPS[name](size, 7).astype(np.float32)
        new, former = distance.cone_ratios(h, RADIUS), distance.cone_ratios(h, RADIUS, former=True)
        if not np.allclose(new, former, rtol=1e-6, atol=0.0):
            raise SystemExit(f"{name}: the two bakes differ")
        times = common.former_and_new(lambda on: lambda: distance.cone_ratios(h, RADIUS, former=not on), repeat)
        row = {"map": name, "size": size, "former_s": times[False], "new_s": times[True],
               "ratio": times[True] / times[False]}
        rows.append(row)
        print(f"{name:9s}  former {times[False]:7.2f} s  new {times[True]:7.2f} s  ratio {row['ratio']:5.3f}")
    return rows


def main(argv=None):
    a = common.map_options(__doc__.splitlines()[0], argv)
    common.save("cone_ratios", {"rows": run(a.size, a.repeat, a.maps)})


if __name__ == "__main__":
    main()
