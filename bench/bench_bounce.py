# SPDX-License-Identifier: GPL-3.0-or-later
"""The relief's own light (core/bounce.py): bake time against the ambient occlusion of the same map.

For each size the materials' bake (``lighting.bounce_images``: 8 directions, two bounces, the
map averaged down to 512 first where it is larger) is timed against core/ao's occlusion of the
same map and radius (16 directions), best of ``--repeat``, in the same run; the ratio is what to
compare across machines. The map is scanned-like relief (tests/support/relief_maps.py), H = 0.08
on a 2 x 2 plane, radius 8 H, the sun from the comparison's direction.

    .venv/bin/python bench/bench_bounce.py [--sizes 256,512,1024,2048] [--repeat 2]
"""

import argparse
import os
import sys

import numpy as np

import common  # noqa: F401  (paths)

sys.path.insert(0, os.path.join(common.ROOT, "tests", "support"))

import relief_maps  # noqa: E402
from addon.core import ao, bounce  # noqa: E402

H = 0.08
LIGHT = np.array([-0.45, -0.35, 0.82]) / np.linalg.norm([-0.45, -0.35, 0.82])


def run(sizes, repeat):
    rows = []
    for n in sizes:
        h = relief_maps.scanned(n, 3).astype(np.float32)
        texel = 2.0 / n
        radius = 8 * H
        light_ts = np.array([LIGHT[0] / 2, LIGHT[1] / 2, LIGHT[2]])
        t_ao, occ = common.best_of(lambda: ao.ambient_occlusion(h, H, texel, radius, 16), repeat)

        def bake():
            small, factor = bounce.coarse(h, 512, max_factor=radius / (4 * texel))
            return bounce.bounce_light(small, H, texel * factor, np.full(3, 0.5), light_ts, radius=radius,
                                       directions=8, bounces=2, occlusion=occ if factor == 1 else None)

        t_b, _ = common.best_of(bake, repeat)
        rows.append({"size": n, "ao_s": t_ao, "bounce_s": t_b, "ratio": t_b / t_ao})
        print(f"{n:5d}^2  ao {t_ao:6.2f} s  bounce {t_b:6.2f} s  bounce / ao {t_b / t_ao:5.2f}")
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="256,512,1024,2048")
    p.add_argument("--repeat", type=int, default=2)
    a = p.parse_args(argv)
    rows = run([int(s) for s in a.sizes.split(",")], a.repeat)
    common.save("bounce", {"rows": rows})


if __name__ == "__main__":
    main()
