# SPDX-License-Identifier: GPL-3.0-or-later
"""Slope images: their bilinear sample against central differences of bilinear height samples."""

import numpy as np
import pytest

from addon.core import raymarch as rm
from addon.core.slopes import central_slopes, slope_transform, slope_uv
from addon.core.texture import sample_bilinear

ROWS, COLS = 37, 53  # not square, not a power of two: a swapped axis shows


def _noise(seed=3):
    return np.random.default_rng(seed).uniform(0.0, 1.0, (ROWS, COLS))


def _steps():
    """Sharp steps in both directions, touching every border."""
    y, x = np.mgrid[0:ROWS, 0:COLS]
    h = np.where(x < 7, 0.9, 0.1) + np.where(y > ROWS - 5, 0.05, 0.0)
    h[:, -1] = 1.0
    h[0, :] = 0.0
    h[10:14, 20:30] = 0.6
    return h


def _uvs(wrap, n=4000, seed=5):
    """Random UVs, a third of them within one texel of a border (and beyond it for repeat)."""
    rng = np.random.default_rng(seed)
    lo, hi = (-1.3, 2.4) if wrap == "repeat" else (0.0, 1.0)
    uv = rng.uniform(lo, hi, (n, 2))
    k = n // 3
    edge = rng.integers(0, 2, (k, 2)).astype(float)
    uv[:k] = edge + rng.uniform(-1.0, 1.0, (k, 2)) * np.array([1.0 / COLS, 1.0 / ROWS])
    if wrap == "clamp":
        # Inside [0, 1] (the shaded part) and up to two texels outside (masked, still finite).
        uv[:k] = np.clip(uv[:k], -2.0 / COLS, 1.0 + 2.0 / ROWS)
    return uv


def _central_differences(height, uv, wrap):
    s, t = uv[:, 0], uv[:, 1]
    ds, dt = 1.0 / COLS, 1.0 / ROWS
    h_s = (sample_bilinear(height, s + ds, t, wrap) - sample_bilinear(height, s - ds, t, wrap)) * (0.5 * COLS)
    h_t = (sample_bilinear(height, s, t + dt, wrap) - sample_bilinear(height, s, t - dt, wrap)) * (0.5 * ROWS)
    return h_s, h_t


def _sampled_slopes(height, uv, wrap):
    d_s, d_t = central_slopes(height, wrap)
    s, t = slope_uv(uv[:, 0], uv[:, 1], height.shape, wrap)
    return sample_bilinear(d_s, s, t, wrap), sample_bilinear(d_t, s, t, wrap)


@pytest.mark.parametrize("wrap", ["repeat", "clamp"])
@pytest.mark.parametrize("make", [_noise, _steps])
def test_one_read_equals_four(make, wrap):
    height = make()
    uv = _uvs(wrap)
    h_s, h_t = _central_differences(height, uv, wrap)
    g_s, g_t = _sampled_slopes(height, uv, wrap)
    assert np.abs(h_s).max() > 5.0 and np.abs(h_t).max() > 5.0  # the maps have real slopes
    np.testing.assert_allclose(g_s, h_s, rtol=0, atol=1e-5)
    np.testing.assert_allclose(g_t, h_t, rtol=0, atol=1e-5)


@pytest.mark.parametrize("wrap", ["repeat", "clamp"])
def test_shading_normal_from_slopes(wrap):
    """The slopes put into surface_normal's formula give surface_normal's normals."""
    height, H = _steps(), 0.05
    uv = _uvs(wrap, n=1500, seed=9)
    S, T, N = np.array([2.0, 0.1, 0.0]), np.array([0.0, 1.5, 0.2]), np.array([0.0, -0.1, 1.0])
    ref = rm.surface_normal(height, H, uv, S, T, N, wrap=wrap)
    g_s, g_t = _sampled_slopes(height, uv, wrap)
    n_unit = N / np.linalg.norm(N)
    n = np.cross(S + (H * g_s)[:, None] * n_unit, T + (H * g_t)[:, None] * n_unit)
    n *= np.sign(n @ n_unit)[:, None]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    np.testing.assert_allclose(n, ref, rtol=0, atol=1e-9)


def test_texel_values_by_hand():
    """Row 0 is t = 1: D_t at a texel is (row above - row below) * H / 2."""
    height = np.zeros((4, 5))
    height[1, 2] = 1.0
    d_s, d_t = central_slopes(height, "repeat")
    assert d_s[1, 1] == pytest.approx(2.5) and d_s[1, 3] == pytest.approx(-2.5)
    assert d_t[2, 2] == pytest.approx(2.0) and d_t[0, 2] == pytest.approx(-2.0)
    assert d_s[1, 2] == 0.0 and d_t[1, 2] == 0.0
    # Repeat wraps: the texel left of column 0 is column 4.
    height = np.zeros((4, 5))
    height[0, 4] = 1.0
    d_s, _ = central_slopes(height, "repeat")
    assert d_s[0, 0] == pytest.approx(-2.5)


def test_clamp_needs_the_ring():
    """Without the one-texel ring, a clamped slope image is wrong within half a texel of a border."""
    height = _steps()
    d_s, d_t = central_slopes(height, "clamp")
    assert d_s.shape == (ROWS + 2, COLS + 2) and d_t.shape == (ROWS + 2, COLS + 2)
    assert np.all(d_s[:, 0] == 0.0) and np.all(d_s[:, -1] == 0.0)
    assert np.all(d_t[0, :] == 0.0) and np.all(d_t[-1, :] == 0.0)
    inner_s = d_s[1:-1, 1:-1]
    s = np.full(20, 1.0 - 0.25 / COLS)
    t = np.linspace(0.1, 0.9, 20)
    h_s, _ = _central_differences(height, np.stack([s, t], axis=1), "clamp")
    naive = sample_bilinear(inner_s, s, t, "clamp")
    assert np.abs(naive - h_s).max() > 1.0
    assert slope_transform((ROWS, COLS), "repeat") == (1.0, 0.0, 1.0, 0.0)


def test_bad_input():
    with pytest.raises(ValueError):
        central_slopes(np.zeros((3, 3)), "mirror")
    with pytest.raises(ValueError):
        central_slopes(np.zeros(5), "repeat")
    with pytest.raises(ValueError):
        slope_transform((3, 3), "mirror")
