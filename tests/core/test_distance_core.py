# SPDX-License-Identifier: GPL-3.0-or-later
"""Danielsson's transform, distance volumes and the atlas: numpy only."""

import numpy as np
import pytest

from addon.core import distance as dist
from addon.core.errors import BumpKitError
from addon.core.texture import sample_bilinear

# Bounds of the documented error against the exact transform (core/distance.py).
# Measured on smooth relief volumes (tools/measure_limits.py, 64 x 64 x 16 and x 32):
# largest 0.209 voxel, mean below 5e-4; the bound keeps 0.09 voxel of headroom.
MAX_ERR = 0.3
MEAN_ERR = 0.01


def _check_against_exact(mask):
    got, vec = dist.danielsson(mask, return_vectors=True)
    exact = dist.brute_force_distance(mask)
    err = got - exact
    # Every vector points at a real feature, so the result is never short.
    assert err.min() >= -1e-9
    assert err.max() <= MAX_ERR
    assert err.mean() <= MEAN_ERR
    idx = np.indices(mask.shape)
    target = idx + vec
    assert mask[tuple(target.reshape(mask.ndim, -1))].all()
    assert np.allclose(np.sqrt((vec.astype(np.float64) ** 2).sum(axis=0)), got)
    return err


@pytest.mark.parametrize("seed", range(6))
def test_danielsson_random_2d(seed):
    rng = np.random.default_rng(seed)
    mask = rng.random((37, 41)) < rng.choice([0.003, 0.02, 0.2])
    mask[rng.integers(37), rng.integers(41)] = True
    _check_against_exact(mask)


@pytest.mark.parametrize("seed", range(4))
def test_danielsson_random_3d(seed):
    rng = np.random.default_rng(100 + seed)
    mask = rng.random((9, 17, 19)) < rng.choice([0.002, 0.02, 0.1])
    mask[rng.integers(9), rng.integers(17), rng.integers(19)] = True
    _check_against_exact(mask)


def test_danielsson_point_line_plane():
    point = np.zeros((11, 13, 15), bool)
    point[4, 6, 9] = True
    err = _check_against_exact(point)
    assert err.max() == 0.0  # a single point: every distance is exact
    d = dist.danielsson(point)
    assert d[0, 0, 0] == pytest.approx(np.sqrt(16 + 36 + 81))

    line = np.zeros((31, 29), bool)
    line[np.arange(31), np.clip((np.arange(31) * 0.7).astype(int), 0, 28)] = True  # a slanted line
    _check_against_exact(line)

    plane = np.zeros((12, 10, 9), bool)
    plane[5] = True
    d = dist.danielsson(plane)
    assert np.allclose(d, np.abs(np.arange(12) - 5)[:, None, None] * np.ones((1, 10, 9)))


def test_danielsson_tilted_plane_3d():
    z, y, x = np.indices((10, 16, 16))
    mask = (x + 0.6 * y + 2.3 * z) < 14.0
    _check_against_exact(mask)


def test_danielsson_edge_cases():
    assert np.isinf(dist.danielsson(np.zeros((4, 5), bool))).all()
    assert (dist.danielsson(np.ones((3, 4, 5), bool)) == 0).all()
    with pytest.raises(BumpKitError):
        dist.danielsson(np.zeros(7, bool))
    with pytest.raises(BumpKitError):
        dist.danielsson(np.zeros((0, 3), bool))


def test_danielsson_matches_scipy_on_relief_volume():
    scipy_ndimage = pytest.importorskip("scipy.ndimage")
    y, x = np.mgrid[0:64, 0:64]
    h = np.clip(0.5 + 0.3 * np.sin(x / 5.0) * np.cos(y / 7.0) + 0.2 * (((x // 16) + (y // 8)) % 2), 0, 1)
    solid = dist.height_to_solid(h, 16)
    got = dist.danielsson(solid)
    exact = scipy_ndimage.distance_transform_edt(~solid)
    err = got - exact
    assert err.min() >= -1e-9 and err.max() <= MAX_ERR and err.mean() <= MEAN_ERR


@pytest.mark.parametrize("slices", [16, 32])
def test_danielsson_matches_scipy_on_smooth_volumes(slices):
    from scipy import ndimage

    yy, xx = np.mgrid[0:64, 0:64] / 64.0
    h = np.clip(0.5 + 0.25 * np.sin(2 * np.pi * (xx + 0.3 * yy)) * np.cos(4 * np.pi * yy)
                + 0.15 * np.sin(6 * np.pi * (xx - yy)), 0, 1)
    solid = dist.height_to_solid(h, slices)
    err = dist.danielsson(solid) - ndimage.distance_transform_edt(~solid)
    assert err.min() >= -1e-9  # never short: every vector points at a solid voxel
    assert err.max() <= MAX_ERR
    assert err.mean() <= MEAN_ERR
    assert err.max() > 0.0  # a smooth volume does show the propagation error (0.19 to 0.21 measured)


# -- volumes ----------------------------------------------------------------

def test_volume_flat_plane():
    h = np.full((8, 10), 0.5)
    solid = dist.height_to_solid(h, 16)
    # Centres at k + 0.5 < 8: slices 0..7 solid.
    assert solid[:8].all() and not solid[8:].any()
    vol = dist.distance_volume(h, 16)
    expected = np.clip((np.arange(16) - 7).clip(0) / 16.0, 0, 1)
    assert np.allclose(vol, expected[:, None, None])
    # Voxel-centre rule at the boundary: h * D = 8.5 puts slice 8's centre on the surface (not solid).
    assert dist.height_to_solid(np.full((2, 2), 8.5 / 16), 16)[:9].sum() == 8 * 4


def test_volume_box_clamp_and_repeat():
    h = np.zeros((20, 20))
    h[8:12, 5:9] = 1.0  # a box column, full height
    vol = dist.distance_volume(h, 8, wrap="clamp") * 8
    solid = dist.height_to_solid(h, 8)
    assert solid[:, 8:12, 5:9].all() and solid.sum() == 8 * 16
    # Horizontal distance to the box, same in every slice.
    r, c = np.indices((20, 20))
    dr = np.maximum(np.maximum(8 - r, r - 11), 0)
    dc = np.maximum(np.maximum(5 - c, c - 8), 0)
    exact = np.minimum(np.sqrt(dr ** 2 + dc ** 2), 8.0)
    assert np.allclose(vol, exact[None].repeat(8, axis=0), atol=1e-6)
    # Repeat: the box seen across the left edge is closer than across the map.
    rep = dist.distance_volume(h, 8, wrap="repeat") * 8
    dc_wrap = np.minimum(dc, np.maximum(5 + 20 - c, 0))
    exact_wrap = np.minimum(np.sqrt(dr ** 2 + dc_wrap.clip(0) ** 2), 8.0)
    assert rep[0, 10, 19] == pytest.approx(exact_wrap[10, 19])
    assert rep[0, 10, 19] < vol[0, 10, 19]


def test_volume_empty_and_resample():
    assert (dist.distance_volume(np.zeros((4, 4)), 4) == 1.0).all()
    h = np.random.default_rng(3).random((16, 16))
    vol = dist.distance_volume(h, 8, size=(8, 12))
    assert vol.shape == (8, 8, 12)
    with pytest.raises(BumpKitError):
        dist.height_to_solid(np.full((2, 2), np.nan), 4)


# -- atlas ------------------------------------------------------------------

def test_atlas_round_trip_and_borders():
    rng = np.random.default_rng(5)
    vol = rng.random((5, 6, 7)).astype(np.float32)
    atlas, layout = dist.pack_atlas(vol, wrap="repeat")
    assert atlas.shape == (8, 5 * 9) == (layout["atlas_height"], layout["atlas_width"])
    assert np.array_equal(dist.unpack_atlas(atlas, layout), vol)
    # The border of tile 2 repeats the opposite edge.
    tile = atlas[:, 2 * 9:3 * 9]
    assert np.array_equal(tile[1:-1, 0], vol[2][:, -1])
    assert np.array_equal(tile[0, 1:-1], vol[2][-1])
    layout2 = dist.layout_from_json(dist.layout_to_json(layout))
    assert layout2 == layout
    with pytest.raises(BumpKitError):
        dist.unpack_atlas(atlas[:, :-1], layout)
    with pytest.raises(BumpKitError):
        dist.layout_from_json('{"format": "other"}')


@pytest.mark.parametrize("wrap", ["repeat", "clamp"])
def test_sample_atlas_is_trilinear_volume_lookup(wrap):
    rng = np.random.default_rng(7)
    vol = rng.random((4, 6, 8))
    atlas, layout = dist.pack_atlas(vol, wrap=wrap)
    s = rng.uniform(-0.3, 1.3, 300)
    t = rng.uniform(-0.3, 1.3, 300)
    level = rng.uniform(0.0, 4.0, 300)
    got = dist.sample_atlas(atlas, layout, s, t, level)
    slices = np.stack([sample_bilinear(vol[k], s, t, wrap=wrap) for k in range(4)])
    f = np.clip(level - 0.5, 0, 3)
    k0 = np.minimum(np.floor(f), 2).astype(int)
    frac = f - k0
    expected = slices[k0, np.arange(300)] * (1 - frac) + slices[k0 + 1, np.arange(300)] * frac
    assert np.allclose(got, expected, atol=1e-12)


@pytest.mark.parametrize("wrap", ["repeat", "clamp"])
def test_gathered_atlas_reads_the_same(wrap):
    """The RGBA gather packing (one Closest read per slice in the shader) gives sample_atlas's values."""
    rng = np.random.default_rng(8)
    vol = rng.random((5, 7, 9))
    atlas, layout = dist.pack_atlas(vol, wrap=wrap)
    quads = dist.gather_quads(atlas)
    assert quads.shape == atlas.shape + (4,) and np.array_equal(quads[..., 0], atlas)
    # G is the right neighbour, B the one above (previous file row).
    assert quads[3, 4, 1] == atlas[3, 5] and quads[3, 4, 2] == atlas[2, 4] and quads[3, 4, 3] == atlas[2, 5]
    s, t, level = rng.uniform(-0.5, 1.5, (3, 500))
    level = level * 3 + 1
    assert np.allclose(dist.sample_gathered(quads, layout, s, t, level), dist.sample_atlas(atlas, layout, s, t, level),
                       atol=1e-6)


# -- files and the command line ---------------------------------------------

