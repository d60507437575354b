# SPDX-License-Identifier: GPL-3.0-or-later
"""Accuracy of the marchers against the exact hit (numpy references, no rendering, no timing).

The truth is :func:`addon.core.exact.exact` on the Displace plane's surface
(``grid='DISPLACE'``, vertices on the texel corners: what the comparison's
plane is for a power-of-two map and one tile). Set-up as the comparison: a
2 x 2 plane (S = (2/k, 0, 0), T = (0, 2/k, 0) at UV tiling k), H = 0.08,
m = 1; rays start on a 64 x 64 grid of polygon points in the middle of the
plane and look down at ``angle`` degrees of elevation from 16 azimuths.
A ray is *wrong* where its hit UV is more than one texel (max norm, texels
of the map) from the exact hit.

Tables:

- ``ppdm``: PPDM (sphere tracing, Donnelly 2005) at 15 deg, 32 / 128 steps,
  16 / 32 slices, with the published ending (no refinement), the bisection
  within one slice (``refine_steps=6``) and the exact finish
  (``finish_cells``).
- ``tiling``: RELIEF and POM with fixed steps against steps that follow the
  texture (``step_texels``) at UV tiling 1, 2, 4, scored against the
  converged march of their own (bilinear) surface (RELIEF at 8 steps per
  texel crossed, 30 bisections), so that only the step count is measured.
- ``pyramid``: the exact marcher's texture reads per ray with the maximum
  mipmap against the plain DDA.

Usage: ``.venv/bin/python bench/bench_exact.py [--size N] [--table ppdm|tiling|pyramid|all]``
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests", "support"))
import common  # noqa: E402,F401  (import set-up)
from relief_maps import MAPS  # noqa: E402
from texture_rays import texture_rays  # noqa: E402

from addon.core import distance as dist  # noqa: E402
from addon.core import exact as ex  # noqa: E402
from addon.core import raymarch as rm  # noqa: E402
from addon.core import sphere_trace as st  # noqa: E402

H, M = 0.08, 1.0


def rays(angle, tiling=1.0, n=64, azimuths=16):
    return texture_rays(angle, tiling, n, azimuths, phase=0.1)


def wrong(uv, truth, size):
    err = np.max(np.abs(uv - truth), axis=1) * size
    return 100.0 * np.mean(err > 1.0), float(np.median(err))


def table_ppdm(size):
    print(f"\nPPDM at 15 deg, {size} px maps: % of rays more than one texel off (median error, texels)")
    print("| map | slices | steps | published | bisection (6) | exact finish (16 cells) | exact finish (unbounded) |")
    print("|---|---|---|---|---|---|---|")
    uv0, v = rays(15)
    for name, maker in MAPS.items():
        h = maker(size, 11)
        truth, _, _ = ex.exact(h, H, M, uv0, v)
        for slices in (16, 32):
            atlas, layout = dist.pack_atlas(dist.distance_volume(h, slices))
            for steps in (32, 128):
                cells = []
                for kw in ({}, {"refine_steps": 6}, {"finish_cells": 16}, {"finish_cells": 10 ** 6}):
                    uv, _, _ = st.sphere_trace(atlas, layout, H, M, uv0, v, steps, height=h, **kw)
                    cells.append("%.2f %% (%.3f)" % wrong(uv, truth, size))
                print(f"| {name} | {slices} | {steps} | " + " | ".join(cells) + " |")


def table_tiling(size):
    print(f"\nRELIEF / POM at 25 deg, {size} px maps, tiling 1 / 2 / 4: % of rays wrong (median error, texels)"
          " against the converged march of their own bilinear surface (RELIEF, 8 steps per texel + 30 bisections)")
    print("| map | technique | steps | tiling 1 | tiling 2 | tiling 4 |")
    print("|---|---|---|---|---|---|")
    for name, maker in MAPS.items():
        h = maker(size, 12)
        for label, kw in (("RELIEF fixed 32", dict(technique="RELIEF", steps=32)),
                          ("RELIEF 1/texel, max 256", dict(technique="RELIEF", steps=256, step_texels=1.0)),
                          ("RELIEF 2/texel, max 512", dict(technique="RELIEF", steps=512, step_texels=0.5)),
                          ("POM fixed 8..32", dict(technique="POM", steps=32)),
                          ("POM 1/texel, max 256", dict(technique="POM", steps=256, step_texels=1.0)),
                          ("POM 2/texel, max 512", dict(technique="POM", steps=512, step_texels=0.5))):
            cells = []
            for tiling in (1, 2, 4):
                uv0, v = rays(25, tiling, n=32)
                truth, _, _ = rm.relief(h, H, M, uv0, v, steps=4096, refine_steps=30, step_texels=0.125)
                tech = kw.pop("technique")
                uv, _, _ = rm.march(tech, h, H, M, uv0, v, **kw)
                kw["technique"] = tech
                cells.append("%.2f %% (%.3f)" % wrong(uv, truth, size))
            print(f"| {name} | {label.split()[0]} | {' '.join(label.split()[1:])} | " + " | ".join(cells) + " |")


def table_pyramid(size):
    print(f"\nExact marcher per ray, {size} px scanned map: mean reads (node reads + 4 per cell tested)")
    print("| angle | plain DDA cells | pyramid nodes + cells | plain reads | pyramid reads | hits equal |")
    print("|---|---|---|---|---|---|")
    h = MAPS["scanned"](size, 13)
    grid = ex.displace_grid(h)
    for angle in (70, 45, 25, 15):
        uv0, v = rays(angle)
        plain, v0 = ex.intersect(grid, H, M, uv0, v, levels=0)
        fast, v1 = ex.intersect(grid, H, M, uv0, v)
        r0 = np.mean(v0[:, 0] + 4 * v0[:, 1])
        r1 = np.mean(v1[:, 0] + 4 * v1[:, 1])
        print(f"| {angle} | {v0[:, 1].mean():.2f} | {v1[:, 0].mean():.2f} + {v1[:, 1].mean():.2f} | {r0:.1f} | "
              f"{r1:.1f} | {bool(np.array_equal(plain, fast))} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--table", default="all", choices=("ppdm", "tiling", "pyramid", "all"))
    args = ap.parse_args(argv)
    for name, fn in (("ppdm", table_ppdm), ("tiling", table_tiling), ("pyramid", table_pyramid)):
        if args.table in (name, "all"):
            fn(args.size)


if __name__ == "__main__":
    main()
