# SPDX-License-Identifier: GPL-3.0-or-later
"""Danielsson's transform, distance volumes, the atlas, the baker, its CLI and operator."""

import json
import os

import bpy
import numpy as np
import pytest

from addon.io import distance_maps, imageio
from addon.cli import main as cli_main
from addon.core import distance as dist
from addon.core.errors import BumpKitError, OutputExistsError
from addon.core.texture import sample_bilinear
from addon.io.imageio import read_image, write_image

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


def test_cli_warns_of_heights_outside_the_unit_range(tmp_path, capsys):
    src = str(tmp_path / "signed.exr")
    imageio.write_image(src, np.linspace(-0.5, 1.5, 24 * 24, dtype=np.float32).reshape(24, 24), bits=32)
    assert cli_main(["bake-distance", src, "-o", str(tmp_path / "d.png"), "--slices", "4"]) == 0
    captured = capsys.readouterr()
    out = captured.out + captured.err
    assert "warning: heights run from -0.5 to 1.5, outside [0, 1]" in out and "times 2" in out, out
    ok = str(tmp_path / "unit.exr")
    imageio.write_image(ok, np.linspace(0.0, 1.0, 24 * 24, dtype=np.float32).reshape(24, 24), bits=32)
    assert cli_main(["bake-distance", ok, "-o", str(tmp_path / "u.png"), "--slices", "4"]) == 0
    assert "warning" not in "".join(capsys.readouterr())
