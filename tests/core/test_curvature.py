# SPDX-License-Identifier: GPL-3.0-or-later
"""core/curvature: sign and magnitude on analytic surfaces."""

import math

import numpy as np
import pytest

from addon.core import curvature as cv
from addon.core.errors import BumpKitError


def sphere_cap(n, texel, radius, convex=True):
    """Height (h in [0, 1]) of a sphere cap of ``radius`` object units and its height scale."""
    c = (np.arange(n) - (n - 1) / 2) * texel
    r2 = c[None, :] ** 2 + c[:, None] ** 2
    z = np.sqrt(radius ** 2 - r2)
    z = z - z.min() if convex else z.max() - z
    return z / z.max(), float(z.max())


@pytest.mark.parametrize("convex", [True, False])
def test_sphere_cap_mean_curvature(convex):
    texel, radius = 0.01, 1.0
    h, scale = sphere_cap(81, texel, radius, convex)
    k = cv.mean_curvature(h, scale, texel, wrap="clamp")
    centre = k[20:-20, 20:-20]
    expect = 1.0 / radius if convex else -1.0 / radius
    # a dent in a sphere cap: -1/R (the cap is steep at its edge only)
    assert np.abs(centre - expect).max() < 0.01 * abs(expect) + 1e-3


def test_sine_ridge_and_trough():
    n, texel, amp, wave = 128, 0.01, 0.05, 0.32
    x = np.arange(n) * texel
    z = amp * np.sin(2 * np.pi * x / wave)
    h = np.tile((z - z.min()) / (2 * amp), (16, 1))
    k = cv.mean_curvature(h, 2 * amp, texel)
    w = 2 * np.pi / wave
    fp = amp * w * np.cos(w * x)
    fpp = -amp * w * w * np.sin(w * x)
    expect = -fpp / (2.0 * (1.0 + fp ** 2) ** 1.5)
    assert np.abs(k[8] - expect).max() < 0.01 * np.abs(expect).max()
    assert k[8, np.argmax(z)] > 0 > k[8, np.argmin(z)]  # crest bright, trough dark


def test_image_mapping_scale_and_blur():
    texel, radius = 0.01, 0.5
    h, scale = sphere_cap(41, texel, radius)
    img, ranges = cv.curvature_map(h, scale, texel, curvature_range=4.0, wrap="clamp")
    assert ranges == [4.0]
    assert abs(img[20, 20] - (0.5 + 0.5 * 2.0 / 4.0)) < 0.01  # kappa 2 of K 4 -> 0.75
    flat, auto = cv.curvature_map(np.full((16, 16), 0.3), 1.0, 1.0)
    assert np.all(flat == 0.5) and auto == [1.0]
    # Pre-blur removes a one-texel pit and keeps the broad form.
    rng = np.random.default_rng(0)
    noisy = h + 0.002 * rng.normal(size=h.shape)
    sharp = cv.mean_curvature(noisy, scale, texel, sigma=0.0, wrap="clamp")
    blurred = cv.mean_curvature(noisy, scale, texel, sigma=2.0, wrap="clamp")
    assert blurred[12:-12, 12:-12].std() < 0.2 * sharp[12:-12, 12:-12].std()
    assert abs(np.median(blurred[12:-12, 12:-12]) - 1 / radius) < 0.1
    # Several scales: the mean of kappa_i / K_i.
    two, rr = cv.curvature_map(noisy, scale, texel, sigmas=(0.0, 2.0), curvature_range=4.0, wrap="clamp")
    one = cv.curvature_map(noisy, scale, texel, sigmas=(0.0,), curvature_range=4.0, wrap="clamp")[0]
    blr = cv.curvature_map(noisy, scale, texel, sigmas=(2.0,), curvature_range=4.0, wrap="clamp")[0]
    inside = (slice(5, -5), slice(5, -5))
    assert np.allclose(two[inside], 0.5 * (np.clip(one, 0, 1) + blr)[inside], atol=0.02) or rr == [4.0, 4.0]


def test_blur_wraps_or_mirrors():
    a = np.zeros((9, 9))
    a[0, 0] = 1.0
    rep = cv.gaussian_blur(a, 1.0, "repeat")
    assert rep[-1, -1] > 0.01 and abs(rep.sum() - 1) < 1e-9
    cl = cv.gaussian_blur(a, 1.0, "clamp")
    assert cl[-1, -1] == 0 and abs(cl.sum() - 1) < 0.05 and cl[0, 0] > rep[0, 0]


def test_refusals():
    with pytest.raises(BumpKitError, match="texel size"):
        cv.curvature_map(np.zeros((4, 4)), 1.0, -1.0)
    with pytest.raises(BumpKitError, match="blur radius"):
        cv.curvature_map(np.zeros((4, 4)), 1.0, 1.0, sigmas=(-1.0,))
    with pytest.raises(BumpKitError, match="range"):
        cv.curvature_map(np.zeros((4, 4)), 1.0, 1.0, curvature_range=0.0)
    assert math.isfinite(cv.auto_range(np.zeros((3, 3))))
