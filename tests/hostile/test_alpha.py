# SPDX-License-Identifier: GPL-3.0-or-later
"""Alpha never enters a height: grey+alpha, RGBA and palette PNGs with
transparency give the heights (and bakes) of the same file without alpha,
read from files and through Blender images, in every bake."""

import os

import bpy
import numpy as np
import pytest

from addon.blender import images
from addon.cli import main
from addon.io import distance_maps, imageio
from addon.blender.images import height_of_image

import pngraw
from hostile_support import noise

SHAPE = (18, 22)


def _codes():
    return np.rint(noise(SHAPE, seed=5) * 255).astype(np.uint8)


def _alpha():
    """Transparency with fully transparent texels (0), half and opaque."""
    a = np.zeros(SHAPE, np.uint8)
    a[:, 7:14] = 128
    a[:, 14:] = 255
    a[::3, 14:] = 3
    return a


def _write(path, pixels, alpha_channel=None):
    """Stored as given (alpha unassociated), as a painting program saves it."""
    from addon.io.imageio import oiio

    io = oiio()
    h, w, c = pixels.shape
    spec = io.ImageSpec(w, h, c, "uint8")
    if alpha_channel is not None:
        spec.alpha_channel = alpha_channel
        spec.attribute("oiio:UnassociatedAlpha", 1)
    out = io.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(pixels) and out.close()
    return path


@pytest.fixture
def files(tmp_path):
    g, a = _codes(), _alpha()
    rgb = np.repeat(g[:, :, None], 3, axis=2)
    made = {
        "grey": _write(tmp_path / "grey.png", g[:, :, None]),
        "grey_alpha": _write(tmp_path / "grey_alpha.png", np.stack([g, a], axis=2), alpha_channel=1),
        "rgb": _write(tmp_path / "rgb.png", rgb),
        "rgba": _write(tmp_path / "rgba.png", np.concatenate([rgb, a[:, :, None]], axis=2), alpha_channel=3),
    }
    # A palette PNG: index = grey code, the palette entry's alpha varies.
    palette = np.repeat(np.arange(256, dtype=np.uint8)[:, None], 3, axis=1)
    palette_alpha = ((np.arange(256) * 37) % 256).astype(np.uint8)
    pngraw.palette_png(tmp_path / "palette.png", g, palette, palette_alpha)
    made["palette"] = tmp_path / "palette.png"
    return made


PAIRS = [("grey_alpha", "grey"), ("rgba", "rgb"), ("palette", "rgb")]


@pytest.mark.parametrize("name,ref", PAIRS)
def test_file_heights_ignore_alpha(files, name, ref):
    assert imageio.read_image(files[name]).channels in (2, 4)  # the alpha is really there
    h = imageio.read_height(files[name])
    assert np.array_equal(h, imageio.read_height(files[ref]))
    # The same file read with alpha associated (OpenImageIO's default) would differ.
    premul = imageio.read_image(files[name], unassociated_alpha=False).pixels
    assert not np.array_equal(premul[:, :, 0], imageio.read_image(files[name]).pixels[:, :, 0])


@pytest.mark.parametrize("name,ref", PAIRS)
def test_command_line_bakes_ignore_alpha(files, tmp_path, name, ref, capsys):
    for command, ext in (("bake-normal", "png"), ("bake-distance", "png")):
        outs = []
        for stem in (name, ref):
            out = tmp_path / f"{stem}_{command}.{ext}"
            extra = ["--slices", "4"] if command == "bake-distance" else ["--strength", "6"]
            assert main([command, str(files[stem]), "-o", str(out), "-q", *extra]) == 0
            outs.append(imageio.read_image(out).pixels)
        assert np.array_equal(outs[0], outs[1]), command
    capsys.readouterr()


@pytest.mark.parametrize("mode", ["STRAIGHT", "PREMUL", "CHANNEL_PACKED", "NONE"])
@pytest.mark.parametrize("name,ref", PAIRS)
def test_blender_images_ignore_alpha(files, name, ref, mode):
    """From the file (unchanged image) and from pixels (packed image), any alpha mode."""
    expected = imageio.read_height(files[ref])
    image = images.load_image(files[name], alpha_mode=mode)
    height, source = height_of_image(image)
    assert source == "file" and np.array_equal(height, expected)
    image.pack()
    height, source = height_of_image(image)
    assert source == "pixels"
    np.testing.assert_allclose(height, expected, atol=1e-6)


@pytest.mark.parametrize("name,ref", PAIRS)
def test_operators_and_caches_ignore_alpha(files, name, ref):
    results = {}
    for stem in (name, ref):
        image = images.load_image(files[stem], alpha_mode="STRAIGHT")
        image.name = stem
        assert bpy.ops.bumpkit.bake_normal_map(height_image=stem, output_name=f"{stem}_n", strength=4.0) == {"FINISHED"}
        normal = images.image_to_array(bpy.data.images[f"{stem}_n"])
        atlas, _layout = distance_maps.ensure_distance_atlas(image, slices=4)
        cone, _layout = distance_maps.ensure_cone_map(image, radius=4)
        results[stem] = (normal, images.image_to_array(atlas), images.image_to_array(cone))
    for a, b in zip(results[name], results[ref]):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("name,ref", PAIRS)
def test_osl_textures_carry_no_alpha(files, name, ref):
    """OSL reads heights with texture(); a file with alpha is handed over as an alpha-free EXR."""
    from addon.blender import osl

    opaque = images.load_image(files[ref])
    assert osl.image_file_for_osl(opaque) == str(files[ref])  # no alpha: used where it is
    image = images.load_image(files[name])
    path = osl.image_file_for_osl(image)
    assert path != str(files[name]) and imageio.image_channels(path) == 3
    np.testing.assert_allclose(imageio.read_height(path), imageio.read_height(files[ref]), atol=1e-6)
