# SPDX-License-Identifier: GPL-3.0-or-later
"""EXACT's per-triangle occlusion with its horizons sampled where the lines cross the cells
(core/facets.crossing_distances): bake time against the former half-cell samples, in the same run.

For each generated map (tests/support/relief_maps.py, 256 x 256, H = 0.08 on a 2 x 2 plane, radius
8 H, 16 directions) core/facets.facet_occlusion is timed with ``crossings`` on and off, interleaved,
best of ``--repeat``. The ratio is what to compare across machines. The occlusion is a small part of
EXACT's build (the bounce bake and the shader build take most of it).

    .venv/bin/python bench/bench_occlusion_crossings.py [--size 256] [--repeat 3]
"""

import os
import sys

import common  # noqa: F401  (paths)

sys.path.insert(0, os.path.join(common.ROOT, "tests", "support"))

import relief_maps  # noqa: E402
from addon.core import exact, facets  # noqa: E402

H = 0.08


def run(size, repeat, maps):
    rows = []
    texel = 2.0 / size
    radius = 8 * H
    for name in maps:
        grid = exact.displace_grid(relief_maps.MAPS[name](size, 7))
        times = common.former_and_new(
            lambda on: lambda: facets.facet_occlusion(grid.vertices, H, texel, radius, 16, crossings=on), repeat)
        row = {"map": name, "former_s": times[False], "crossings_s": times[True],
               "ratio": times[True] / times[False]}
        rows.append(row)
        print(f"{name:9s}  former {times[False]:6.2f} s  crossings {times[True]:6.2f} s  ratio {row['ratio']:5.2f}")
    return rows


def main(argv=None):
    a = common.map_options(__doc__.splitlines()[0], argv)
    common.save("occlusion_crossings", {"rows": run(a.size, a.repeat, a.maps)})


if __name__ == "__main__":
    main()
