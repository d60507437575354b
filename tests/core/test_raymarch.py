# SPDX-License-Identifier: GPL-3.0-or-later
"""The numpy reference ray marchers against hand-derived hits on analytic height fields."""

import numpy as np
import pytest

from addon.core import raymarch as rm
from addon.core.texture import sample_bilinear


def _view(elev_deg, azim_deg=0.0, s_len=1.0, t_len=1.0):
    """Texture-space toward-eye vector for an orthonormal-but-scaled plane frame."""
    el, az = np.radians(elev_deg), np.radians(azim_deg)
    E = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return rm.view_to_texture(E, [s_len, 0, 0], [0, t_len, 0], [0, 0, 1])[0]


def _rays(n, elev_deg, azim_deg=0.0, lo=0.2, hi=0.8, seed=0, **kw):
    rng = np.random.default_rng(seed)
    uv0 = rng.uniform(lo, hi, size=(n, 2))
    return uv0, np.tile(_view(elev_deg, azim_deg, **kw), (n, 1))


def _ramp(width=64, rows=4):
    """h(s) = s exactly under bilinear sampling between the outer texel centres."""
    cols = (np.arange(width) + 0.5) / width
    return np.tile(cols, (rows, 1))


def _step(width=512, rows=4, edge=0.5):
    """h = 1 for s < edge, 0 beyond (one texel of bilinear blur at the edge)."""
    s = (np.arange(width) + 0.5) / width
    return np.tile((s < edge).astype(float), (rows, 1))


# --- the texture-space frame -------------------------------------------------------------------

def test_view_to_texture_reconstructs_object_vector_with_skewed_frame():
    rng = np.random.default_rng(1)
    S = rng.normal(size=(50, 3))
    T = rng.normal(size=(50, 3))
    N = np.cross(S, T) + 0.3 * rng.normal(size=(50, 3))
    E = rng.normal(size=(50, 3))
    V = rm.view_to_texture(E, S, T, N)
    En = E / np.linalg.norm(E, axis=1, keepdims=True)
    Nn = N / np.linalg.norm(N, axis=1, keepdims=True)
    back = V[:, :1] * S + V[:, 1:2] * T + V[:, 2:] * Nn
    np.testing.assert_allclose(back, En, atol=1e-10)


def test_view_to_texture_scales_uv_by_inverse_length():
    # S twice as long: one UV unit spans 2 object units, so the UV step halves.
    V = rm.view_to_texture([0.6, 0.0, 0.8], [2, 0, 0], [0, 0.5, 0], [0, 0, 1])[0]
    np.testing.assert_allclose(V, [0.3, 0.0, 0.8], atol=1e-12)
    with pytest.raises(ValueError):
        rm.view_to_texture([0, 0, 1], [1, 0, 0], [2, 0, 0], [0, 0, 1])


# --- constant height: every technique is exact (relief to its bisection bound) ------------------

@pytest.mark.parametrize("elev", [80.0, 45.0, 20.0])
def test_constant_height_all_techniques(elev):
    H, m, c = 0.1, 1.0, 0.3
    height = np.full((16, 16), c)
    uv0, V = _rays(200, elev, azim_deg=30.0, s_len=2.0, t_len=0.5)
    z = (c - m) * H
    exact = uv0 + z * V[:, :2] / V[:, 2:]
    for tech in ("PARALLAX", "POM"):
        uv, depth, mask = rm.march(tech, height, H, m, uv0, V, steps=16, min_steps=4)
        np.testing.assert_allclose(uv, exact, atol=1e-12)
        np.testing.assert_allclose(depth, -z, atol=1e-12)
        assert np.all(mask == 1)
    uv, depth, _ = rm.parallax_limited(height, H, m, uv0, V)
    np.testing.assert_allclose(uv, uv0 + z * V[:, :2], atol=1e-12)
    np.testing.assert_allclose(depth, -z, atol=1e-12)
    N, M = 16, 6
    uv, depth, _ = rm.relief(height, H, m, uv0, V, steps=N, refine_steps=M)
    bound = H / N / 2 ** (M + 1)
    assert np.max(np.abs(depth + z)) <= bound + 1e-12
    assert np.max(np.abs(depth + z)) > 0  # the midpoint rule is not exact here: the test can fail


# --- a slope: POM is exact on a linear surface, parallax has a known closed form ---------------

@pytest.mark.parametrize("elev", [60.0, 30.0])
def test_slope_hits(elev):
    H, m = 0.2, 1.0
    height = _ramp()
    uv0, V = _rays(100, elev, azim_deg=0.0, lo=0.4, hi=0.8)
    k = V[:, 0] / V[:, 2]
    # z = (s0 + z*k - m) H  =>  z = (s0 - m) H / (1 - k H)
    z_true = (uv0[:, 0] - m) * H / (1.0 - k * H)
    uv, depth, _ = rm.pom(height, H, m, uv0, V, min_steps=8, max_steps=32, wrap="clamp")
    np.testing.assert_allclose(depth, -z_true, atol=1e-12)
    np.testing.assert_allclose(uv[:, 0], uv0[:, 0] + z_true * k, atol=1e-12)
    uv, depth, _ = rm.relief(height, H, m, uv0, V, steps=32, refine_steps=8, wrap="clamp")
    assert np.max(np.abs(depth + z_true)) <= H / 32 / 2 ** 9 + 1e-12
    uv, depth, _ = rm.parallax(height, H, m, uv0, V, wrap="clamp")
    z_par = (uv0[:, 0] - m) * H
    np.testing.assert_allclose(uv[:, 0], uv0[:, 0] + z_par * k, atol=1e-12)
    np.testing.assert_allclose(depth, -z_par, atol=1e-12)


# --- a step: rays hit the wall or the floor ------------------------------------------------------

def test_step_wall_and_floor():
    W = 1024
    H, m = 0.1, 1.0
    height = _step(W)
    V = _view(30.0)  # eye toward +s: the carved ray travels toward -s
    k = V[0] / V[2]
    s0 = np.linspace(0.52, 0.95, 60)
    uv0 = np.stack([s0, np.full_like(s0, 0.5)], axis=1)
    Vs = np.tile(V, (len(s0), 1))
    z_wall = (0.5 - s0) / k  # where the ray reaches s = 0.5 (negative)
    on_wall = z_wall > -H
    exp_depth = np.where(on_wall, -z_wall, H)
    exp_s = np.where(on_wall, 0.5, s0 - H * k)
    keep = np.abs(z_wall + H) > 4.0 / W / k  # away from the wall's foot
    uv, depth, _ = rm.relief(height, H, m, uv0, Vs, steps=256, refine_steps=10, wrap="clamp")
    # The wall is blurred over one texel by bilinear sampling.
    assert np.max(np.abs(uv[keep, 0] - exp_s[keep])) < 1.0 / W + 1e-9
    assert np.max(np.abs(depth[keep & ~on_wall] - H)) < H / 256 / 2 ** 10 + 1e-12
    assert np.max(np.abs(depth[keep & on_wall] - exp_depth[keep & on_wall])) < (1.0 / W) / k + 1e-9
    # POM with few steps interpolates across the wall: the hit lies within one step of it.
    uv, depth, _ = rm.pom(height, H, m, uv0, Vs, min_steps=16, max_steps=16, wrap="clamp")
    step_uv = H / 16 * k
    assert np.max(np.abs(uv[keep, 0] - exp_s[keep])) <= step_uv + 1.0 / W
    # Rays that start on the top (h = 1) stop at once, at depth 0.
    top = np.array([[0.2, 0.5], [0.45, 0.5]])
    for tech in rm.TECHNIQUES:
        uv, depth, _ = rm.march(tech, height, H, m, top, np.tile(V, (2, 1)), steps=8, wrap="clamp")
        np.testing.assert_allclose(uv, top, atol=1e-12)
        np.testing.assert_allclose(depth, 0.0, atol=1e-12)


# --- relief against a brute-force fine march ----------------------------------------------------

def _smooth_field(n=64, seed=3):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:n, 0:n] / n
    h = np.zeros((n, n))
    for _ in range(5):
        fx, fy = rng.integers(1, 4, size=2)
        ph = rng.uniform(0, 2 * np.pi, size=2)
        h += np.sin(2 * np.pi * fx * xx + ph[0]) * np.cos(2 * np.pi * fy * yy + ph[1])
    return (h - h.min()) / (h.max() - h.min())


def _exact_crossing(height, H, m, uv0, V, steps):
    """The crossing the relief's bracket holds, to machine precision (60 bisections)."""
    uv, depth, _ = rm.relief(height, H, m, uv0, V, steps=steps, refine_steps=60)
    return depth


def test_relief_error_shrinks_with_refine_steps():
    height = _smooth_field()
    H, m, N = 0.15, 1.0, 16
    uv0, V = _rays(400, 35.0, azim_deg=40.0, lo=0.0, hi=1.0)
    exact = _exact_crossing(height, H, m, uv0, V, N)
    errors = []
    for M in (0, 2, 4, 6, 8):
        _, depth, _ = rm.relief(height, H, m, uv0, V, steps=N, refine_steps=M)
        err = np.max(np.abs(depth - exact))
        assert err <= H / N / 2 ** (M + 1) + 1e-12
        errors.append(err)
    assert all(a > b for a, b in zip(errors, errors[1:]))
    # Against a brute-force fine march: a coarse search can skip a thin crossing,
    # but on this smooth field almost every ray agrees.
    fine = _exact_crossing(height, H, m, uv0, V, 2048)
    _, depth, _ = rm.relief(height, H, m, uv0, V, steps=64, refine_steps=8)
    agree = np.abs(depth - fine) < H / 64 / 2 ** 9 + 1e-9
    assert agree.mean() > 0.97


def test_pom_close_to_relief_on_smooth_field():
    height = _smooth_field()
    H, m = 0.1, 1.0
    uv0, V = _rays(400, 45.0, azim_deg=-60.0, lo=0.0, hi=1.0)
    ref_uv, _, _ = rm.relief(height, H, m, uv0, V, steps=512, refine_steps=10)
    uv, _, _ = rm.pom(height, H, m, uv0, V, min_steps=32, max_steps=64)
    err = np.max(np.abs(uv - ref_uv), axis=1)
    coarse, _, _ = rm.pom(height, H, m, uv0, V, min_steps=4, max_steps=4)
    err_coarse = np.max(np.abs(coarse - ref_uv), axis=1)
    assert np.median(err) < 2e-4
    assert np.median(err) < np.median(err_coarse) / 4


def test_pom_step_count_follows_view_angle():
    np.testing.assert_array_equal(rm.pom_steps([1.0, 0.0, 0.5, -1.0], 8, 32), [8, 32, 20, 8])
    assert rm.pom_steps([1.0], 0, 0)[0] == 1
    # The march uses more samples at grazing angles: a field that defeats 8 steps.
    height = _smooth_field()
    uv0, V = _rays(200, 10.0, lo=0.0, hi=1.0)
    few, _, _ = rm.pom(height, 0.1, 1.0, uv0, V, min_steps=8, max_steps=8)
    many, _, _ = rm.pom(height, 0.1, 1.0, uv0, V, min_steps=8, max_steps=64)
    ref, _, _ = rm.relief(height, 0.1, 1.0, uv0, V, steps=1024, refine_steps=10)
    assert np.median(np.abs(many - ref)) < np.median(np.abs(few - ref))


# --- offset limiting at grazing angles -----------------------------------------------------------

def test_offset_limiting_is_bounded_at_grazing_angles():
    height = _smooth_field()
    H, m = 0.1, 1.0
    for elev in (10.0, 1.0, 0.01):
        uv0, V = _rays(100, elev, azim_deg=25.0)
        uv, _, _ = rm.parallax_limited(height, H, m, uv0, V)
        shift = np.linalg.norm(uv - uv0, axis=1)
        assert np.all(shift <= H * np.linalg.norm(V[:, :2], axis=1) + 1e-12)
        assert np.all(shift <= H + 1e-12)  # |V| = 1 for a unit frame
        uvp, _, _ = rm.parallax(height, H, m, uv0, V)
        if elev <= 1.0:
            assert np.max(np.linalg.norm(uvp - uv0, axis=1)) > 2.0  # plain parallax blows up


# --- masks and wrap ------------------------------------------------------------------------------

def test_clamp_mask_marks_rays_leaving_the_texture():
    height = np.zeros((8, 8))
    V = np.tile(_view(30.0), (2, 1))  # shift toward -s by H*cot(30) = 0.17
    uv0 = np.array([[0.05, 0.5], [0.6, 0.5]])
    for tech in rm.TECHNIQUES:
        uv, _, mask = rm.march(tech, height, 0.1, 1.0, uv0, V, wrap="clamp")
        assert uv[0, 0] < 0.0 and mask[0] == 0.0
        assert mask[1] == 1.0
        _, _, mask = rm.march(tech, height, 0.1, 1.0, uv0, V, wrap="repeat")
        assert np.all(mask == 1.0)


# --- self-shadowing on a step ---------------------------------------------------------------------

@pytest.mark.parametrize("light_elev", [45.0, 25.0])
def test_hard_shadow_interval_behind_a_step(light_elev):
    W, H, m, steps = 2048, 0.1, 1.0, 32
    height = _step(W)
    cot = 1.0 / np.tan(np.radians(light_elev))
    s = np.linspace(0.501, 0.99, 400)
    uv = np.stack([s, np.full_like(s, 0.5)], axis=1)
    depth = np.full_like(s, H)  # points on the floor
    L_toward_wall = np.tile(_view(light_elev, 180.0), (len(s), 1))
    lit = rm.shadow(height, H, m, uv, depth, L_toward_wall, steps=steps, mode="HARD", wrap="clamp")
    # Blocked iff some sample j < steps lies inside the block: s - j*H*cot/steps < 0.5.
    shadowed_until = 0.5 + (1.0 - 1.0 / steps) * H * cot
    margin = 2.0 / W
    assert np.all(lit[s < shadowed_until - margin] == 0.0)
    assert np.all(lit[s > 0.5 + H * cot + margin] == 1.0)
    assert np.any(lit == 0.0) and np.any(lit == 1.0)
    # Light from the other side: nothing blocks the floor.
    L_away = np.tile(_view(light_elev, 0.0), (len(s), 1))
    assert np.all(rm.shadow(height, H, m, uv, depth, L_away, steps=steps, mode="HARD", wrap="clamp") == 1.0)
    # The top of the step is lit; a light below the horizon gives 0.
    top = np.array([[0.25, 0.5]])
    assert rm.shadow(height, H, m, top, [0.0], L_toward_wall[:1], steps=steps, wrap="clamp")[0] == 1.0
    below = rm.view_to_texture([0.0, 0.6, -0.8], [1, 0, 0], [0, 1, 0], [0, 0, 1])
    assert rm.shadow(height, H, m, top, [0.0], below, steps=steps, wrap="clamp")[0] == 0.0


def test_soft_shadow_penumbra():
    W, H, m, steps = 2048, 0.1, 1.0, 32
    height = _step(W)
    s = np.linspace(0.501, 0.9, 300)
    uv = np.stack([s, np.full_like(s, 0.5)], axis=1)
    depth = np.full_like(s, H)
    L = np.tile(_view(45.0, 180.0), (len(s), 1))
    hard = rm.shadow(height, H, m, uv, depth, L, steps=steps, mode="HARD", wrap="clamp")
    soft = rm.shadow(height, H, m, uv, depth, L, steps=steps, mode="SOFT", softness=0.5)
    assert np.all((soft >= 0.0) & (soft <= 1.0))
    assert np.all(soft >= hard)  # soft only lightens
    assert np.all(np.diff(soft) >= -1e-12)  # lighter away from the wall
    assert np.any((soft > 0.05) & (soft < 0.95))  # a real penumbra
    nearly_hard = rm.shadow(height, H, m, uv, depth, L, steps=steps, mode="SOFT", softness=1e-6)
    np.testing.assert_array_equal(nearly_hard, hard)
    assert np.all(rm.shadow(height, H, m, uv, depth, L, mode="NONE") == 1.0)
    with pytest.raises(ValueError):
        rm.shadow(height, H, m, uv, depth, L, mode="SOFT", softness=0.0)


def _terraces(width=64, top=0.7, floor=0.1, period=16, groove=5):
    """Flat-topped blocks (h = top) between grooves (h = floor), tiling: (W, W) file order."""
    i = np.arange(width)
    g = (i % period) < groove
    return np.where(g[:, None] | g[None, :], floor, top).astype(np.float64)


@pytest.mark.parametrize("technique", rm.TECHNIQUES)
def test_flat_tops_are_fully_lit(technique):
    """Every ray that lands on a flat top is lit: the light march starts ON the
    surface at the hit UV. The former start at the march's depth put
    parallax's start (the depth of the unshifted UV) below the surface
    wherever the shift crosses from a groove onto a top: lit tops went dark."""
    H, m, W = 0.1, 1.0, 64
    height = _terraces(W)
    uv0, V = _rays(4000, 35.0, 30.0, lo=0.0, hi=1.0, seed=3)
    uv, depth, _ = rm.march(technique, height, H, m, uv0, V, steps=64, min_steps=16, refine_steps=8)
    L = np.tile(_view(30.0, 200.0), (len(uv), 1))
    lit = rm.shadow(height, H, m, uv, depth, L, steps=32, mode="HARD")
    # on a top: every bilinear tap within 1.5 texels of the hit is a top texel
    d = 1.5 / W
    on_top = np.ones(len(uv), bool)
    for ds in (-d, 0.0, d):
        for dt in (-d, 0.0, d):
            on_top &= sample_bilinear(height, uv[:, 0] + ds, uv[:, 1] + dt, "repeat") >= 0.7 - 1e-12
    assert on_top.sum() > 300
    assert np.all(lit[on_top] == 1.0)
    # Non-trivial: floors next to the walls facing away from the light are dark.
    assert np.mean(lit[~on_top] == 0.0) > 0.1
    soft = rm.shadow(height, H, m, uv, depth, L, steps=32, mode="SOFT", softness=0.2)
    assert np.all(soft[on_top] == 1.0)
    if technique.startswith("PARALLAX"):
        # The former rule fails here (this test would catch its return).
        old = rm.shadow(height, H, m, uv, depth, L, steps=32, mode="HARD", start="HIT")
        assert np.mean(old[on_top] == 0.0) > 0.05


def test_shadow_start_surface_ignores_depth_and_checks_start():
    height = _step(256)
    uv = np.array([[0.25, 0.5], [0.55, 0.5]])
    L = np.tile(_view(40.0, 180.0), (2, 1))
    a = rm.shadow(height, 0.1, 1.0, uv, [0.0, 0.1], L, steps=16)
    b = rm.shadow(height, 0.1, 1.0, uv, None, L, steps=16)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, [1.0, 0.0])  # top lit, floor next to the wall shadowed
    with pytest.raises(ValueError):
        rm.shadow(height, 0.1, 1.0, uv, None, L, start="HIT")
    with pytest.raises(ValueError):
        rm.shadow(height, 0.1, 1.0, uv, None, L, start="BELOW")


# --- normals, camera rays, input checks ---------------------------------------------------------

def test_surface_normal_of_slope():
    H = 0.2
    height = _ramp()
    uv = np.array([[0.3, 0.5], [0.6, 0.5]])
    n = rm.surface_normal(height, H, uv, [2, 0, 0], [0, 1, 0], [0, 0, 1], wrap="clamp")
    # P = (2s, t, H*s): dP/ds = (2, 0, H), dP/dt = (0, 1, 0) -> n ~ (-H, 0, 2)
    exp = np.array([-H, 0.0, 2.0]) / np.hypot(H, 2.0)
    np.testing.assert_allclose(n, np.tile(exp, (2, 1)), atol=1e-12)


def test_camera_rays_to_plane_straight_down():
    # Camera 2 above the origin looking down -Z: the centre ray meets the plane at uv 0.5.
    cam = np.eye(4)
    cam[2, 3] = 2.0
    uv0, V, hit, cos = rm.camera_rays_to_plane(cam, np.radians(60), (5, 3), np.eye(4),
                                               [-1, -1, 0], [2, 0, 0], [0, 2, 0])
    assert hit.all()
    np.testing.assert_allclose(uv0[1, 2], [0.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(V[1, 2], [0, 0, 1], atol=1e-12)
    # Pixel pitch: half-width tan(30) * 2 / 5 object units per pixel; row 0 is the top (larger t).
    pitch = 2 * 2 * np.tan(np.radians(30)) / 5 / 2
    np.testing.assert_allclose(uv0[1, 3, 0] - uv0[1, 2, 0], pitch, atol=1e-12)
    np.testing.assert_allclose(uv0[0, 2, 1] - uv0[1, 2, 1], pitch, atol=1e-12)
    assert np.all(cos <= 1.0) and cos[1, 2] == pytest.approx(1.0)


def test_bad_input_is_refused():
    uv0, V = _rays(3, 45.0)
    with pytest.raises(ValueError):
        rm.march("CONE", np.zeros((4, 4)), 0.1, 1.0, uv0, V)
    with pytest.raises(ValueError):
        rm.relief(np.zeros((4, 4)), 0.1, 1.0, uv0, V, steps=0)
    with pytest.raises(ValueError):
        rm.parallax(np.zeros((4, 4)), 0.1, 1.0, uv0, V[:2])
    with pytest.raises(ValueError):
        rm.parallax(np.zeros(4), 0.1, 1.0, uv0, V)
    with pytest.raises(ValueError):
        rm.parallax(np.zeros((4, 4)), 0.1, 1.0, uv0, V, wrap="mirror")
    with pytest.raises(ValueError, match="height_scale"):
        rm.relief(np.zeros((4, 4)), -0.1, 1.0, uv0, V)
    # H = 0: every technique returns the start UV at depth 0.
    for tech in rm.TECHNIQUES:
        uv, depth, _ = rm.march(tech, np.random.default_rng(0).random((4, 4)), 0.0, 1.0, uv0, V)
        np.testing.assert_allclose(uv, uv0, atol=1e-12)
        np.testing.assert_allclose(depth, 0.0, atol=1e-12)


def test_reference_uses_blender_bilinear_sampling():
    # One bright texel: the march's surface is the bilinear field, the same one Blender's Linear samples.
    height = np.zeros((4, 4))
    height[1, 2] = 1.0  # row 1 from the top: t centre = 1 - 1.5/4
    uv0 = np.array([[2.5 / 4, 1 - 1.5 / 4], [2.5 / 4 + 0.125, 1 - 1.5 / 4]])
    V = np.tile([0.0, 0.0, 1.0], (2, 1))  # looking straight down: no shift
    _, depth, _ = rm.parallax(height, 1.0, 1.0, uv0, V)
    h = sample_bilinear(height, uv0[:, 0], uv0[:, 1])
    np.testing.assert_allclose(h, [1.0, 0.5])
    np.testing.assert_allclose(depth, 1.0 - h)
