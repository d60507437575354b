# SPDX-License-Identifier: GPL-3.0-or-later
"""Danielsson's transform, distance volumes, the atlas, the baker, its CLI and operator."""

import json
import os

import bpy
import numpy as np
import pytest

from addon.io import distance_maps
from addon.cli import main as cli_main
from addon.core import distance as dist
from addon.core.errors import BumpKitError, OutputExistsError
from addon.core.texture import sample_bilinear
from addon.io.imageio import read_image, write_image

# Bounds of the documented error against the exact transform (core/distance.py).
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

@pytest.fixture
def height_file(tmp_path):
    y, x = np.mgrid[0:24, 0:32]
    h = (0.5 + 0.4 * np.sin(x / 4.0) * np.cos(y / 5.0)).astype(np.float32)
    path = tmp_path / "height.png"
    write_image(path, h, bits=16)
    return str(path), np.round(h * 65535) / 65535


@pytest.mark.parametrize("ext,bits,tol", [(".png", 16, 0.5 / 65535 + 1e-7), (".png", 8, 0.5 / 255 + 1e-7),
                                          (".tif", 16, 0.5 / 65535 + 1e-7), (".exr", 32, 1e-7)])
def test_bake_file_round_trip(tmp_path, height_file, ext, bits, tol):
    src, h = height_file
    out = str(tmp_path / ("atlas" + ext))
    layout = distance_maps.bake_distance_file(src, out, slices=8, bits=bits)
    meta = read_image(out).metadata
    if ext != ".tif":
        assert json.loads(meta[distance_maps.LAYOUT_KEY])["slices"] == 8
    assert json.loads(meta["ImageDescription"])["tile_width"] == 32
    with open(distance_maps.sidecar_path(out), encoding="utf-8") as fh:
        side = json.load(fh)
    assert side == layout
    atlas, read_back = distance_maps.read_atlas(out)
    assert read_back == layout
    vol = dist.unpack_atlas(atlas, read_back)
    expected = dist.distance_volume(h, 8)
    assert np.abs(vol - expected).max() <= tol


def test_bake_file_refusals(tmp_path, height_file):
    src, _ = height_file
    out = str(tmp_path / "atlas.png")
    distance_maps.bake_distance_file(src, out, slices=4)
    before = open(out, "rb").read()
    with pytest.raises(OutputExistsError):
        distance_maps.bake_distance_file(src, out, slices=8)
    assert open(out, "rb").read() == before
    distance_maps.bake_distance_file(src, out, slices=8, overwrite=True)
    assert distance_maps.read_layout(out)["slices"] == 8
    with pytest.raises(OutputExistsError):
        distance_maps.bake_distance_file(src, src, overwrite=True)
    with pytest.raises(BumpKitError):
        distance_maps.bake_distance_file(src, str(tmp_path / "a.png"), bits=32)
    with pytest.raises(BumpKitError):
        distance_maps.bake_distance_file(src, str(tmp_path / "big.png"), slices=16, size=2048)


def test_cli_exit_codes(tmp_path, height_file, capsys):
    src, _ = height_file
    out = str(tmp_path / "d.png")
    assert cli_main(["bake-distance", src, "-o", out, "--slices", "4", "--size", "16"]) == 0
    assert distance_maps.read_layout(out)["tile_width"] == 16
    assert cli_main(["bake-distance", src, "-o", out]) == 1  # exists
    assert "refusing" in capsys.readouterr().err
    assert cli_main(["bake-distance", src, "-o", out, "--overwrite", "--slices", "2"]) == 0
    assert cli_main(["bake-distance", str(tmp_path / "missing.png"), "-o", str(tmp_path / "m.png")]) == 1
    assert cli_main(["bake-distance", src, src, "-o", out]) == 2  # -o takes one input
    assert cli_main(["bake-distance", src]) == 2  # no output
    assert cli_main(["bake-distance", src, "-o", out, "--slices", "0"]) == 2
    assert cli_main(["bake-distance", src, "-o", str(tmp_path / "x.png"), "--bits", "32"]) == 2
    assert cli_main(["bake-distance", src, "--out-dir", src]) == 2  # not a folder
    assert cli_main(["bake-distance", src, "-o", out, "--format", "png"]) == 2
    assert cli_main(["bake-distance", src, "--out-dir", str(tmp_path / "new"), "-q"]) == 0  # created
    assert os.path.isfile(tmp_path / "new" / "height_distance.png")
    assert json.loads((tmp_path / "new" / "height_distance.json").read_text())["slices"] == 16
    # Batch: one bad input fails (1) but the good one is still baked.
    folder = tmp_path / "out"
    folder.mkdir()
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    assert cli_main(["bake-distance", src, str(bad), "--out-dir", str(folder), "--slices", "4"]) == 1
    assert os.path.isfile(folder / "height_distance.png")
    assert os.path.isfile(folder / "height_distance.json")
    assert not os.path.exists(folder / "bad_distance.png")
    # Two inputs with one stem: the second is refused, the first is baked.
    other = tmp_path / "sub"
    other.mkdir()
    twin = other / "height.png"
    twin.write_bytes(open(src, "rb").read())
    folder2 = tmp_path / "out2"
    assert cli_main(["bake-distance", src, str(twin), "--out-dir", str(folder2), "--format", "exr"]) == 1
    assert distance_maps.read_layout(str(folder2 / "height_distance.exr"))["bits"] == 32


# -- Blender glue -------------------------------------------------------------

def _height_image(name="h", size=(16, 12)):
    from addon.blender.images import array_to_image

    y, x = np.mgrid[0:size[1], 0:size[0]]
    h = 0.5 + 0.4 * np.sin(x / 3.0) * np.cos(y / 2.0)
    return array_to_image(name, h, float_buffer=True), h


def test_fit_size():
    assert distance_maps.fit_size(300, 200, 16) == (300, 200)
    assert distance_maps.fit_size(2048, 1024, 16) == (512, 256)  # the default cap, aspect kept
    assert distance_maps.fit_size(100, 1000, 64) == (25, 254)  # 64 * (254 + 2) = 16384
    assert distance_maps.fit_size(64, 64, 16, size=(32, 48)) == (32, 48)
    with pytest.raises(BumpKitError):
        distance_maps.fit_size(64, 64, 16, size=2000)


def test_ensure_distance_atlas(clean_blender):
    from addon.blender.images import image_to_array

    img, h = _height_image()
    atlas, layout = distance_maps.ensure_distance_atlas(img, slices=8)
    assert atlas.colorspace_settings.is_data and atlas.is_float
    assert tuple(atlas.size) == (layout["atlas_width"], layout["atlas_height"]) == (8 * 18, 14)
    vol = dist.unpack_atlas(image_to_array(atlas)[:, :, 0], layout)
    assert np.abs(vol - dist.distance_volume(h, 8)).max() < 1e-6
    again, _ = distance_maps.ensure_distance_atlas(img, slices=8)
    assert again == atlas and len(bpy.data.images) == 2
    # A foreign image of the atlas's name is left alone: the atlas gets a free name.
    other = bpy.data.images.new(distance_maps.atlas_name(img, 4), 4, 4)
    a4, _ = distance_maps.ensure_distance_atlas(img, slices=4)
    assert a4 != other and tuple(other.size) == (4, 4)


def test_operator(clean_blender, tmp_path):
    img, _ = _height_image("height")
    # An ERROR report makes a scripted operator call raise (after it returned CANCELLED).
    with pytest.raises(RuntimeError, match="No height image"):
        bpy.ops.bumpkit.bake_distance_map(image="nothing")
    assert bpy.ops.bumpkit.bake_distance_map(image="height", slices=4) == {"FINISHED"}
    atlases = [im for im in bpy.data.images if distance_maps.image_layout(im)]
    assert len(atlases) == 1 and distance_maps.image_layout(atlases[0])["slices"] == 4
    path = str(tmp_path / "op.png")
    assert bpy.ops.bumpkit.bake_distance_map(image="height", slices=4, filepath=path) == {"FINISHED"}
    assert len([im for im in bpy.data.images if distance_maps.image_layout(im)]) == 1  # reused
    assert distance_maps.read_layout(path)["slices"] == 4
    # The file exists now: refused without Overwrite, and left as it was.
    before = open(path, "rb").read()
    with pytest.raises(RuntimeError, match="refusing"):
        bpy.ops.bumpkit.bake_distance_map(image="height", slices=4, filepath=path)
    assert open(path, "rb").read() == before
    assert bpy.ops.bumpkit.bake_distance_map(image="height", slices=4, filepath=path, overwrite=True) == {"FINISHED"}


def test_operator_cone_map(clean_blender):
    _height_image("height")
    assert bpy.ops.bumpkit.bake_distance_map(image="height", kind="CONE", cone_radius=8) == {"FINISHED"}
    cones = [im for im in bpy.data.images if im.get(distance_maps.CONE_PROP)]
    assert len(cones) == 1 and cones[0].use_fake_user
    assert json.loads(cones[0][distance_maps.CONE_PROP])["radius"] == 8
    with pytest.raises(RuntimeError, match="Save To"):
        bpy.ops.bumpkit.bake_distance_map(image="height", kind="CONE", filepath="/tmp/x.png")
