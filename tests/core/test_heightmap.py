# SPDX-License-Identifier: GPL-3.0-or-later
"""Height to normal (addon/core/heightmap.py) against analytic gradients and brute force.

Arrays are in file row order: row 0 is the top (t = 1), so the texel above
(t + 1) is the previous row, and x = column, y = -row in the formulas below.
"""

import numpy as np
import pytest

from addon.core import heightmap as hm
from addon.core.errors import BumpKitError, InvalidImageError

from slope_stencils import stencil_slopes


def brute_force(h, method, wrap, k, invert=False):
    """Float64 reference: every neighbour by explicit index arithmetic."""
    H, W = h.shape
    h = h.astype(np.float64)
    rows = np.arange(H)[:, None]
    cols = np.arange(W)[None, :]

    def at(dr, dc):  # dr = -1 is the row above (t + 1)
        r, c = rows + dr, cols + dc
        if wrap == "repeat":
            r, c = r % H, c % W
        else:
            r, c = np.clip(r, 0, H - 1), np.clip(c, 0, W - 1)
        return h[r, c]

    bs, bt = stencil_slopes(at, method)
    if invert:
        bs, bt = -bs, -bt
    n = np.stack([-k * bs, -k * bt, np.ones_like(bs)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def grid(H, W):
    """x (columns, rightward) and y (upward, = -row) of every texel, float64 (H, W)."""
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    return x, -y


@pytest.mark.parametrize("method", hm.METHODS)
def test_plane_exact_for_every_method(method):
    # h = a x + b y: every method's per-texel slope is exactly (a, b) away from the edges.
    x, y = grid(40, 50)
    a, b = 0.004, -0.007
    h = 0.5 + a * x + b * y
    k = 30.0
    n = hm.normals_from_height(h.astype(np.float32), strength=k, method=method, wrap="clamp")
    expect = np.array([-k * a, -k * b, 1.0]) / np.sqrt((k * a) ** 2 + (k * b) ** 2 + 1)
    inner = n[2:-2, 2:-2].reshape(-1, 3)
    assert np.abs(inner - expect).max() < 2e-4
    # Clamp edge: the last column repeats, so the forward slope in s is 0 there.
    if method == "forward":
        assert np.allclose(n[5, -1, 0], 0.0, atol=1e-6)


@pytest.mark.parametrize("method", hm.METHODS)
def test_sine_field_closed_form(method):
    # h = A sin(wx x) sin(wy y), periodic on the grid (repeat). Each method's
    # response to a sinusoid is known in closed form.
    H, W = 32, 48
    x, y = grid(H, W)
    A, wx, wy = 0.4, 2 * np.pi * 3 / W, 2 * np.pi * 2 / H
    h = 0.5 + A * np.sin(wx * x) * np.sin(wy * y)
    if method == "forward":
        bs = A * (np.sin(wx * (x + 1)) - np.sin(wx * x)) * np.sin(wy * y)
        bt = A * np.sin(wx * x) * (np.sin(wy * (y + 1)) - np.sin(wy * y))
    else:
        smooth = {"central": lambda w: 1.0, "sobel": lambda w: (2 + 2 * np.cos(w)) / 4,
                  "scharr": lambda w: (10 + 6 * np.cos(w)) / 16}[method]
        bs = A * np.cos(wx * x) * np.sin(wx) * np.sin(wy * y) * smooth(wy)
        bt = A * np.sin(wx * x) * np.cos(wy * y) * np.sin(wy) * smooth(wx)
    k = 5.0
    expect = np.stack([-k * bs, -k * bt, np.ones_like(bs)], -1)
    expect /= np.linalg.norm(expect, axis=-1, keepdims=True)
    n = hm.normals_from_height(h.astype(np.float32), strength=k, method=method, wrap="repeat")
    assert np.abs(n - expect).max() < 2e-5
    # And the discrete slopes approach the analytic derivative as the frequency drops.
    bs_num, bt_num = hm.slopes(h.astype(np.float32), method=method)
    assert np.abs(bs_num - bs).max() < 2e-6 and np.abs(bt_num - bt).max() < 2e-6


@pytest.mark.parametrize("method", ["central", "sobel", "scharr"])
def test_cone_slopes_radial(method):
    # h = 1 - r / R: the gradient has magnitude 1/R and points to the apex.
    H = W = 65
    x, y = grid(H, W)
    cx, cy = 32.0, -32.0
    R = 40.0
    r = np.maximum(np.hypot(x - cx, y - cy), 1e-9)
    h = np.clip(1.0 - r / R, 0.0, 1.0)
    bs, bt = hm.slopes(h.astype(np.float32), method=method, wrap="clamp")
    ring = (r > 6) & (r < 30)
    ex, ey = -(x - cx) / (R * r), -(y - cy) / (R * r)
    err = np.hypot(bs - ex, bt - ey)[ring]
    # The cone is not linear on the grid: the error falls like 1 / r.
    assert err.max() < 0.012 / R * 4
    assert np.median(err) < 0.2 / R


@pytest.mark.parametrize("method", hm.METHODS)
@pytest.mark.parametrize("wrap", hm.WRAPS)
@pytest.mark.parametrize("block_rows", [None, 1, 7])
def test_matches_brute_force_random(method, wrap, block_rows):
    h = np.random.default_rng(7).random((23, 31)).astype(np.float32)
    n = hm.bake_normal_map(h, strength=2.5, method=method, wrap=wrap, bits=32, block_rows=block_rows)
    ref = brute_force(h, method, wrap, 2.5)
    assert n.dtype == np.float32 and n.shape == (23, 31, 3)
    assert np.abs(n - ref).max() < 2e-6


def test_repeat_edges_see_the_other_side():
    h = np.zeros((8, 8), np.float32)
    h[:, 0] = 1.0  # a ridge on the left edge
    n_rep = hm.normals_from_height(h, strength=1, method="central", wrap="repeat")
    n_cl = hm.normals_from_height(h, strength=1, method="central", wrap="clamp")
    # The last column's right neighbour is column 0 when tiling: it slopes up to the right.
    assert n_rep[3, -1, 0] < -0.4
    assert n_cl[3, -1, 0] == pytest.approx(0.0, abs=1e-7)


def test_invert_flips_both_slopes():
    h = np.random.default_rng(3).random((16, 16)).astype(np.float32)
    a = hm.normals_from_height(h, strength=3)
    b = hm.normals_from_height(h, strength=3, invert=True)
    assert np.allclose(b[..., :2], -a[..., :2], atol=1e-7)
    assert np.allclose(b[..., 2], a[..., 2])
    assert np.allclose(hm.normals_from_height(1.0 - h, strength=3), b, atol=1e-6)


def test_directx_negates_green_only():
    h = np.random.default_rng(4).random((16, 16)).astype(np.float32)
    gl = hm.bake_normal_map(h, strength=3, bits=16)
    dx = hm.bake_normal_map(h, strength=3, bits=16, convention="directx")
    assert np.array_equal(gl[..., 0], dx[..., 0]) and np.array_equal(gl[..., 2], dx[..., 2])
    # (n + 1) / 2 and (-n + 1) / 2 sum to 1: codes sum to the largest code (+-1 from rounding ties).
    assert np.abs(gl[..., 1].astype(int) + dx[..., 1].astype(int) - 65535).max() <= 1
    assert np.allclose(hm.decode_normal_map(dx, "directx"), hm.decode_normal_map(gl), atol=1e-4)


@pytest.mark.parametrize("bits,top", [(8, 255), (16, 65535)])
def test_integer_codes_rounded_to_nearest_and_round_trip(bits, top):
    h = np.random.default_rng(5).random((40, 40)).astype(np.float32)
    codes = hm.bake_normal_map(h, strength=4, method="sobel", bits=bits)
    assert codes.dtype == (np.uint8 if bits == 8 else np.uint16)
    ref = brute_force(h, "sobel", "repeat", 4)
    expect = np.floor((ref + 1) / 2 * top + 0.5)
    diff = np.abs(codes.astype(np.float64) - expect)
    # 16-bit bakes compute in float64 blocks (exact=True): every code is the nearest.
    # 8-bit stays float32, where a code could only be off at a near-tie.
    assert diff.max() <= 1 and np.mean(diff > 0) < 1e-3
    if bits == 16:
        assert diff.max() == 0
        fast = hm.bake_normal_map(h, strength=4, method="sobel", bits=bits, exact=False)
        diff32 = np.abs(fast.astype(np.float64) - expect)
        assert diff32.max() <= 1 and np.mean(diff32 > 0) < 1e-2
    decoded = hm.decode_normal_map(codes)
    # Quantisation: each component within half a code (2/top per unit) before renormalising.
    assert np.abs(decoded - ref).max() < 2.5 / top
    assert np.allclose(np.linalg.norm(decoded, axis=-1), 1, atol=1e-5)


def test_flat_height_is_exactly_the_mid_codes():
    codes = hm.bake_normal_map(np.full((4, 5), 0.3, np.float32), strength=10, bits=8)
    assert (codes[..., 0] == 128).all() and (codes[..., 1] == 128).all() and (codes[..., 2] == 255).all()
    codes16 = hm.bake_normal_map(np.full((4, 5), 0.3, np.float32), strength=10, bits=16)
    assert (codes16[..., :2] == 32768).all() and (codes16[..., 2] == 65535).all()


def test_orientation_ramp_rising_to_top_of_file_gives_green_below_half():
    # Row 0 is the top of the file (t = 1): height rising toward row 0 rises with t,
    # so the normal leans toward -t and G < 0.5 in the OpenGL convention.
    h = np.repeat(np.linspace(1.0, 0.0, 32, dtype=np.float32)[:, None], 16, axis=1)
    for method in hm.METHODS:
        codes = hm.bake_normal_map(h, strength=20, method=method, wrap="clamp", bits=8)
        inner = codes[2:-2, 2:-2]
        assert (inner[..., 1] < 128).all(), method
        assert (inner[..., 0] == 128).all(), method
        dx = hm.bake_normal_map(h, strength=20, method=method, wrap="clamp", bits=8, convention="directx")
        assert (dx[2:-2, 2:-2, 1] > 128).all()
    # And a ramp rising to the right leans the normal to -s: R < 0.5.
    codes = hm.bake_normal_map(h.T.copy()[:, ::-1].copy(), strength=20, wrap="clamp", bits=8)
    assert (codes[2:-2, 2:-2, 0] < 128).all()


def test_physical_strength():
    assert hm.strength_from_physical(0.08, 0.01) == pytest.approx(8.0)
    with pytest.raises(BumpKitError):
        hm.strength_from_physical(0.1, 0.0)
    # A plane rising H over one texel of size X is a 45 degree slope when k = H / X.
    x, _ = grid(8, 8)
    h = (x / 100.0).astype(np.float32)  # 0.01 per texel
    H, X = 0.5, 0.005
    n = hm.normals_from_height(h, strength=hm.strength_from_physical(H, X), wrap="clamp")
    slope_obj = 0.01 * H / X  # object-space rise per object-space run
    assert n[4, 4, 0] == pytest.approx(-slope_obj / np.sqrt(slope_obj ** 2 + 1), abs=1e-6)


def _hybrid_and_normal(seed, mode, bits):
    """A random (20, 24) height, its ``mode`` hybrid map and its plain normal map (strength 3)."""
    h = np.random.default_rng(seed).random((20, 24)).astype(np.float32)
    return h, hm.bake_normal_map(h, strength=3, hybrid=mode, bits=bits), hm.bake_normal_map(h, strength=3, bits=bits)


@pytest.mark.parametrize("bits", [8, 16, 32])
def test_hybrid_alpha_channels_and_decoder(bits):
    h, hyb, nrm = _hybrid_and_normal(6, "alpha", bits)
    assert hyb.shape == (20, 24, 4)
    assert np.array_equal(hyb[..., :3], nrm)
    top = {8: 255, 16: 65535, 32: None}[bits]
    if top:
        assert np.array_equal(hyb[..., 3], np.floor(h.astype(np.float64) * top + 0.5).astype(hyb.dtype))
    else:
        assert np.array_equal(hyb[..., 3], h)
    n, height = hm.decode_hybrid(hyb, "alpha")
    assert np.abs(height - h).max() <= (0.5 / top + 1e-7 if top else 0)
    assert np.abs(n - brute_force(h, "central", "repeat", 3)).max() < (2.5 / top if top else 1e-6)


@pytest.mark.parametrize("bits", [8, 16, 32])
def test_hybrid_blue_channels_and_decoder(bits):
    h, hyb, nrm = _hybrid_and_normal(8, "blue", bits)
    assert hyb.shape == (20, 24, 3)
    assert np.array_equal(hyb[..., :2], nrm[..., :2])
    n, height = hm.decode_hybrid(hyb, "blue")
    top = {8: 255, 16: 65535, 32: None}[bits]
    assert np.abs(height - h).max() <= (0.5 / top + 1e-7 if top else 0)
    ref = brute_force(h, "central", "repeat", 3)
    # n_z rebuilt from x and y: quantisation error grows where n_z is small.
    assert np.abs(n - ref).max() < (0.02 if bits == 8 else 1e-3)
    assert np.allclose(np.linalg.norm(n, axis=-1), 1, atol=1e-5)


def test_float_output_stores_n_unbiased():
    h = np.random.default_rng(9).random((8, 8)).astype(np.float32)
    n = hm.bake_normal_map(h, strength=2, bits=32)
    assert n.min() < 0  # not biased into [0, 1]
    assert np.allclose(hm.decode_normal_map(n), n, atol=1e-6)


def test_bad_input():
    with pytest.raises(InvalidImageError, match="non-empty"):
        hm.bake_normal_map(np.zeros((0, 5), np.float32))
    h = np.zeros((4, 4), np.float32)
    h[1, 1] = np.nan
    h[2, 2] = np.inf
    with pytest.raises(InvalidImageError, match="2 texel"):
        hm.bake_normal_map(h)
    for kw in (dict(method="prewitt"), dict(wrap="mirror"), dict(convention="vulkan"),
               dict(hybrid="green"), dict(bits=12)):
        with pytest.raises(BumpKitError):
            hm.bake_normal_map(np.zeros((4, 4), np.float32), **kw)


def test_tiny_images():
    for shape in [(1, 1), (1, 5), (5, 1), (2, 2)]:
        n = hm.normals_from_height(np.random.default_rng(1).random(shape).astype(np.float32), strength=2)
        assert n.shape == shape + (3,) and np.isfinite(n).all()
        ref = brute_force(np.random.default_rng(1).random(shape).astype(np.float32), "central", "repeat", 2)
        assert np.abs(n - ref).max() < 1e-6


@pytest.mark.parametrize("method", hm.METHODS)
def test_repeat_equals_the_middle_of_a_tiled_bake(method):
    # Independent check of 'repeat': the map of one tile equals the middle tile
    # of the map of a 3 x 3 tiling baked with clamped edges.
    h = np.random.default_rng(11).random((9, 13)).astype(np.float32)
    tiled = np.tile(h, (3, 3))
    one = hm.bake_normal_map(h, strength=3, method=method, wrap="repeat", bits=32)
    big = hm.bake_normal_map(tiled, strength=3, method=method, wrap="clamp", bits=32)
    assert np.allclose(one, big[9:18, 13:26], atol=1e-6)


def test_range_note_speaks_only_outside_the_unit_range_and_keeps_the_surface():
    from addon.core.heightmap import RANGE_SLACK, range_note

    assert range_note(0.0, 1.0, 0.08, 1.0) is None
    assert range_note(-RANGE_SLACK / 2, 1.0 + RANGE_SLACK / 2, 0.08, 1.0) is None  # filtering's overshoot
    note = range_note(-1.0, 2.0, 0.05, 1.0)
    assert "-1 to 2" in note and "(h + 1) / 3" in note
    assert "Height Scale 0.15" in note and "Midlevel 0.6667" in note
    # The settings it gives show the same surface (h - m) H as the image and settings it was given.
    rng = np.random.default_rng(0)
    h = rng.uniform(-0.3, 1.7, 1000)
    lo, hi, H, m = h.min(), h.max(), 0.08, 0.9
    words = range_note(lo, hi, H, m).split()
    H2 = float(words[words.index("Scale") + 1])
    m2 = float(words[words.index("Midlevel") + 1])
    np.testing.assert_allclose(((h - lo) / (hi - lo) - m2) * H2, (h - m) * H, atol=2e-4 * H)
    assert range_note(0.2, 1.5, 0.1, 1.0) is not None and range_note(-0.5, 0.8, 0.1, 1.0) is not None
