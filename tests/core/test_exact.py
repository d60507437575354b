# SPDX-License-Identifier: GPL-3.0-or-later
"""The exact marcher (core/exact.py) against a brute force over every triangle.

The brute force intersects each ray with every triangle of the grid cells its
path can touch (Moeller and Trumbore 1997, barycentric test in 3D grid space),
an algorithm that shares nothing with the DDA but the surface's definition.
"""

import numpy as np
import pytest

from addon.core import exact as ex
from addon.core import raymarch as rm
from addon.core.texture import sample_bilinear, texel_centres_uv
from relief_maps import MAPS, noise as noise_map, scanned as scanned_map, walls as walls_map


# --- test maps: tests/support/relief_maps.py ----------------------------------------------------

ANGLES = (70, 45, 25, 15)


def view(elev_deg, azim_deg, s_len=2.0, t_len=2.0):
    el, az = np.radians(elev_deg), np.radians(azim_deg)
    E = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return rm.view_to_texture(E, [s_len, 0, 0], [0, t_len, 0], [0, 0, 1])[0]


def rays(n, elev_deg, seed, s_len=2.0):
    rng = np.random.default_rng(seed)
    uv0 = rng.uniform(-0.3, 1.3, size=(n, 2))
    az = rng.uniform(0, 360, size=n)
    v = np.stack([view(elev_deg, a, s_len, s_len) for a in az])
    return uv0, v


# --- brute force ---------------------------------------------------------------------------------

def brute_force(grid, H, m, uv0, view_ts):
    """First hit tau of every ray over every triangle of every cell in the rays' reach."""
    x0, y0, dx, dy, z_top = ex._ray_setup(grid, H, m, uv0, view_ts)
    xs = np.concatenate([x0, x0 + H * dx])
    ys = np.concatenate([y0, y0 + H * dy])
    ci, cj = np.meshgrid(np.arange(np.floor(xs.min()) - 1, np.ceil(xs.max()) + 1).astype(int),
                         np.arange(np.floor(ys.min()) - 1, np.ceil(ys.max()) + 1).astype(int))
    ci, cj = ci.ravel(), cj.ravel()
    z = lambda i, j: (grid.vertex(i, j) - m) * H  # noqa: E731
    p00 = np.stack([ci, cj, z(ci, cj)], 1).astype(float)
    p10 = np.stack([ci + 1, cj, z(ci + 1, cj)], 1).astype(float)
    p01 = np.stack([ci, cj + 1, z(ci, cj + 1)], 1).astype(float)
    p11 = np.stack([ci + 1, cj + 1, z(ci + 1, cj + 1)], 1).astype(float)
    # Each cell's two triangles: on the UV diagonal, or on the other one where the grid flips it.
    flip = grid.flips(ci, cj)[:, None, None]
    first = np.where(flip, np.stack([p00, p01, p11], 1), np.stack([p00, p10, p01], 1))
    second = np.where(flip, np.stack([p00, p10, p11], 1), np.stack([p11, p01, p10], 1))
    tris = np.concatenate([first, second])  # (k, 3, 3)
    origin = np.stack([x0, y0, np.full_like(x0, z_top)], 1)
    direction = np.stack([dx, dy, -np.ones_like(dx)], 1)
    best = np.full(len(x0), H)
    for chunk in np.array_split(np.arange(len(tris)), max(1, len(tris) // 2000)):
        a, b, c = tris[chunk, 0], tris[chunk, 1], tris[chunk, 2]
        e1, e2 = b - a, c - a
        pv = np.cross(direction[:, None, :], e2[None])
        det = np.einsum("rkc,kc->rk", pv, e1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tv = origin[:, None, :] - a[None]
            u = np.einsum("rkc,rkc->rk", tv, pv) * inv
            qv = np.cross(tv, e1[None])
            v = np.einsum("rc,rkc->rk", direction, qv) * inv
            t = np.einsum("kc,rkc->rk", e2, qv) * inv
        eps = 1e-12
        ok = (np.abs(det) > 1e-15) & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps) & (t >= -eps) & (t <= H)
        best = np.minimum(best, np.where(ok, t, np.inf).min(axis=1))
    return np.maximum(best, 0.0)


# --- the surface ---------------------------------------------------------------------------------

def test_texel_grid_passes_through_every_texel_centre():
    h = noise_map(8, 1)
    g = ex.texel_grid(h)
    s, t = texel_centres_uv(8, 8)
    np.testing.assert_allclose(g.height(s, t), h, atol=1e-12)


def test_displace_grid_vertices_are_the_bilinear_height_and_edges_are_linear():
    h = noise_map(8, 2)
    g = ex.displace_grid(h, cells=(16, 8))
    s, t = np.meshgrid(np.arange(16) / 16, 1 - np.arange(8) / 8)
    np.testing.assert_allclose(g.height(s, t), sample_bilinear(h, s, t, "repeat"), atol=1e-12)
    # Midpoint of the diagonal from lower-left (0, 7/8) to upper-right (1/16, 1): the mean of its ends.
    mid = g.height(np.array([1 / 32]), np.array([1 - 1 / 16]))
    ends = sample_bilinear(h, np.array([0.0, 1 / 16]), np.array([7 / 8, 1.0]), "repeat")
    assert mid[0] == pytest.approx(ends.mean(), abs=1e-12)


def test_bad_grid_and_wrap_are_refused():
    with pytest.raises(ValueError, match="grid"):
        ex.make_grid("VOXELS", np.zeros((4, 4)))
    with pytest.raises(ValueError, match="wrap"):
        ex.texel_grid(np.zeros((4, 4)), wrap="mirror")


# --- exactness ---------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", sorted(MAPS))
@pytest.mark.parametrize("angle", ANGLES)
@pytest.mark.parametrize("wrap", ["repeat", "clamp"])
def test_exact_equals_brute_force(kind, angle, wrap):
    h = MAPS[kind](8, seed=angle)
    for grid in (ex.texel_grid(h, wrap), ex.displace_grid(h, (8, 8), wrap)):
        uv0, v = rays(300, angle, seed=angle + 1)
        H, m = 0.1, 0.8
        tau, _ = ex.intersect(grid, H, m, uv0, v)
        ref = brute_force(grid, H, m, uv0, v)
        err = np.abs(tau - ref)
        # Rays through a shared edge or vertex can pick either triangle: same tau.
        assert err.max() < 1e-9 * H, (kind, angle, wrap, err.max())


@pytest.mark.parametrize("angle", ANGLES)
@pytest.mark.parametrize("wrap", ["repeat", "clamp"])
def test_exact_equals_brute_force_on_blenders_split(angle, wrap):
    """With the plane's size given, cells that fold are split on the other diagonal, as Blender
    splits the displaced quads; the march still finds the first triangle hit."""
    h = noise_map(8, seed=angle + 20)
    H, m = 3.0, 0.8
    for grid in (ex.texel_grid(h, wrap), ex.displace_grid(h, (8, 8), wrap)):
        split = ex.blender_split(grid, H, (2.0, 2.0))
        flips = ex.split_flips(grid, H, (2.0, 2.0))
        assert flips.mean() > 0.05, flips.mean()
        uv0, v = rays(300, angle, seed=angle + 7)
        tau, _ = ex.intersect(split, H, m, uv0, v)
        ref = brute_force(split, H, m, uv0, v)
        assert np.abs(tau - ref).max() < 1e-9 * H
        # The UV-diagonal surface is another surface: some rays hit it elsewhere.
        assert np.abs(ex.intersect(grid, H, m, uv0, v)[0] - ref).max() > 1e-3 * H


def test_blender_split_surface_is_continuous_and_keeps_the_vertices():
    h = noise_map(8, 9)
    grid = ex.blender_split(ex.displace_grid(h, (8, 8)), 1.5, (2.0, 2.0))
    assert ex.split_flips(grid, 1.5, (2.0, 2.0)).any()
    i, j = np.meshgrid(np.arange(8), np.arange(8))
    s, t = i / 8.0, 1.0 - j / 8.0
    np.testing.assert_allclose(grid.height(s + 1e-13, t - 1e-13), grid.vertices, atol=1e-9)
    # Across every cell edge the two sides agree (both triangles are planes through the edge's ends).
    r = np.random.default_rng(4).random((2, 500))
    for along_s in (True, False):
        s0 = np.where(along_s, r[0], np.floor(r[0] * 8) / 8)
        t0 = np.where(along_s, np.floor(r[1] * 8) / 8, r[1])
        e = 1e-10
        a = grid.height(s0 - (0 if along_s else e), t0 - (e if along_s else 0))
        b = grid.height(s0 + (0 if along_s else e), t0 + (e if along_s else 0))
        np.testing.assert_allclose(a, b, atol=1e-8)
    # The diagonal is the other one: its midpoint is the mean of g00 and g11 there.
    flips = ex.split_flips(grid, 1.5, (2.0, 2.0))
    jj, ii = np.nonzero(flips)
    mid = grid.height((ii + 0.5) / 8.0, 1.0 - (jj + 0.5) / 8.0)
    np.testing.assert_allclose(mid, 0.5 * (grid.vertex(ii, jj) + grid.vertex(ii + 1, jj + 1)), atol=1e-12)
    with pytest.raises(ValueError, match="uv_size"):
        ex.blender_split(grid, 1.0, (0.0, 2.0))


@pytest.mark.parametrize("angle", ANGLES)
def test_pyramid_equals_plain_dda_bit_for_bit(angle):
    h = scanned_map(32, angle)
    for wrap in ("repeat", "clamp"):
        grid = ex.displace_grid(h, (32, 32), wrap)
        uv0, v = rays(2000, angle, seed=3)
        plain, it_plain = ex.intersect(grid, 0.08, 1.0, uv0, v, levels=0)
        fast, it_fast = ex.intersect(grid, 0.08, 1.0, uv0, v)
        np.testing.assert_array_equal(fast, plain)
        assert len(ex.max_pyramid(grid)) == 6


def test_hit_is_on_the_surface_and_the_ray_is_above_it_before():
    h = walls_map(16, 5)
    grid = ex.displace_grid(h, (16, 16))
    uv0, v = rays(400, 25, seed=9)
    H, m = 0.1, 1.0
    uv, depth, _ = ex.exact(h, H, m, uv0, v, grid=grid)
    np.testing.assert_allclose(-depth, (grid.height(uv[:, 0], uv[:, 1]) - m) * H, atol=1e-12)
    for f in np.linspace(0.0, 0.999, 200):
        z = (1 - m) * H + f * (-depth - (1 - m) * H)
        p = rm.ray_uv(uv0, v, z)
        assert np.all(z >= (grid.height(p[:, 0], p[:, 1]) - m) * H - 1e-12)


def test_tiling_equals_the_tiled_map():
    """UV scale 2 on a map is the same surface as UV scale 1 on the map tiled 2 x 2."""
    h = noise_map(16, 4)
    uv0, v1 = rays(300, 30, seed=2, s_len=2.0)
    _, v2 = rays(300, 30, seed=2, s_len=1.0)
    uv_a, d_a, _ = ex.exact(np.tile(h, (2, 2)), 0.1, 1.0, uv0, v1)
    uv_b, d_b, _ = ex.exact(h, 0.1, 1.0, 2 * uv0, v2)
    np.testing.assert_allclose(d_b, d_a, atol=1e-12)
    np.testing.assert_allclose(uv_b, 2 * uv_a, atol=1e-12)


def test_rays_from_above_the_polygon_with_midlevel_below_one():
    """m = 0: the relief stands above the polygon; a flat map at h = 0.5 is hit at z = 0.5 H."""
    h = np.full((4, 4), 0.5)
    uv0, v = rays(50, 40, seed=1)
    uv, depth, _ = ex.exact(h, 0.2, 0.0, uv0, v)
    np.testing.assert_allclose(depth, -0.1, atol=1e-12)
    np.testing.assert_allclose(uv, rm.ray_uv(uv0, v, np.full(50, 0.1)), atol=1e-12)


def test_march_is_more_exact_than_relief_and_pom_on_their_own_surface():
    """On the TEXELS grid the exact hit is within a fraction of a texel of a converged relief march."""
    h = scanned_map(32, 7)
    uv0, v = rays(500, 45, seed=4)
    uv, _, _ = ex.exact(h, 0.05, 1.0, uv0, v, grid="TEXELS")
    uv_r, _, _ = rm.relief(h, 0.05, 1.0, uv0, v, steps=512, refine_steps=20)
    err = np.max(np.abs(uv - uv_r), axis=1) * 32
    # Triangles and bilinear patches share the texel centres and edges, not the interiors.
    assert np.median(err) < 0.02 and np.mean(err > 0.5) < 0.02


@pytest.mark.parametrize("wrap", ["repeat", "clamp"])
def test_packed_pyramid_round_trips_and_marches_the_same(wrap):
    h = scanned_map(24, 3)
    grid = ex.displace_grid(h, (32, 32), wrap) if wrap == "repeat" else ex.texel_grid(h, wrap)
    image, layout = ex.pack_pyramid(grid)
    assert image.dtype == np.float32
    back, levels = ex.unpack_pyramid(image, layout)
    pyr = ex.max_pyramid(grid)
    assert layout["levels"] == len(pyr) - 1 == len(levels)
    for a, b in zip(pyr[1:], levels):
        np.testing.assert_array_equal(a.astype(np.float32), b)
    np.testing.assert_array_equal(back.vertices, grid.vertices.astype(np.float32))
    # Clamp: 23 cells pad to 12, 6, 3, 2, 1 nodes; every level fits beside the vertices.
    uv0, v = rays(200, 25, seed=5)
    tau_a, _ = ex.intersect(grid, 0.1, 1.0, uv0, v)
    tau_b, _ = ex.intersect(back, 0.1, 1.0, uv0, v, pyramid=[ex.max_pyramid(back, 0)[0]] + levels)
    np.testing.assert_allclose(tau_b, tau_a, atol=1e-6)


# --- the search before the walk (search_start, walk_cells) --------------------------------------

@pytest.mark.parametrize("kind", sorted(MAPS))
@pytest.mark.parametrize("angle", (45, 25, 15))
def test_searched_walk_is_the_first_hit_after_the_search(kind, angle):
    """The searched walk lands on the brute-force first hit after its start; the start is a
    sample above the surface; the walk never needs more than walk_cells; and where the search
    changes the hit, the plain hit lies between two samples that are both above the surface
    (a feature thinner than one step, passed through), so the searched hit is later."""
    h = MAPS[kind](16, seed=angle + 3)
    H, m = 0.4, 0.9  # rays cross 4 to 12 cells
    grid = ex.blender_split(ex.displace_grid(h, (16, 16)), H, (2.0, 2.0))
    uv0, v = rays(600, angle, seed=angle)
    x0, y0, dx, dy, z_top = ex._ray_setup(grid, H, m, uv0, v)
    cells = int(np.ceil(np.max(np.abs(dx) + np.abs(dy)) * H)) + 2
    plain, _ = ex.intersect(grid, H, m, uv0, v, levels=0)
    for search in (3, 7, 20):
        dt = H / search
        start = ex.search_start(grid, H, m, uv0, v, search)
        k = np.round(start / dt)
        np.testing.assert_allclose(start, np.minimum(k * dt, H), atol=1e-12)
        above = z_top - start > (grid.height_xy(x0 + start * dx, y0 + start * dy) - m) * H
        assert np.all(above | (start == 0.0))
        tau, visits = ex.intersect(grid, H, m, uv0, v, levels=0, tau_start=start)
        assert visits[:, 1].max() <= ex.walk_cells(cells, search), (visits[:, 1].max(), ex.walk_cells(cells, search))
        # the next sample is on or below the surface (or the descent's end): the hit is before it
        assert np.all(tau <= np.minimum(start + dt, H) + 1e-12)
        brute = brute_force_after(grid, H, m, uv0, v, start)
        assert np.abs(tau - brute).max() < 1e-9 * H
        assert np.all(tau >= plain - 1e-12)
        moved = tau > plain + 1e-9 * H
        if moved.any():
            # the plain hit is before the start: the ray was below there and above again at a sample
            assert np.all(plain[moved] < start[moved] + 1e-12)
        if kind == "walls" and search == 3 and angle <= 25:
            assert moved.mean() > 0.02, moved.mean()  # the thin walls are missed: the test can fail


def brute_force_after(grid, H, m, uv0, view_ts, start):
    """brute_force with the span before ``start`` left out: fine samples of the descent from
    ``start`` on the triangulated surface, then the exact crossing in the bracketing sample."""
    x0, y0, dx, dy, z_top = ex._ray_setup(grid, H, m, uv0, view_ts)
    n = uv0.shape[0]
    ts = start[:, None] + (H - start)[:, None] * np.linspace(0.0, 1.0, 4001)[None, :]
    z = z_top - ts
    g = (grid.height_xy(x0[:, None] + ts * dx[:, None], y0[:, None] + ts * dy[:, None]) - m) * H
    below = z <= g
    first = np.where(below.any(axis=1), below.argmax(axis=1), ts.shape[1] - 1)
    lo = ts[np.arange(n), np.maximum(first - 1, 0)]
    hi = ts[np.arange(n), first]
    for _ in range(60):  # bisection on the continuous surface: z - g changes sign once in the bracket here
        mid = 0.5 * (lo + hi)
        gm = (grid.height_xy(x0 + mid * dx, y0 + mid * dy) - m) * H
        inside = z_top - mid <= gm
        hi = np.where(inside, mid, hi)
        lo = np.where(inside, lo, mid)
    return np.where(first == 0, start, hi)


def test_search_with_small_steps_equals_the_plain_walk_on_smooth_relief():
    h = scanned_map(16, 3)
    grid = ex.displace_grid(h, (16, 16))
    uv0, v = rays(800, 30, seed=5)
    plain, _ = ex.intersect(grid, 0.08, 1.0, uv0, v, levels=0)
    uv_a, d_a, _ = ex.exact(h, 0.08, 1.0, uv0, v, grid=grid, levels=0)
    uv_b, d_b, _ = ex.exact(h, 0.08, 1.0, uv0, v, grid=grid, search_steps=64, walk=ex.walk_cells(40, 64))
    np.testing.assert_allclose(d_b, d_a, atol=1e-12)
    np.testing.assert_allclose(-d_a, (1.0 - 1.0) * 0.08 - plain, atol=1e-12)


def test_walk_cells_and_bad_search_arguments():
    assert ex.walk_cells(96, 8) == 15 and ex.walk_cells(97, 8) == 16 and ex.walk_cells(1, 1) == 4
    with pytest.raises(ValueError, match="at least 1"):
        ex.walk_cells(0, 4)
    with pytest.raises(ValueError, match="at least 1"):
        ex.walk_cells(32, 0)
    grid = ex.displace_grid(np.zeros((4, 4)))
    uv0, v = rays(5, 30, seed=1)
    with pytest.raises(ValueError, match="search steps"):
        ex.search_start(grid, 0.1, 1.0, uv0, v, 0)
    # H = 0: no descent, the walk starts (and ends) at the top
    assert np.all(ex.search_start(grid, 0.0, 1.0, uv0, v, 4) == 0.0)


def test_choose_search_keeps_a_step_on_smooth_relief_and_drops_it_on_thin_walls():
    H, m = 0.08, 1.0
    uv0, v = rays(3000, 12, seed=8)
    # 512 px on a 2 x 2 plane, a pixel 8 texels wide: search steps of 4 cells first
    smooth = ex.blender_split(ex.displace_grid(scanned_map(512, 2), (512, 512)), H, (2.0, 2.0))
    thin = ex.blender_split(ex.displace_grid(walls_map(512, 2), (512, 512)), H, (2.0, 2.0))
    cells = int(np.ceil(np.sqrt(2) * H / np.tan(np.radians(12)) * 256)) + 2
    step, share = ex.choose_search(smooth, H, m, uv0, v, cells, 4)
    assert step == 4 and share <= ex.SEARCH_TOLERANCE
    step, share = ex.choose_search(thin, H, m, uv0, v, cells, 4)
    assert step == 0 and share > ex.SEARCH_TOLERANCE
    # counted over a cell instead of a pixel, the texel-sized bumps of the smooth map move too many
    assert ex.search_moves(smooth, H, m, uv0, v, cells, -(-cells // 4)) > ex.SEARCH_TOLERANCE
    # the share is what it says: rays whose searched hit is over a cell from the plain walk's
    plain, _ = ex.intersect(thin, H, m, uv0, v, 0, max_cells=cells)
    start = ex.search_start(thin, H, m, uv0, v, -(-cells // 3))
    tau, _ = ex.intersect(thin, H, m, uv0, v, 0, tau_start=start)
    p_uv = rm.ray_uv(uv0, v, (1 - m) * H - plain)
    s_uv = rm.ray_uv(uv0, v, (1 - m) * H - tau)
    moved = np.linalg.norm((s_uv - p_uv) * 512, axis=1) > 1.0
    assert ex.search_moves(thin, H, m, uv0, v, cells, -(-cells // 3)) == pytest.approx(moved.mean(), abs=2e-3)
    assert moved.mean() > 0.05


def test_probe_search_on_the_displace_planes_triangles():
    """The comparison's probe (core only): a step on smooth relief, none on thin walls."""
    cells = int(np.ceil(np.sqrt(2) * 0.08 / np.tan(np.radians(12)) * 256)) + 2
    kw = dict(height_scale=0.08, midlevel=1.0, wrap="repeat", uv_size=(2.0, 2.0), elevation=12.0, cells=cells,
              largest=4, rays=2048)
    assert ex.probe_search(scanned_map(512, 2), **kw) == 4
    assert ex.probe_search(walls_map(512, 2), **kw) == 0
