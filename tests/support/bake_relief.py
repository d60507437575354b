# SPDX-License-Identifier: GPL-3.0-or-later
"""Height maps the project has never seen, made on demand (tests and benchmarks).

- ``smooth_noise``: spectral noise with a power-law spectrum (tiles).
- ``sharp_steps``: plateaus with vertical walls: stripes, a disc, a square (tiles).
- ``scanned``: what a scan looks like: broad forms, pores and pits, grain.
Each is float64 in [0, 1], (n, n), from a seeded generator.
"""

import numpy as np


def _normalise(h):
    h = h - h.min()
    return h / h.max()


def smooth_noise(n, seed=0, beta=3.0):
    rng = np.random.default_rng(seed)
    f = np.fft.fftfreq(n)
    r = np.sqrt(f[:, None] ** 2 + f[None, :] ** 2)
    r[0, 0] = 1.0
    spec = (rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))) / r ** (beta / 2)
    spec[0, 0] = 0.0
    return _normalise(np.fft.ifft2(spec).real)


def sharp_steps(n, seed=0):
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:n, 0:n] / n
    cx, cy = rng.uniform(0.3, 0.7, 2)
    h = 0.3 * (np.sin(2 * np.pi * 2 * (x + rng.uniform())) > 0)
    h += 0.3 * (((x - cx) ** 2 + (y - cy) ** 2) < 0.05)
    h += 0.2 * ((y * 3 + rng.uniform()) % 1 > 0.5)
    h += 0.2 * ((np.abs(x - 0.25) < 0.1) & (np.abs(y - 0.7) < 0.12))
    return _normalise(h)


def scanned(n, seed=0):
    rng = np.random.default_rng(seed)
    h = 0.6 * smooth_noise(n, seed, beta=3.5)
    h += 0.25 * smooth_noise(n, seed + 1, beta=2.0)
    pits = rng.random((n, n)) < 0.002
    k = np.fft.fftfreq(n)
    blob = np.exp(-(k[:, None] ** 2 + k[None, :] ** 2) * (n / 3.0) ** 2)
    h -= 0.3 * np.clip(np.fft.ifft2(np.fft.fft2(pits) * blob).real * 6.0, 0, 1)
    h += 0.02 * rng.normal(size=(n, n))
    return _normalise(h)


MAPS = {"smooth_noise": smooth_noise, "sharp_steps": sharp_steps, "scanned": scanned}
