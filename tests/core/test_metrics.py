# SPDX-License-Identifier: GPL-3.0-or-later
"""Image metrics against known values and a direct, unvectorised SSIM."""

import math

import numpy as np
import pytest

from addon.core import metrics


def _rng():
    return np.random.default_rng(1234)


def test_identical_images():
    img = _rng().random((20, 24, 3))
    assert metrics.rmse(img, img) == 0.0
    assert metrics.psnr(img, img) == math.inf
    assert metrics.ssim(img, img) == pytest.approx(1.0, abs=1e-12)
    assert metrics.ssim(img, img, channels="mean") == pytest.approx(1.0, abs=1e-12)


def test_constant_offset_exact():
    img = _rng().random((16, 16, 3)) * 0.8
    off = img + 0.1
    assert metrics.rmse(img, off) == pytest.approx(0.1, rel=1e-12)
    # PSNR = 20 log10(1 / 0.1) = 20 dB exactly.
    assert metrics.psnr(img, off) == pytest.approx(20.0, rel=1e-12)
    assert metrics.psnr(img, img + 0.01) == pytest.approx(40.0, rel=1e-9)


def test_ssim_constant_images_analytic():
    # Flat images: variances and covariance vanish, so SSIM reduces to the
    # luminance term (2 mu_a mu_b + C1) / (mu_a^2 + mu_b^2 + C1).
    a = np.full((15, 15), 0.3)
    b = np.full((15, 15), 0.5)
    c1 = (0.01) ** 2
    expect = (2 * 0.3 * 0.5 + c1) / (0.3 ** 2 + 0.5 ** 2 + c1)
    assert metrics.ssim(a, b) == pytest.approx(expect, rel=1e-9)


def _ssim_direct(a, b):
    """SSIM map by the definition, one pixel and one window tap at a time."""
    h, w = a.shape
    r = 5
    sigma = 1.5
    c1 = 0.01 ** 2
    c2 = 0.03 ** 2

    def reflect(i, n):
        # numpy 'symmetric' padding: -1 -> 0, -2 -> 1, n -> n - 1, n + 1 -> n - 2
        while i < 0 or i >= n:
            i = -i - 1 if i < 0 else 2 * n - i - 1
        return i

    weights = {}
    total = 0.0
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            weights[dy, dx] = math.exp(-(dx * dx + dy * dy) / (2 * sigma * sigma))
            total += weights[dy, dx]
    out = np.zeros((h, w))
    for y in range(h):
        for x in range(w):
            ma = mb = saa = sbb = sab = 0.0
            for (dy, dx), wt in weights.items():
                yy = reflect(y + dy, h)
                xx = reflect(x + dx, w)
                wt = wt / total
                va = a[yy, xx]
                vb = b[yy, xx]
                ma += wt * va
                mb += wt * vb
                saa += wt * va * va
                sbb += wt * vb * vb
                sab += wt * va * vb
            var_a = saa - ma * ma
            var_b = sbb - mb * mb
            cov = sab - ma * mb
            out[y, x] = ((2 * ma * mb + c1) * (2 * cov + c2)) / ((ma * ma + mb * mb + c1) * (var_a + var_b + c2))
    return out


def test_ssim_against_direct_formula():
    rng = _rng()
    a = rng.random((9, 12))
    b = np.clip(a + 0.2 * rng.standard_normal((9, 12)), 0, 1)
    direct = _ssim_direct(a, b)
    fast = metrics.ssim_map(a, b)
    np.testing.assert_allclose(fast, direct, rtol=1e-9, atol=1e-12)
    assert metrics.ssim(a, b) == pytest.approx(direct.mean(), rel=1e-9)
    mask = np.zeros((9, 12), bool)
    mask[2:6, 3:10] = True
    assert metrics.ssim(a, b, mask) == pytest.approx(direct[mask].mean(), rel=1e-9)
    # Noise lowers SSIM well below 1.
    assert metrics.ssim(a, b) < 0.95


def test_ssim_luminance_and_mean():
    rng = _rng()
    a = rng.random((12, 12, 3))
    b = np.clip(a + 0.1 * rng.standard_normal((12, 12, 3)), 0, 1)
    lum = metrics.ssim(a, b)
    direct = _ssim_direct(a @ metrics.REC709, b @ metrics.REC709).mean()
    assert lum == pytest.approx(direct, rel=1e-9)
    per = np.mean([_ssim_direct(a[:, :, c], b[:, :, c]).mean() for c in range(3)])
    assert metrics.ssim(a, b, channels="mean") == pytest.approx(per, rel=1e-9)
    with pytest.raises(ValueError):
        metrics.ssim(a, b, channels="bogus")


def test_mask_restricts_pixels():
    a = np.zeros((10, 10, 3))
    b = np.zeros((10, 10, 3))
    b[:5] = 0.5  # differs on the top half only
    top = np.zeros((10, 10), bool)
    top[:5] = True
    assert metrics.rmse(a, b, top) == pytest.approx(0.5)
    assert metrics.rmse(a, b, ~top) == 0.0
    assert metrics.psnr(a, b, ~top) == math.inf
    # Whole image: half the pixels differ by 0.5 -> sqrt(0.125).
    assert metrics.rmse(a, b) == pytest.approx(math.sqrt(0.125))
    assert math.isnan(metrics.rmse(a, b, np.zeros((10, 10), bool)))
    with pytest.raises(ValueError):
        metrics.rmse(a, b, np.ones((9, 10), bool))
    with pytest.raises(ValueError):
        metrics.rmse(a, b[:9])


def test_compare_images_uses_coverage_of_either():
    ref = np.zeros((8, 8, 4))
    test = np.zeros((8, 8, 4))
    ref[2:4, 2:4] = (1, 1, 1, 1)        # 4 px of reference surface
    test[2:4, 2:6] = (1, 1, 1, 1)       # the same 4 px plus 4 px the reference lacks
    out = metrics.compare_images(test, ref)
    assert out["pixels"] == 8
    # 4 of 8 masked pixels differ by 1 in every channel.
    assert out["rmse"] == pytest.approx(math.sqrt(0.5))
    assert out["psnr"] == pytest.approx(20 * math.log10(1 / math.sqrt(0.5)))
    same = metrics.compare_images(ref, ref)
    assert same["psnr"] == math.inf and same["rmse"] == 0.0 and same["ssim"] == pytest.approx(1.0)
    # Alpha is composited: half-transparent white equals opaque grey 0.5.
    half = np.zeros((8, 8, 4))
    half[2:4, 2:4] = (1, 1, 1, 0.5)
    grey = np.zeros((8, 8, 4))
    grey[2:4, 2:4] = (0.5, 0.5, 0.5, 1)
    assert metrics.compare_images(half, grey)["rmse"] == 0.0


def test_error_image():
    a = np.zeros((4, 4, 4))
    b = np.zeros((4, 4, 4))
    b[..., :3] = (0.3, 0.6, 0.9)
    b[..., 3] = 1
    np.testing.assert_allclose(metrics.error_image(a, b), 0.6)


def test_erode_against_brute_force():
    rng = _rng()
    mask = rng.random((12, 15)) > 0.25
    for radius in (0, 1, 2):
        out = metrics.erode(mask, radius)
        for y in range(12):
            for x in range(15):
                y0, y1, x0, x1 = y - radius, y + radius, x - radius, x + radius
                inside = y0 >= 0 and x0 >= 0 and y1 < 12 and x1 < 15
                expect = inside and bool(mask[y0:y1 + 1, x0:x1 + 1].all())
                assert out[y, x] == expect, (radius, y, x)


def test_interior_psnr_ignores_the_outline():
    ref = np.zeros((20, 20, 4))
    ref[2:18, 2:18] = (0.5, 0.5, 0.5, 1)
    test = ref.copy()
    test[2, 2:18, :3] = 1.0            # an outline error
    assert metrics.compare_images(test, ref)["psnr"] < 30
    assert metrics.interior_psnr(test, ref, radius=2) == math.inf
    test[10, 10, :3] = 0.6             # one inside pixel off by 0.1: 12 x 12 = 144 px inside
    expect = 20 * math.log10(1 / math.sqrt(0.01 / 144))
    assert metrics.interior_psnr(test, ref, radius=2) == pytest.approx(expect)


def _renders(rng, shape=(96, 96, 3), sigma=0.04, share=0.8, own=0.02, offset=0.01):
    """A converged reference R, two seeds of it, and a test that shares seed 0's noise."""
    r = rng.random(shape) * 0.6 + 0.2
    n0, n1 = rng.normal(0.0, sigma, shape), rng.normal(0.0, sigma, shape)
    test = r + offset * np.sin(np.arange(shape[1]) / 3.0)[None, :, None] + share * n0 + rng.normal(0.0, own, shape)
    return r, r + n0, r + n1, test


@pytest.mark.parametrize("share", [0.0, 0.8, 1.0])
def test_mse_from_mean_recovers_the_distance_from_the_converged_reference(share):
    rng = _rng()
    r, ref, again, test = _renders(rng, share=share)
    truth = float(np.mean((test - r) ** 2))
    est = metrics.mse_from_mean(test, ref, again)
    assert est == pytest.approx(truth, rel=0.05)
    # The plain score against the seed-0 render is not that distance: shared noise flatters it
    # (share 1) and the reference's own noise adds to it (share 0).
    plain = metrics.rmse(test, ref) ** 2
    assert abs(plain - truth) > 0.2 * truth
    assert metrics.psnr_from_mean(test, ref, again) == pytest.approx(-10.0 * np.log10(truth), abs=0.25)


def test_mse_from_mean_of_the_reference_is_its_own_noise():
    rng = _rng()
    r, ref, again, _test = _renders(rng)
    floor = metrics.psnr(again, ref)
    assert metrics.psnr_from_mean(ref, ref, again) == pytest.approx(floor + 10.0 * np.log10(2.0), abs=1e-9)
    assert metrics.mse_from_mean(ref, ref, again) == pytest.approx(np.mean((ref - r) ** 2), rel=0.05)


def test_mse_from_mean_masks_and_unresolvable_estimates():
    rng = _rng()
    r, ref, again, test = _renders(rng)
    mask = np.zeros(r.shape[:2], bool)
    mask[10:50, 20:70] = True
    truth = float(np.mean(((test - r) ** 2)[mask]))
    assert metrics.mse_from_mean(test, ref, again, mask) == pytest.approx(truth, rel=0.1)
    assert math.isnan(metrics.mse_from_mean(test, ref, again, np.zeros_like(mask)))
    # A test closer to R than the two seeds can tell: the estimate may fall to 0 or below; no score then.
    assert math.isnan(metrics.psnr_from_mean(r, r + 0.0, r + 0.0))
    with pytest.raises(ValueError):
        metrics.mse_from_mean(test, ref[:, :5], again)
