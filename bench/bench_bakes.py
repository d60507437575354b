# SPDX-License-Identifier: GPL-3.0-or-later
"""Normal to height, ambient occlusion and curvature: times as ratios to baselines of the same run.

- integrate (``core.integrate.height_from_normals``, 16-bit normal codes to a
  height, repeat and clamp) at N^2 (default 4096) vs a numpy FFT round trip
  of the same size (``irfft2(rfft2(x))``, float64); goal: 4096^2 in <= 3 s.
  Also the round-trip error on three generated maps at 1024^2.
- AO (``core.ao.ambient_occlusion``) at 1024^2 vs Cycles' AO bake of the
  Displace relief of the same map (``tests/support/cycles_ao.py``), with
  the PSNR between them; goal: >= 30 dB at <= 0.2x Cycles' time.
  ``--no-cycles`` skips it.
- curvature (``core.curvature.curvature_map``, blur 0 and 2) at 1024^2 vs the
  same numpy FFT round trip at 1024^2.

Usage: ``.venv/bin/python bench/bench_bakes.py [--size N] [--ao-size N] [--samples S] [--no-cycles]``
"""

import argparse
import math
import os
import sys
import time

import numpy as np

from common import ROOT, best_of, save  # noqa: E402  (sets up paths)

sys.path.insert(0, os.path.join(ROOT, "tests", "support"))
from bake_relief import MAPS, smooth_noise  # noqa: E402

from addon.core import ao, curvature, heightmap, integrate  # noqa: E402


def fft_round_trip(x):
    return np.fft.irfft2(np.fft.rfft2(x), s=x.shape)


def round_trip_errors(n):
    out = {}
    for name, make in MAPS.items():
        h = make(n, seed=11)
        for wrap in heightmap.WRAPS:
            enc = heightmap.bake_normal_map(h.astype(np.float32), strength=8.0, wrap=wrap, bits=16)
            res = integrate.height_from_normals(enc, strength=8.0, wrap=wrap)
            g = res["height"] * res["scale"]
            d = (g - g.mean()) - (h - h.mean())
            out[f"{name}/{wrap}"] = float(np.sqrt(np.mean(d ** 2)))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=4096)
    ap.add_argument("--ao-size", type=int, default=1024)
    ap.add_argument("--samples", type=int, default=128)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-cycles", action="store_true")
    ap.add_argument("--ao-only", action="store_true", help="skip the integration part")
    args = ap.parse_args()
    res = {"size": args.size}
    if not args.ao_only:
        integrate_part(args, res)
    ao_part(args, res)
    save("bench_bakes", res)


def integrate_part(args, res):
    n = args.size
    h = smooth_noise(n, seed=1).astype(np.float32)
    enc = heightmap.bake_normal_map(h, strength=8.0, bits=16)
    t_fft, _ = best_of(lambda: fft_round_trip(h), args.repeat)
    res["fft_round_trip_s"] = t_fft
    for wrap in heightmap.WRAPS:
        t0 = time.perf_counter()
        integrate.height_from_normals(enc, strength=8.0, wrap=wrap)
        first = time.perf_counter() - t0
        t, _ = best_of(lambda: integrate.height_from_normals(enc, strength=8.0, wrap=wrap), args.repeat)
        res[f"integrate_{wrap}_first_s"] = first
        res[f"integrate_{wrap}_s"] = t
        res[f"integrate_{wrap}_vs_fft"] = t / t_fft
        print(f"integrate {wrap} {n}^2: {t:.2f} s = {t / t_fft:.2f}x numpy FFT round trip ({t_fft:.2f} s); "
              f"first call {first:.2f} s")
    del enc
    res["round_trip_rmse_1024_16bit"] = round_trip_errors(1024)
    print("round trip RMSE (height range 1):", res["round_trip_rmse_1024_16bit"])


def ao_part(args, res):
    m = args.ao_size
    texel = 2.0 / m
    hs = smooth_noise(m, seed=2).astype(np.float32)
    radius = 16 * texel
    t_ao, ours = best_of(lambda: ao.ambient_occlusion(hs, 0.1, texel, radius=radius), 1)
    res["ao_s"] = t_ao
    t_fft_m, _ = best_of(lambda: fft_round_trip(hs), args.repeat)
    res["ao_vs_fft"] = t_ao / t_fft_m
    print(f"AO {m}^2, radius 16 texels, 16 directions: {t_ao:.2f} s ({t_ao / t_fft_m:.1f}x FFT round trip)")
    t_cv, _ = best_of(lambda: curvature.curvature_map(hs, 0.05, texel, sigmas=(0.0, 2.0)), args.repeat)
    res["curvature_s"] = t_cv
    res["curvature_vs_fft"] = t_cv / t_fft_m
    print(f"curvature {m}^2, 2 scales: {t_cv:.2f} s ({t_cv / t_fft_m:.1f}x FFT round trip)")
    if not args.no_cycles:
        sys.path.insert(0, os.path.join(ROOT, "tests", "blender"))
        import conftest  # noqa: F401  (bundled OpenImageIO, bpy)
        import bpy

        from cycles_ao import cycles_ao

        bpy.ops.wm.read_factory_settings(use_empty=True)
        baked, t_cy, _z = cycles_ao(hs, 0.1, texel, radius, samples=args.samples)
        inner = (slice(1, -1), slice(1, -1))
        mse = float(np.mean((ours[inner] - baked[inner]) ** 2))
        psnr = -10 * math.log10(mse)
        # Each Cycles sample is a 0/1 visibility: its noise variance is p (1 - p) / S.
        # Taking it out of the MSE gives the PSNR against a noise-free bake.
        p = baked[inner].astype(np.float64)
        noise = float(np.mean(p * (1 - p))) / args.samples
        clean = -10 * math.log10(max(mse - noise, 1e-12))
        floor = -10 * math.log10(max(noise, 1e-12))
        res.update(cycles_s=t_cy, cycles_samples=args.samples, ao_vs_cycles=t_ao / t_cy, ao_psnr_vs_cycles=psnr,
                   ao_psnr_vs_noise_free_cycles=clean, cycles_noise_psnr_floor=floor)
        print(f"Cycles AO bake {m}^2, {args.samples} samples: {t_cy:.1f} s; ours {t_ao / t_cy:.3f}x, "
              f"PSNR {psnr:.1f} dB (Cycles' own noise alone: {floor:.1f} dB; without it: {clean:.1f} dB)")


if __name__ == "__main__":
    main()
