# SPDX-License-Identifier: GPL-3.0-or-later
"""Measure the limits the user guide states for each method (numpy only, no Blender).

    .venv/bin/python tools/measure_limits.py [--size 64]

Prints, each as a small Markdown table:

1. Tangent methods on sheared and stretched UV planes: the angle between each
   method's unit tangent t' and LENGYEL's (which is exact on a plane), and
   between the bitangents (CHEAT ignores the UVs; its handedness is always +1).
2. Danielsson (core/distance.py) against scipy's exact ``distance_transform_edt``
   on smooth relief volumes (sums of periodic waves and Gaussian bumps, D = 16
   and 32 slices): largest and mean error in voxels.
3. PPDM at grazing views: hit error against an exact intersection (relief with
   2048 linear steps and 30 bisections) for 16 / 64 slices, 32 / 128 steps,
   with and without the bisection refinement on the height map.
4. The texture-space normal formula's sign: the normal normalize(b_s, b_t, 1)
   against BumpKit's normalize(-b_s, -b_t, 1) on a slope.
Exit status 0.
"""

import argparse
import math
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests", "support"))

import numpy as np  # noqa: E402

from addon.core import distance as dist  # noqa: E402
from addon.core import raymarch as rm  # noqa: E402
from addon.core import sphere_trace as st  # noqa: E402
from addon.core import tangents  # noqa: E402


def _angle(a, b):
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0)))


def tangent_table():
    import tangent_meshes as tm

    lines = ["| UV layout | APPROXIMATE t' / b' vs LENGYEL (deg) | CHEAT t' / b' vs LENGYEL (deg) | mirrored UVs: corners with sign -1, LENGYEL / CHEAT |",
             "|---|---:|---:|---|"]
    layouts = []
    for deg in (10, 20, 30, 45):
        a = math.radians(deg)
        A = np.linalg.inv([[1.0, math.sin(a)], [0.0, math.cos(a)]])  # T sheared by deg toward S
        layouts.append((f"T sheared {deg} deg", A))
    layouts.append(("stretched 2 x 1", np.diag([0.5, 1.0])))
    layouts.append(("rotated 30 deg", np.array([[math.cos(0.5236), math.sin(0.5236)],
                                                [-math.sin(0.5236), math.cos(0.5236)]])))
    for label, A in layouts:
        m = tm.plane(A, size=(2.0, 2.0), n=(6, 5))
        args = tm.mesh_args(m)
        ref = tangents.compute_tangents(method="LENGYEL", space="TANGENT", **args)
        row = [label]
        for method in ("APPROXIMATE", "CHEAT"):
            f = tangents.compute_tangents(method=method, space="TANGENT", **args)
            row.append(f"{_angle(f.tangent, ref.tangent).max():.1f} / {_angle(f.bitangent, ref.bitangent).max():.1f}")
        mirrored = tm.plane(A @ np.diag([-1.0, 1.0]), size=(2.0, 2.0), n=(6, 5))
        margs = tm.mesh_args(mirrored)
        mref = tangents.compute_tangents(method="LENGYEL", space="TANGENT", **margs)
        mc = tangents.compute_tangents(method="CHEAT", space="TANGENT", **margs)
        row.append(f"{np.mean(mref.sign < 0):.0%} / {np.mean(mc.sign < 0):.0%}")
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _smooth_heights(size, seed):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size] / size
    waves = 0.5 + 0.25 * np.sin(2 * np.pi * (xx + 0.3 * yy)) * np.cos(2 * np.pi * 2 * yy) \
        + 0.15 * np.sin(2 * np.pi * 3 * (xx - yy))
    bumps = np.zeros((size, size))
    for cx, cy, r in zip(rng.uniform(0, 1, 10), rng.uniform(0, 1, 10), rng.uniform(0.05, 0.15, 10)):
        dx = (xx - cx + 0.5) % 1.0 - 0.5
        dy = (yy - cy + 0.5) % 1.0 - 0.5
        bumps += np.exp(-(dx * dx + dy * dy) / (2 * r * r))
    bumps = bumps / bumps.max()
    return {"waves": np.clip(waves, 0, 1), "bumps": bumps}


def danielsson_table(size):
    from scipy import ndimage

    lines = ["| volume | voxels | max error (voxel) | mean error (voxel) |", "|---|---:|---:|---:|"]
    worst = 0.0
    for seed in (1, 2):
        for name, h in _smooth_heights(size, seed).items():
            for slices in (16, 32):
                solid = dist.height_to_solid(h, slices)
                got = dist.danielsson(solid)
                exact = ndimage.distance_transform_edt(~solid)
                err = got - exact
                worst = max(worst, float(err.max()))
                lines.append(f"| {name} seed {seed}, D = {slices} | {size} x {size} x {slices} | "
                             f"{err.max():.3f} | {err.mean():.1e} |")
    lines.append(f"| **largest** | | **{worst:.3f}** | |")
    return lines


def ppdm_table(size):
    h = _smooth_heights(size, 3)["bumps"]
    H, m = 0.1, 1.0
    rng = np.random.default_rng(0)
    lines = ["| view elevation | slices | steps | refine | median hit error (texel) | 95th pct (texel) |",
             "|---|---:|---:|---:|---:|---:|"]
    for elev in (45.0, 15.0):
        e = math.radians(elev)
        n = 4000
        az = rng.uniform(0, 2 * np.pi, n)
        view = np.c_[np.cos(e) * np.cos(az), np.cos(e) * np.sin(az), np.full(n, math.sin(e))]
        uv0 = rng.uniform(0, 1, (n, 2))
        exact_uv, _, _ = rm.relief(h, H, m, uv0, view, steps=2048, refine_steps=30)
        for slices in (16, 64):
            vol = dist.distance_volume(h, slices)
            for steps in (32, 128):
                for refine in (0, 6):
                    uv, _, _ = st.sphere_trace_volume(vol, H, m, uv0, view, steps=steps, height=h,
                                                      refine_steps=refine)
                    err = np.linalg.norm(uv - exact_uv, axis=1) * size
                    lines.append(f"| {elev:g} deg | {slices} | {steps} | {refine} | {np.median(err):.3f} | "
                                 f"{np.percentile(err, 95):.3f} |")
    return lines


def sign_table():
    lines = ["| slope b_s | BumpKit normal tilt (deg) | normalize(b_s, b_t, 1) tilt (deg) | angle between (deg) |",
             "|---:|---:|---:|---:|"]
    for b in (0.1, 0.5, 1.0):
        good = np.array([-b, 0.0, 1.0]) / math.hypot(b, 1.0)
        slip = np.array([b, 0.0, 1.0]) / math.hypot(b, 1.0)
        lines.append(f"| {b:g} | {math.degrees(math.atan2(good[0], good[2])):.1f} | "
                     f"{math.degrees(math.atan2(slip[0], slip[2])):.1f} | "
                     f"{math.degrees(math.acos(np.dot(good, slip))):.1f} |")
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--size", type=int, default=64, help="height maps are size x size texels")
    args = parser.parse_args(argv)
    for title, lines in (("tangent methods on planes (max over corners)", tangent_table()),
                         ("Danielsson vs scipy's exact transform, smooth volumes", danielsson_table(args.size)),
                         ("PPDM hit error vs an exact intersection (H = 0.1, m = 1)", ppdm_table(args.size)),
                         ("sign of the texture-space normal", sign_table())):
        print(f"\n### {title}\n")
        print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
