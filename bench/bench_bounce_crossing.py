# SPDX-License-Identifier: GPL-3.0-or-later
"""The relief's own light read where each band of rays meets the relief (core/bounce.crossing):
bake time against the former read at the sample past it, in the same run.

For each generated map (tests/support/relief_maps.py, 256 x 256, H = 0.08 on a 2 x 2 plane, radius
8 H, the comparison's sun) both bakes the materials make are timed with ``at_crossing`` on and off,
interleaved, best of ``--repeat``: the texel bake (core/bounce.bounce_light, POM and relief) and
EXACT's per-triangle bake (core/facets.facet_bounce, with the tail to four bounces). The ratio is
what to compare across machines.

    .venv/bin/python bench/bench_bounce_crossing.py [--size 256] [--repeat 3]
"""

import os
import sys

import numpy as np

import common  # noqa: F401  (paths)

sys.path.insert(0, os.path.join(common.ROOT, "tests", "support"))

import relief_maps  # noqa: E402
from addon.core import ao, bounce, exact, facets  # noqa: E402

H = 0.08
LIGHT = np.array([-0.45, -0.35, 0.82]) / np.linalg.norm([-0.45, -0.35, 0.82])


def run(size, repeat, maps):
    rows = []
    texel = 2.0 / size
    radius = 8 * H
    light_ts = np.array([LIGHT[0] / 2, LIGHT[1] / 2, LIGHT[2]])
    for name in maps:
        h = relief_maps.MAPS[name](size, 7).astype(np.float32)
        occ = ao.ambient_occlusion(h, H, texel, radius, 16)
        grid = exact.displace_grid(h)
        focc = facets.facet_occlusion(grid.vertices, H, texel, radius, 16)

        def texel_bake(at):
            return lambda: bounce.bounce_light(h, H, texel, np.full(3, 0.5), light_ts, radius=radius, directions=8,
                                               bounces=2, occlusion=occ, at_crossing=at)

        def facet_bake(at):
            return lambda: facets.facet_bounce(grid, h, H, texel, np.full(3, 0.5), light_ts, radius=radius,
                                               directions=8, bounces=2, occlusion=focc, depth=4, at_crossing=at)

        for kind, make in (("texel", texel_bake), ("facets", facet_bake)):
            times = common.former_and_new(make, repeat)
            row = {"map": name, "bake": kind, "former_s": times[False], "crossing_s": times[True],
                   "ratio": times[True] / times[False]}
            rows.append(row)
            print(f"{name:9s} {kind:6s}  former {times[False]:6.2f} s  crossing {times[True]:6.2f} s  "
                  f"ratio {row['ratio']:5.2f}")
    return rows


def main(argv=None):
    a = common.map_options(__doc__.splitlines()[0], argv)
    common.save("bounce_crossing", {"rows": run(a.size, a.repeat, a.maps)})


if __name__ == "__main__":
    main()
