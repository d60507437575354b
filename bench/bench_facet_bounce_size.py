# SPDX-License-Identifier: GPL-3.0-or-later
"""EXACT's bounce bake on a 1024 px map: per triangle at full size (lighting.FACET_BOUNCE_MAX_SIZE
1024, now) against the texel bake of the half-size copy (the former limit, 512), in the same run.

Both as EXACT's material build calls them (lighting._facet_bounce_images and lighting.bounce_images):
core/facets.facet_bounce on the Displace grid (8 directions, two bounces and the tail to four, the
per-triangle occlusion baked already, as the material has it) and core/bounce.bounce_light on the
map averaged down to 512. The map is scanned-like relief (tests/support/relief_maps.py), H = 0.08 on a
2 x 2 plane, radius 8 H, the comparison's sun. Interleaved, best of ``--repeat``; the ratio (new over
former) is what to compare across machines. The accuracy bought: docs/comparison.md.

    .venv/bin/python bench/bench_facet_bounce_size.py [--size 1024] [--repeat 2]
"""

import argparse
import os
import sys

import numpy as np

import common  # noqa: F401  (paths)

sys.path.insert(0, os.path.join(common.ROOT, "tests", "support"))

import relief_maps  # noqa: E402
from addon.core import bounce, exact, facets  # noqa: E402

H = 0.08
LIGHT = np.array([-0.45, -0.35, 0.82]) / np.linalg.norm([-0.45, -0.35, 0.82])
SUN_ANGLE = 0.00918


def run(size, repeat):
    h = relief_maps.scanned(size, 3).astype(np.float32)
    texel, radius = 2.0 / size, 8 * H
    light_ts = np.array([LIGHT[0] / 2, LIGHT[1] / 2, LIGHT[2]])
    albedo = np.full(3, 0.5, np.float32)
    grid = exact.displace_grid(h.astype(np.float64))
    occ = facets.facet_occlusion(grid.vertices, H, texel, radius, 16)

    def make(new):
        if new:
            return lambda: facets.facet_bounce(grid, h, H, texel, albedo, light_ts, SUN_ANGLE, radius, 8, 1.0, 2,
                                               occlusion=occ, depth=4)

        def former():
            small, factor = bounce.coarse(h, size // 2, max_factor=radius / (4 * texel))
            return bounce.bounce_light(small, H, texel * factor, albedo, light_ts, SUN_ANGLE, radius, 8, "repeat",
                                       1.0, 2)
        return former

    times = common.former_and_new(make, repeat)
    row = {"size": size, "texel_half_size_s": times[False], "per_triangle_s": times[True],
           "ratio": times[True] / times[False]}
    print(f"{size}^2  texel bake of the half-size copy {times[False]:6.2f} s  per triangle {times[True]:6.2f} s  "
          f"ratio {row['ratio']:5.2f}")
    return [row]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", type=int, default=1024)
    p.add_argument("--repeat", type=int, default=2)
    a = p.parse_args(argv)
    common.save("facet_bounce_size", {"rows": run(a.size, a.repeat)})


if __name__ == "__main__":
    main()
