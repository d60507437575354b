# SPDX-License-Identifier: GPL-3.0-or-later
"""core/facets against rays marched from the Displace grid's triangles about their face normals."""

import math

import numpy as np
import pytest

from addon.core import ao, exact, facets, height_grid
from addon.core.errors import BumpKitError
from addon.core.texture import sample_bilinear

from ao_reference import brute_force_facets
from relief_maps import noise, scanned, terraces, walls

N = 16
H_CELLS = 6.0   # the relief rises up to six cells per unit height, as at H = 0.08 on a 2 x 2 plane at 128 px
RADIUS = 16.0


def _grid(maker, seed=3, wrap="repeat"):
    return exact.displace_grid(maker(N, seed), wrap=wrap)


def _texel_occlusion_at_centroids(height, grid):
    """core/ao's texel occlusion read bilinearly at each triangle's centroid: what EXACT took before."""
    occ = ao.ambient_occlusion(height, H_CELLS, 1.0, RADIUS, 16)
    uv = facets.centroid_uv(grid.vertices.shape, grid)
    return np.moveaxis(sample_bilinear(occ, uv[..., 0], uv[..., 1], "repeat"), 0, -1)


@pytest.mark.parametrize("maker,goal", [(walls, 0.025), (noise, 0.03), (terraces, 0.02), (scanned, 0.015)])
def test_occlusion_matches_rays_from_each_triangle(maker, goal):
    """Measured mean absolute error 0.016 to 0.022 against the rays on walls, white noise and terraces,
    0.01 on scanned-like relief; the texel occlusion at the centroids is 3 to 7 times further off."""
    height = maker(N, 3)
    grid = exact.displace_grid(height)
    got = facets.facet_occlusion(grid.vertices, H_CELLS, 1.0, RADIUS, 16)
    ref = brute_force_facets(grid.vertices, H_CELLS, 1.0, RADIUS, rings=6, sectors=24, step=0.25)
    assert got.shape == (N, N, 2) and 0.2 < ref.mean() < 0.95
    err = np.abs(got - ref).mean()
    assert err < goal, err
    texel = np.abs(_texel_occlusion_at_centroids(height, grid) - ref).mean()
    if maker is not scanned:
        assert texel > 2.5 * err, (texel, err)


def _height_on_triangles(z, x, y):
    """The periodic relief ``z`` (cell units, rows y, columns x) on its triangles, split as Blender
    splits them (core/height_grid.folded), at the points (x, y): independent of core/ao's reads."""
    n, m = z.shape
    i, j = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - i, y - j
    g00, g10 = z[j % n, i % m], z[j % n, (i + 1) % m]
    g01, g11 = z[(j + 1) % n, i % m], z[(j + 1) % n, (i + 1) % m]
    flip = height_grid.folded(g00, g10, g01, g11)
    (a1, p1, q1), (a2, p2, q2) = height_grid.cell_planes(g00, g10, g01, g11, flip)
    return np.where(height_grid.on_first(fx, fy, flip), a1 + fx * p1 + fy * q1, a2 + fx * p2 + fy * q2)


def test_the_occlusion_horizon_sampled_at_the_crossings_is_the_exact_one():
    """The largest (z - z0) / d along a line over the triangles, found by 40000 samples of the line,
    is reached at facets.crossing_distances; half-cell samples (the former) fall short on steep relief."""
    rng = np.random.default_rng(11)
    z = rng.random((9, 9)) * 8.0
    reach = 7.0
    short = 0
    for _ in range(40):
        oy, ox = rng.random(2) * 3.0
        phi = rng.uniform(0.0, 2.0 * math.pi)
        c, s = math.cos(phi), math.sin(phi)
        z0 = _height_on_triangles(z, np.array([ox]), np.array([oy]))[0]

        def tangent(t):
            t = np.asarray(t, np.float64)
            return (_height_on_triangles(z, ox + t * c, oy + t * s) - z0) / t
        fine = tangent(np.linspace(1e-3, reach, 40000)).max()
        at = facets.crossing_distances(phi, (oy, ox), reach)
        assert all(0.0 < t <= reach for t in at) and at == sorted(at)
        best = tangent(at).max()
        assert best >= fine - 1e-6 and best <= fine + 1e-3 * max(1.0, abs(fine)), (best, fine)
        short += tangent(np.arange(1, 15) * 0.5).max() < fine - 0.01
    assert short >= 10, short


@pytest.mark.parametrize("maker", [walls, noise])
def test_steep_relief_is_occluded_without_bias(maker):
    """At ten cells per unit height (H = 0.08 on a 2 x 2 plane at 256 px) the horizons exact to the
    radius: measured mean bias -0.002 (walls) and -0.004 (noise) against the rays, mean error 0.011
    and 0.016; the former half-cell samples left the triangles too open, +0.026 and +0.019."""
    grid = exact.displace_grid(maker(N, 3))
    got = facets.facet_occlusion(grid.vertices, 10.0, 1.0, facets.EXACT_REACH, 16)
    ref = brute_force_facets(grid.vertices, 10.0, 1.0, facets.EXACT_REACH, rings=6, sectors=24, step=0.1)
    assert abs((got - ref).mean()) < 0.008, (got - ref).mean()
    assert np.abs(got - ref).mean() < 0.02
    former = facets.facet_occlusion(grid.vertices, 10.0, 1.0, facets.EXACT_REACH, 16, crossings=False)
    assert (former - ref).mean() > 0.015


def test_every_radius_has_the_window_maxima_its_samples_read():
    """The occlusion's samples beyond the reach can stand for larger windows than the gather's (at
    36.87 cells: level 3 against 2); the pyramid is built for both (an IndexError before)."""
    grid = exact.displace_grid(np.random.default_rng(0).random((8, 8)))
    for radius in (1.0, 9.99, 10.01, 36.87, 79.52, 81.92, 298.71):
        assert max(facets.occlusion_distances(radius)[1]) >= 0
        for wrap in ("repeat", "clamp"):
            got = facets.facet_occlusion(grid.vertices, 4.0, 1.0, radius, 8, wrap)
            assert np.isfinite(got).all() and 0.0 <= got.min() and got.max() <= 1.0


def test_flat_and_tilted_grids_are_open_and_clamp_has_the_border_cells():
    flat = facets.facet_occlusion(np.zeros((8, 8)), 1.0, 1.0, 4.0)
    assert flat.shape == (8, 8, 2) and np.all(flat == 1.0)
    ramp = np.tile(np.linspace(0, 1, 24), (24, 1))
    tilted = facets.facet_occlusion(ramp, 12.0, 1.0, 6.0, wrap="clamp")
    # The gather layout of clamp: cells -1 .. n - 1 (core/exact.gather_cells).
    assert tilted.shape == (25, 25, 2)
    assert np.abs(tilted[8:-8, 8:-8] - 1.0).max() < 2e-3
    # A triangle facing a wall sees less sky than one facing away from it.
    h = np.zeros((16, 16))
    h[:, 8] = 1.0
    occ = facets.facet_occlusion(exact.displace_grid(h).vertices, 8.0, 1.0, 12.0)
    assert occ[4, 8, 0] > 0.9  # the plateau's top, in the gather layout's cell 8
    assert occ[4, 5, 0] < occ[4, 2, 0] - 0.05  # the floor nearer the wall


def test_gather_matches_rays_from_each_triangle():
    """The light the triangles send each other, constant per triangle, against rays from the
    triangles: measured 7.6 % RMS of the mean on thin walls; the senders moved by three cells are
    clearly further off."""
    height = walls(N, 4)
    grid = exact.displace_grid(height)
    z = grid.vertices * H_CELLS
    rng = np.random.default_rng(1)
    radiance = rng.uniform(0.0, 1.0, (2, N, N, 2)).astype(np.float32)
    radiance[..., 1] = 1.0  # a uniform sender: the gather is the occluded share
    setup = facets._setup(z.astype(np.float32), RADIUS, "repeat")
    got = facets.facet_gather(setup, radiance, RADIUS, 16, "repeat")
    ref = brute_force_facets(grid.vertices, H_CELLS, 1.0, RADIUS, radiance=radiance, rings=6, sectors=24, step=0.25)
    occ = facets.facet_occlusion(grid.vertices, H_CELLS, 1.0, RADIUS, 16)
    assert ref[..., 0].mean() > 0.05
    rel = np.sqrt(np.mean((got - ref) ** 2)) / ref.mean()
    print("gather RMS / mean %.3f" % rel)
    assert rel < 0.12, rel
    assert abs(got[..., 0].mean() - ref[..., 0].mean()) < 0.05 * ref[..., 0].mean()
    # Uniform radiance: what is not open is hidden by the relief (up to the two quadratures).
    assert np.abs(got[..., 1] - (1.0 - np.moveaxis(occ, -1, 0))).mean() < 0.03
    # The same gather with the senders' radiance moved by three cells is clearly off.
    moved = facets.facet_gather(setup, np.roll(radiance, 3, axis=2), RADIUS, 16, "repeat")
    err = np.sqrt(np.mean((got[..., 0] - ref[..., 0]) ** 2))
    assert np.sqrt(np.mean((moved[..., 0] - ref[..., 0]) ** 2)) > 1.5 * err


def test_bounce_is_linear_in_the_light_and_sun_below_the_horizon_gives_none():
    height = terraces(N, 2)
    grid = exact.displace_grid(height)
    args = (grid, height, 0.1, 1.0 / N)
    sun, world = facets.facet_bounce(*args, np.array([0.5, 0.5, 0.5]), (0.2, 0.1, 0.5), radius=0.3)
    assert sun.shape == world.shape == (2, N, N, 3)
    assert sun.mean() > 0.0 and world.mean() > 0.0
    below, world2 = facets.facet_bounce(*args, np.array([0.5, 0.5, 0.5]), (0.2, 0.1, -0.5), radius=0.3)
    assert np.all(below == 0.0)
    np.testing.assert_allclose(world2, world, rtol=1e-5)
    # One bounce is linear in the albedo; colour channels stay apart.
    one, _ = facets.facet_bounce(*args, np.array([0.2, 0.4, 0.0]), (0.2, 0.1, 0.5), radius=0.3, bounces=1)
    half, _ = facets.facet_bounce(*args, np.array([0.1, 0.2, 0.0]), (0.2, 0.1, 0.5), radius=0.3, bounces=1)
    np.testing.assert_allclose(one, 2.0 * half, rtol=1e-4, atol=1e-7)
    assert np.all(one[..., 2] == 0.0)


def test_bad_options_are_named():
    g = np.zeros((8, 8))
    with pytest.raises(BumpKitError, match="radius"):
        facets.facet_occlusion(g, 1.0, 1.0, 0.5)
    with pytest.raises(BumpKitError, match="directions"):
        facets.facet_occlusion(g, 1.0, 1.0, 4.0, directions=3)
    with pytest.raises(BumpKitError, match="bounces"):
        facets.facet_bounce(exact.displace_grid(g), g, 1.0, 1.0, np.ones(3), (0, 0, 1), radius=4.0, bounces=0)
    with pytest.raises(BumpKitError, match="not finite|finite"):
        facets.facet_occlusion(np.full((8, 8), np.nan), 1.0, 1.0, 4.0)


def test_cells_blender_splits_on_the_other_diagonal_get_their_own_triangles(monkeypatch):
    """White noise rising twelve cells per unit height: 11 % of the cells fold, and Blender splits
    them on the other diagonal (core/exact.Grid.flips). Against rays from those triangles the
    occlusion there is off by 0.022 on average (measured; 0.11 with every cell on the UV diagonal,
    the former bake), the gather of a random sender by 23 % RMS of the mean (47 % before; 13 % on
    the other cells, a hard sender at this rise)."""
    hc = 12.0
    grid = exact.displace_grid(noise(N, 5))
    z = (grid.vertices * hc).astype(np.float32)
    flips = facets.cell_flips(np.pad(z, ((0, 1), (0, 1)), mode="wrap"))[:-1, :-1]
    np.testing.assert_array_equal(flips, exact.split_flips(grid, hc, (N, N)))
    assert 0.05 < flips.mean() < 0.3
    ref = brute_force_facets(grid.vertices, hc, 1.0, RADIUS, rings=6, sectors=24, step=0.25)
    rng = np.random.default_rng(2)
    radiance = rng.uniform(0.0, 1.0, (2, N, N, 1)).astype(np.float32)
    ref_g = brute_force_facets(grid.vertices, hc, 1.0, RADIUS, radiance=radiance, rings=6, sectors=24, step=0.25)

    def errors():
        occ = facets.facet_occlusion(grid.vertices, hc, 1.0, RADIUS, 16)
        gathered = facets.facet_gather(facets._setup(z, RADIUS, "repeat"), radiance, RADIUS, 16, "repeat")
        return (np.abs(occ - ref)[flips].mean(),
                np.sqrt(np.mean((gathered - ref_g)[:, flips] ** 2)) / ref_g.mean(), occ)

    occ_err, gather_err, occ = errors()
    assert occ_err < 0.04 and gather_err < 0.3, (occ_err, gather_err)
    # A flipped cell's first triangle is the one that holds g01 (fx <= fy), not the UV diagonal's.
    assert np.abs(occ[..., 0] - ref[..., 0])[flips].mean() < 0.5 * np.abs(occ[..., 0] - ref[..., 1])[flips].mean()
    # Every cell on the UV diagonal (the former bake) is far further off there.
    monkeypatch.setattr(facets, "cell_flips", lambda p: np.zeros(p.shape, bool))
    plain_occ, plain_gather, _ = errors()
    assert occ_err < 0.4 * plain_occ and gather_err < 0.7 * plain_gather, (plain_occ, plain_gather)
    # Each centroid lies on its own triangle of the split grid.
    uv = facets.centroid_uv((N, N), grid, flips)
    first = exact.blender_split(grid, hc, (N, N)).locate(uv[..., 0], uv[..., 1])[-1]
    assert np.all(first[0]) and not np.any(first[1])


#: A wall across the map 40 cells high and four texels thick on a flat floor (as 4-texel ridges at
#: H = 0.08 on a 2 x 2 plane at 1024 px), gathered over 64 cells.
WALL_CELLS, WALL_RADIUS = 40.0, 64.0


def _wall_facets():
    h = np.zeros((128, 64))
    h[60:64, :] = 1.0
    grid = exact.displace_grid(h)
    z = (grid.vertices * WALL_CELLS).astype(np.float32)
    setup = facets._setup(z, WALL_RADIUS, "repeat")
    margin = setup[2]
    inner = (slice(margin, margin + z.shape[0]), slice(margin, margin + z.shape[1]))
    nz = np.stack([tri[2][inner] for tri in setup[4]])
    row = np.arange(z.shape[0])[None, :, None]
    face = nz < 0.5
    top = (nz > 0.99) & (row >= 60) & (row < 63)
    return setup, face, top


@pytest.mark.parametrize("row", [50, 54, 57])
def test_the_floor_before_a_tall_wall_sees_its_face_and_never_its_top(row):
    """From the floor a wall's top cannot be seen; its face fills the view factor of a vertical wall
    of height h at distance d, (1 - d / sqrt(d^2 + h^2)) / 2 (measured 1.9 to 2.4 % over it, the face
    being a ramp one cell deep). The gather once read each band of rays at the sample past the
    crossing, which beside a wall many cells high is often its top: 0.07 from the top and 0.24 from
    the face at 9.5 cells."""
    setup, face, top = _wall_facets()
    d = 60.0 - (row + 0.5)
    for sender, goal in ((top, 0.0), (face, 0.5 * (1.0 - d / math.hypot(d, WALL_CELLS)))):
        radiance = np.zeros(sender.shape + (1,), np.float32)
        radiance[sender] = 1.0
        got = float(facets.facet_gather(setup, radiance, WALL_RADIUS, 16, "repeat")[:, row, :, 0].mean())
        if goal == 0.0:
            assert got < 0.002, got
        else:
            assert got == pytest.approx(goal, rel=0.05), (got, goal)
    if row == 50:
        radiance = np.zeros(top.shape + (1,), np.float32)
        radiance[top] = 1.0
        former = facets.facet_gather(setup, radiance, WALL_RADIUS, 16, "repeat", at_crossing=False)
        assert float(former[:, row, :, 0].mean()) > 0.05


def test_two_gathers_and_their_tail_stand_for_four_bounces():
    """The third and fourth bounce extrapolated from two gathers (core/bounce.bounce_tail) against four
    gathers, on white noise and walls rising ten cells per unit height, under a grazing sun and one
    55 degrees high: measured 0.6 to 0.8 % under the four gathers' mean, where two gathers alone
    leave out 3.8 to 4.3 %."""
    for light in ((-0.45, -0.35, 0.82), (-0.45 / 48, -0.35 / 48, 0.82)):
        for maker in (noise, walls):
            height = maker(48, 7)
            grid = exact.displace_grid(height)
            occ = facets.facet_occlusion(grid.vertices, 10.0, 1.0, 40.0, 16)
            run = [facets.facet_bounce(grid, height, 10.0, 1.0, (0.4, 0.4, 0.4), light, 0.0092, 40.0, 8, 1.0, b,
                                       occlusion=occ, depth=d) for b, d in ((2, None), (2, 4), (4, None))]
            two, tail, four = (3.0 * s[..., 0].mean() + 0.25 * w[..., 0].mean() for s, w in run)
            assert four > 1.03 * two
            assert tail == pytest.approx(four, rel=0.015), (maker.__name__, two, tail, four)
            assert np.all(run[1][0] >= run[0][0]) and np.all(run[1][1] >= run[0][1])
