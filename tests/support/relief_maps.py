# SPDX-License-Identifier: GPL-3.0-or-later
"""Generated height maps for accuracy tests and benchmarks (no parameter is tuned on them).

Each ``maker(size, seed)`` returns a ``(size, size)`` float64 map in [0, 1],
file row order: ``noise`` (white noise), ``terraces`` (random plateaus with
vertical jumps every 4 texels), ``walls`` (thin walls one texel wide on a low
floor), ``scanned`` (scanned-like relief: four octaves of smooth noise with a
1/f spectrum plus fine grain). :func:`noise_steps` makes rectangular maps of
noise with sharp steps for the shader tests.
"""

import numpy as np

from addon.core.texture import sample_bilinear, texel_centres_uv


def noise(size, seed):
    return np.random.default_rng(seed).random((size, size))


def terraces(size, seed):
    rng = np.random.default_rng(seed)
    n = max(size // 4, 1)
    levels = rng.integers(0, 4, size=(n, n)) / 3.0
    return np.kron(levels, np.ones((4, 4)))[:size, :size]


def walls(size, seed):
    rng = np.random.default_rng(seed)
    h = np.full((size, size), 0.1)
    h[rng.integers(0, size, max(2, size // 10)), :] = 1.0
    h[:, rng.integers(0, size, max(2, size // 10))] = 0.9
    return h


def scanned(size, seed):
    rng = np.random.default_rng(seed)
    out = np.zeros((size, size))
    s, t = texel_centres_uv(size, size)
    for octave in range(4):
        n = 2 ** (octave + 1)
        out += sample_bilinear(rng.random((n, n)), s, t, "repeat") / 2 ** octave
    out += 0.05 * rng.random((size, size))
    return (out - out.min()) / np.ptp(out)


MAPS = {"noise": noise, "terraces": terraces, "walls": walls, "scanned": scanned}


def noise_steps(rows, cols, seed, top_column=True):
    """Noise plus sharp steps in s and t, touching the borders (``top_column``: the last
    column at 1), ``(rows, cols)`` in [0, 1]."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:rows, 0:cols]
    h = 0.35 * rng.uniform(0.0, 1.0, (rows, cols))
    h += np.where(x < cols // 3, 0.5, 0.0) + np.where((y > rows // 2) & (x > cols // 2), 0.15, 0.0)
    if top_column:
        h[:, -1] = 1.0
    return np.clip(h, 0.0, 1.0)
