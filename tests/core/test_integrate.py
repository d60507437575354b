# SPDX-License-Identifier: GPL-3.0-or-later
"""core/integrate: the height comes back from the normal map bake-normal made."""

import numpy as np
import pytest

from addon.core import heightmap as hm
from addon.core import integrate as ig
from addon.core.errors import BumpKitError, InvalidImageError

from bake_relief import MAPS, sharp_steps, smooth_noise


def round_trip_rmse(h, k, method, wrap, bits, convention="opengl", hybrid="none", invert=False):
    enc = hm.bake_normal_map(h.astype(np.float32), strength=k, method=method, wrap=wrap, bits=bits,
                             convention=convention, hybrid=hybrid, invert=invert)
    res = ig.height_from_normals(enc, strength=k, method=method, wrap=wrap, convention=convention,
                                 hybrid=hybrid, invert=invert)
    g = res["height"] * res["scale"]
    d = (g - g.mean()) - (h - h.mean())
    return float(np.sqrt(np.mean(d ** 2)) / (h.max() - h.min()))


@pytest.mark.parametrize("name", sorted(MAPS))
@pytest.mark.parametrize("method", hm.METHODS)
@pytest.mark.parametrize("wrap,goal", [("repeat", 0.01), ("clamp", 0.03)])
def test_round_trip_goal_8bit(name, method, wrap, goal):
    h = MAPS[name](128, seed=3)
    assert round_trip_rmse(h, 6.0, method, wrap, 8) <= goal


@pytest.mark.parametrize("method", hm.METHODS)
@pytest.mark.parametrize("wrap", hm.WRAPS)
def test_float_normals_invert_the_operator_exactly(method, wrap):
    # A height without energy at the frequencies a kernel cannot see (the
    # Nyquist rows and columns): the inverse is exact to rounding.
    n = 64
    h = smooth_noise(n, seed=5, beta=4.0)
    spec = np.fft.fft2(h)
    f = np.abs(np.fft.fftfreq(n))
    spec[f > 0.4, :] = 0
    spec[:, f > 0.4] = 0
    h = np.fft.ifft2(spec).real
    if wrap == "clamp":
        # Clamped maps: a symmetric (mirrored) field is what the DCT basis holds.
        h = h[: n // 2, : n // 2]
    bs, bt = hm.slopes(h.astype(np.float32), method=method, wrap=wrap)
    g = ig.integrate_slopes(bs, bt, method, wrap, damping=0.0)
    d = g - (h - h.mean())
    assert np.sqrt(np.mean(d ** 2)) < 2e-5 * (h.max() - h.min())


def test_clamp_solve_is_least_squares():
    # The normal equations hold: D^T (D g - b) = 0 for noisy, non-integrable slopes.
    rng = np.random.default_rng(1)
    bs, bt = rng.normal(size=(2, 24, 20)).astype(np.float32)
    for method in hm.METHODS:
        g = ig.integrate_slopes(bs, bt, method, "clamp", damping=0.0)
        gs, gt = hm.slopes(g.astype(np.float32), method=method, wrap="clamp")
        resid = ig.divergence(gs - bs, gt - bt, method, "clamp")
        assert np.abs(resid).max() < 1e-4, method
        # and a small change of g only raises the residual
        base = np.sum((gs - bs) ** 2) + np.sum((gt - bt) ** 2)
        g2 = g + 1e-2 * rng.normal(size=g.shape)
        gs2, gt2 = hm.slopes(g2.astype(np.float32), method=method, wrap="clamp")
        assert np.sum((gs2 - bs) ** 2) + np.sum((gt2 - bt) ** 2) > base


@pytest.mark.parametrize("shape", [(24, 20), (13, 31)])
def test_clamp_solve_in_many_blocks_is_the_same_least_squares(monkeypatch, shape):
    # Blocks of a few rows, handed to worker threads, on non-square maps (odd and
    # even sides): the same solution as one block, and it satisfies the normal equations.
    rng = np.random.default_rng(2)
    bs, bt = rng.normal(size=(2,) + shape).astype(np.float32)
    whole = {m: ig.integrate_slopes(bs, bt, m, "clamp", damping=0.0) for m in hm.METHODS}
    monkeypatch.setattr(ig, "_BLOCK_ELEMENTS", 40)
    assert len(ig._row_blocks(*shape)) > 4
    for method in hm.METHODS:
        g = ig.integrate_slopes(bs, bt, method, "clamp", damping=0.0)
        assert np.abs(g - whole[method]).max() <= 1e-12 * np.abs(whole[method]).max()
        gs, gt = hm.slopes(g.astype(np.float32), method=method, wrap="clamp")
        resid = ig.divergence(gs - bs, gt - bt, method, "clamp")
        # (float32 slopes of g: rounding of about 1e-7 relative, amplified by the solve)
        assert np.abs(resid).max() < 1e-3 * np.abs(ig.divergence(bs, bt, method, "clamp")).max()


def test_noise_does_not_blow_up():
    # Non-integrable noise on the slopes of a smooth map: the error stays of
    # the order of the noise (least squares drops the curl part).
    h = smooth_noise(128, seed=2)
    bs, bt = hm.slopes(h.astype(np.float32), method="central")
    rng = np.random.default_rng(0)
    sigma = 0.002
    for wrap in hm.WRAPS:
        g = ig.integrate_slopes(bs + rng.normal(0, sigma, bs.shape), bt + rng.normal(0, sigma, bt.shape),
                                "central", wrap)
        d = g - (h - h.mean())
        assert np.sqrt(np.mean(d ** 2)) < 5 * sigma


@pytest.mark.parametrize("convention", hm.CONVENTIONS)
@pytest.mark.parametrize("hybrid", hm.HYBRIDS)
def test_conventions_hybrids_invert_and_16bit(convention, hybrid):
    h = sharp_steps(96, seed=1)
    assert round_trip_rmse(h, 5.0, "central", "repeat", 16, convention, hybrid) < 0.003
    assert round_trip_rmse(1 - h, 5.0, "central", "repeat", 16, convention, hybrid, invert=True) < 0.003


def test_wrong_convention_is_visibly_wrong():
    h = smooth_noise(64, seed=4)
    enc = hm.bake_normal_map(h.astype(np.float32), strength=4, convention="directx", bits=16)
    right = ig.height_from_normals(enc, strength=4, convention="directx")["height"]
    wrong = ig.height_from_normals(enc, strength=4, convention="opengl")["height"]
    err = lambda g: np.sqrt(np.mean(((g - g.mean()) - (h - h.mean())) ** 2))  # noqa: E731
    assert err(right) < 0.002 < 0.05 < err(wrong)


def test_fit_offset_keeps_scale_stretch_fills_range():
    h = 0.2 + 0.5 * smooth_noise(64, seed=6)
    enc = hm.bake_normal_map(h.astype(np.float32), strength=3, bits=32)
    off = ig.height_from_normals(enc, strength=3, fit="offset")
    assert off["scale"] == 1.0 and abs(off["range"] - 0.5) < 0.01
    assert off["height"].min() == 0 and abs(off["height"].max() - 0.5) < 0.01
    st = ig.height_from_normals(enc, strength=3, fit="stretch")
    assert st["height"].max() == 1 and abs(st["scale"] - 0.5) < 0.01
    # Too steep for the strength given: offset divides by the range and says so.
    big = ig.height_from_normals(enc, strength=1, fit="offset")
    assert abs(big["scale"] - 1.5) < 0.03 and big["height"].max() == 1


def test_8bit_flat_code_reads_as_flat():
    # A flat map with a clamped edge: code 128 must not integrate to a ramp.
    enc = hm.bake_normal_map(np.full((32, 40), 0.5, np.float32), strength=5, wrap="clamp", bits=8)
    assert (enc[..., :2] == 128).all()
    res = ig.height_from_normals(enc, strength=5, wrap="clamp")
    assert res["range"] < 1e-9


def test_refusals():
    with pytest.raises(BumpKitError, match="method"):
        ig.height_from_normals(np.zeros((4, 4, 3), np.uint8), method="prewitt")
    with pytest.raises(BumpKitError, match="strength"):
        ig.height_from_normals(np.zeros((4, 4, 3), np.uint8), strength=0.0)
    with pytest.raises(InvalidImageError):
        ig.height_from_normals(np.zeros((4, 4), np.uint8))
    bad = np.zeros((4, 4, 3), np.float32)
    bad[1, 1, 0] = np.nan
    with pytest.raises(InvalidImageError, match="not finite"):
        ig.height_from_normals(bad)


@pytest.mark.parametrize("bits", [8, 16])
@pytest.mark.parametrize("convention", hm.CONVENTIONS)
def test_code_path_equals_decode_path(bits, convention):
    h = sharp_steps(40, seed=8)
    enc = hm.bake_normal_map(h.astype(np.float32), strength=7, bits=bits, convention=convention)
    fast = ig.slopes_from_codes(enc, 7.0, False, convention)
    slow = ig.slopes_from_normals(ig.decode_normals(enc, convention), 7.0, False)
    for a, b in zip(fast, slow):
        assert np.abs(a - b).max() < 1e-5
