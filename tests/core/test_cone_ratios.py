# SPDX-License-Identifier: GPL-3.0-or-later
"""CONE's cone ratios (core/distance.cone_ratios) against a brute force over the wrapped window
and against the former whole-map passes, on generated maps no parameter was tuned on."""

import numpy as np
import pytest

from addon.core import distance
from bake_relief import scanned, sharp_steps
from relief_maps import noise, walls


def brute_force(h, radius, wrap):
    """min |q - p| / (h(q) - h(p)) over the texels q within ``radius`` (wrapped or clamped) that
    are higher, capped at ``radius``: one texel at a time."""
    rows, cols = h.shape
    out = np.full(h.shape, float(radius))
    dy, dx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    d = np.hypot(dy, dx)
    keep = (d > 0) & (d <= radius)
    dy, dx, d = dy[keep], dx[keep], d[keep]
    for i in range(rows):
        for j in range(cols):
            if wrap == "repeat":
                q = h[(i + dy) % rows, (j + dx) % cols]
            else:
                q = h[np.clip(i + dy, 0, rows - 1), np.clip(j + dx, 0, cols - 1)]
            up = q > h[i, j]
            if up.any():
                out[i, j] = min(radius, float(np.min(d[up] / (q[up] - h[i, j]))))
    return out


@pytest.mark.parametrize("wrap", ["repeat", "clamp"])
def test_cone_ratios_equal_the_brute_force(wrap):
    h = np.random.default_rng(11).random((9, 13)) ** 2
    np.testing.assert_allclose(distance.cone_ratios(h, 5, wrap), brute_force(h, 5, wrap), rtol=1e-6)
    # A radius past the map's size: the window wraps (or clamps) more than once.
    np.testing.assert_allclose(distance.cone_ratios(h, 16, wrap), brute_force(h, 16, wrap), rtol=1e-6)


@pytest.mark.parametrize("wrap", ["repeat", "clamp"])
@pytest.mark.parametrize("maker", [noise, walls, sharp_steps, scanned])
def test_cone_ratios_equal_the_former_passes(maker, wrap):
    h = maker(96, 3).astype(np.float32)[:70]  # 70 x 96: blocks of rows end inside the map
    new = distance.cone_ratios(h, 12, wrap)
    former = distance.cone_ratios(h, 12, wrap, former=True)
    np.testing.assert_allclose(new, former, rtol=1e-6, atol=0.0)
    assert new.dtype == np.float32 and np.all(new >= 1.0 / np.sqrt(2.0) - 1e-6) and np.all(new <= 12.0)


def test_cone_ratios_in_blocks_of_rows_match_one_block():
    h = np.random.default_rng(2).random((75, 1100)).astype(np.float32)  # 29 rows a block: three blocks
    whole = distance.cone_ratios(h, 3, "repeat", former=True)
    np.testing.assert_allclose(distance.cone_ratios(h, 3, "repeat"), whole, rtol=1e-6, atol=0.0)
