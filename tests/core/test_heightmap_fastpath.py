# SPDX-License-Identifier: GPL-3.0-or-later
"""The fast paths of heightmap.bake_normal_map (direct differences, float64
blocks, thread stripes) against an independent float64 reference.

Every 16-bit code of the default (exact) bake must be the nearest code of the
float64 normal, whatever the path: block size, stripes, edges, conventions.
"""

import numpy as np
import pytest

from addon.core import heightmap as hm

from slope_stencils import stencil_slopes


def reference(h, method, wrap, k, invert=False, directx=False):
    """Float64 unit normals (H, W, 3) by np.roll / edge padding, per conventions.md."""
    h = h.astype(np.float64)
    mode = "wrap" if wrap == "repeat" else "edge"
    p = np.pad(h, 1, mode=mode)

    def at(dr, dc):  # dr = -1: the row above (t + 1)
        return p[1 + dr:p.shape[0] - 1 + dr, 1 + dc:p.shape[1] - 1 + dc]

    bs, bt = stencil_slopes(at, method)
    sign = 1.0 if invert else -1.0
    n = np.stack([sign * k * bs, sign * k * bt, np.ones_like(bs)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    if directx:
        n[..., 1] *= -1
    return n


def codes16(n):
    return np.floor((n + 1.0) / 2.0 * 65535.0 + 0.5)


@pytest.fixture
def stripes(monkeypatch):
    """Force thread stripes on small maps (3 workers)."""
    monkeypatch.setattr(hm, "_THREAD_TEXELS", 1)
    monkeypatch.setattr(hm, "_MAX_THREADS", 3)
    monkeypatch.setattr(hm.os, "cpu_count", lambda: 3)


@pytest.mark.parametrize("method", hm.METHODS)
@pytest.mark.parametrize("wrap", hm.WRAPS)
@pytest.mark.parametrize("convention", hm.CONVENTIONS)
@pytest.mark.parametrize("block_rows", [None, 1, 5])
def test_16bit_codes_are_the_nearest(method, wrap, convention, block_rows, stripes):
    rng = np.random.default_rng(11)
    # 16-bit file heights, plus a few far-apart values (differences not exact in float32).
    h = (np.rint(rng.random((23, 37)) * 65535) / 65535).astype(np.float32)
    got = hm.bake_normal_map(h, strength=7.0, method=method, wrap=wrap, convention=convention,
                             bits=16, block_rows=block_rows)
    expect = codes16(reference(h, method, wrap, 7.0, directx=convention == "directx"))
    assert np.array_equal(got.astype(np.float64), expect)
    fast = hm.bake_normal_map(h, strength=7.0, method=method, wrap=wrap, convention=convention,
                              bits=16, block_rows=block_rows, exact=False)
    diff = np.abs(fast.astype(np.float64) - expect)
    assert diff.max() <= 1 and np.mean(diff > 0) < 1e-2


@pytest.mark.parametrize("strength", [0.0, 1e-25, 1e-3, -2.0, 1e20])
@pytest.mark.parametrize("invert", [False, True])
def test_extreme_strengths(strength, invert):
    h = np.random.default_rng(12).random((9, 14)).astype(np.float32)
    n = hm.bake_normal_map(h, strength=strength, invert=invert, bits=32)
    ref = reference(h, "central", "repeat", strength, invert=invert)
    assert np.isfinite(n).all()
    assert np.abs(n - ref).max() < 1e-5
    got = hm.bake_normal_map(h, strength=strength, invert=invert, bits=16)
    assert np.array_equal(got.astype(np.float64), codes16(ref))


@pytest.mark.parametrize("w", [1, 2, 3, 4])
@pytest.mark.parametrize("method", ["forward", "central"])
@pytest.mark.parametrize("wrap", hm.WRAPS)
def test_narrow_maps(w, method, wrap):
    h = np.random.default_rng(13).random((6, w)).astype(np.float32)
    n = hm.bake_normal_map(h, strength=3.0, method=method, wrap=wrap, bits=32)
    assert np.abs(n - reference(h, method, wrap, 3.0)).max() < 1e-5


@pytest.mark.parametrize("bits", [8, 16, 32])
@pytest.mark.parametrize("hybrid", hm.HYBRIDS)
def test_stripes_change_nothing(bits, hybrid, monkeypatch):
    h = np.random.default_rng(14).random((41, 30)).astype(np.float32)
    single = hm.bake_normal_map(h, strength=5, bits=bits, hybrid=hybrid, block_rows=4)
    monkeypatch.setattr(hm, "_THREAD_TEXELS", 1)
    monkeypatch.setattr(hm, "_MAX_THREADS", 4)
    monkeypatch.setattr(hm.os, "cpu_count", lambda: 4)
    assert len(hm._stripes(41, 4, 30)) == 4
    striped = hm.bake_normal_map(h, strength=5, bits=bits, hybrid=hybrid, block_rows=4)
    assert np.array_equal(single, striped)


def test_stripes_cover_every_row_once():
    for h, rows, workers in [(4096, 16, 8), (41, 4, 4), (5, 16, 3), (100, 7, 6)]:
        hm_max, hm_tex = hm._MAX_THREADS, hm._THREAD_TEXELS
        try:
            hm._MAX_THREADS, hm._THREAD_TEXELS = workers, 1
            spans = hm._stripes(h, rows, 10)
        finally:
            hm._MAX_THREADS, hm._THREAD_TEXELS = hm_max, hm_tex
        covered = np.concatenate([np.arange(a, b) for a, b in spans])
        assert np.array_equal(covered, np.arange(h))
        assert all(a % rows == 0 for a, _ in spans)  # stripes start on block boundaries


def test_float64_height_input():
    h = np.random.default_rng(15).random((12, 17))  # float64 heights
    got = hm.bake_normal_map(h, strength=2.0, bits=16)
    assert np.array_equal(got.astype(np.float64), codes16(reference(h, "central", "repeat", 2.0)))
