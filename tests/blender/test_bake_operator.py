# SPDX-License-Identifier: GPL-3.0-or-later
"""Operator bumpkit.bake_normal_map: FINISHED and CANCELLED cases, Non-Color, no replacement."""

import os

import bpy
import numpy as np
import pytest

from addon.io import imageio
from addon.core import heightmap as hm
from addon.ops.bake import BUMPKIT_OT_bake_normal_map

from image_data import blender_pixels, float_image as float_height_image


@pytest.fixture
def height():
    return np.random.default_rng(2).random((12, 16)).astype(np.float32)


def test_registered_with_undo():
    assert hasattr(bpy.ops.bumpkit, "bake_normal_map")
    assert {"REGISTER", "UNDO"} <= set(BUMPKIT_OT_bake_normal_map.bl_options)


def test_bake_from_pixels_matches_core(clean_blender, height):
    float_height_image("bump", height)
    result = bpy.ops.bumpkit.bake_normal_map(height_image="bump", strength=4.0, method="sobel", bits="16")
    assert result == {"FINISHED"}
    img = bpy.data.images["bump_normal"]
    assert img.colorspace_settings.is_data and img.colorspace_settings.name == "Non-Color"
    assert tuple(img.size) == (16, 12) and img.is_float
    codes = hm.bake_normal_map(height, strength=4.0, method="sobel", bits=16)
    got = blender_pixels(img)[..., :3]
    assert np.abs(got * 65535 - codes).max() < 0.05


def test_bake_from_file_reads_exact_codes(clean_blender, tmp_path):
    # A 16-bit PNG loaded as sRGB colour: Blender would linearise its float pixels,
    # so the operator reads the file itself.
    codes = np.linspace(0, 65535, 10 * 10).reshape(10, 10).astype(np.uint16)
    path = tmp_path / "ramp.png"
    imageio.write_image(path, codes, bits=16)
    img = bpy.data.images.load(str(path))
    img.colorspace_settings.name = "sRGB"
    assert bpy.ops.bumpkit.bake_normal_map(height_image=img.name, strength=50.0, bits="16") == {"FINISHED"}
    out = bpy.data.images["ramp_normal"]
    expect = hm.bake_normal_map(codes / np.float32(65535), strength=50.0, bits=16)
    assert np.abs(blender_pixels(out)[..., :3] * 65535 - expect).max() < 0.05


def test_physical_strength_and_options(clean_blender, height):
    float_height_image("h", height)
    assert bpy.ops.bumpkit.bake_normal_map(
        height_image="h", output_name="dx", use_physical=True, height_scale=0.08, texel_size=0.02,
        wrap="clamp", invert=True, convention="directx", method="forward") == {"FINISHED"}
    expect = hm.bake_normal_map(height, strength=4.0, wrap="clamp", invert=True, convention="directx",
                                method="forward", bits=8)
    got = np.rint(blender_pixels(bpy.data.images["dx"])[..., :3] * 255)
    assert np.array_equal(got, expect)


def test_hybrid_alpha_channel_packed(clean_blender, height):
    float_height_image("h", height)
    assert bpy.ops.bumpkit.bake_normal_map(height_image="h", hybrid="alpha", bits="16") == {"FINISHED"}
    img = bpy.data.images["h_hybrid"]
    assert img.alpha_mode == "CHANNEL_PACKED" and img.colorspace_settings.is_data
    px = blender_pixels(img)
    assert np.abs(px[..., 3] - height).max() < 1e-4
    n, hh = hm.decode_hybrid(np.rint(px * 65535).astype(np.uint16), "alpha")
    assert np.abs(hh - height).max() < 1e-4


def test_float_bits_give_biased_image_unbiased_file(clean_blender, height, tmp_path):
    float_height_image("h", height)
    path = tmp_path / "n.exr"
    assert bpy.ops.bumpkit.bake_normal_map(height_image="h", bits="32", strength=3,
                                           filepath=str(path)) == {"FINISHED"}
    n = hm.bake_normal_map(height, strength=3, bits=32)
    assert np.allclose(blender_pixels(bpy.data.images["h_normal"])[..., :3], n * 0.5 + 0.5, atol=1e-6)
    assert np.allclose(imageio.read_image(path).pixels, n, atol=1e-7)


def test_saves_file_and_refuses_existing_file(clean_blender, height, tmp_path):
    float_height_image("h", height)
    path = tmp_path / "n.png"
    assert bpy.ops.bumpkit.bake_normal_map(height_image="h", strength=2, filepath=str(path)) == {"FINISHED"}
    expect = hm.bake_normal_map(height, strength=2, bits=8)
    assert np.array_equal(imageio.read_image(path).pixels, expect)
    before = path.read_bytes()
    # Same file again under another image name: refused, file unchanged, no image made.
    assert bpy.ops.bumpkit.bake_normal_map(height_image="h", output_name="other", strength=9,
                                           filepath=str(path)) == {"CANCELLED"}
    assert path.read_bytes() == before and "other" not in bpy.data.images
    assert bpy.ops.bumpkit.bake_normal_map(height_image="h", output_name="other", strength=9,
                                           filepath=str(path), overwrite=True) == {"FINISHED"}
    assert path.read_bytes() != before
    assert sorted(os.listdir(tmp_path)) == ["n.png"]


def test_refuses_to_replace_existing_image(clean_blender, height):
    float_height_image("h", height)
    keep = bpy.data.images.new("h_normal", 4, 4)
    keep.pixels.foreach_set(np.full(64, 0.25, np.float32))
    assert bpy.ops.bumpkit.bake_normal_map(height_image="h") == {"CANCELLED"}
    assert tuple(keep.size) == (4, 4) and np.allclose(blender_pixels(keep), 0.25, atol=1 / 255)
    assert len(bpy.data.images) == 2
    # Asked to: the image is refilled in place under its name.
    assert bpy.ops.bumpkit.bake_normal_map(height_image="h", overwrite=True) == {"FINISHED"}
    assert tuple(bpy.data.images["h_normal"].size) == (16, 12)


@pytest.mark.parametrize("kwargs", [
    dict(height_image="missing"),
    dict(height_image=""),
    dict(height_image="h", output_name="h"),
    dict(height_image="h", bits="32", filepath="//x.png"),
    dict(height_image="h", use_physical=True, texel_size=0.0),
    dict(height_image="h", channel="A", filepath="/no/such/folder/x.png"),
])
def test_cancelled_cases(clean_blender, height, kwargs):
    float_height_image("h", height)
    assert bpy.ops.bumpkit.bake_normal_map(**kwargs) == {"CANCELLED"}
    assert [i.name for i in bpy.data.images] == ["h"]


def test_bad_pixels_cancelled(clean_blender):
    h = np.zeros((4, 4), np.float32)
    h[1, 1] = np.nan
    float_height_image("nan", h)
    assert bpy.ops.bumpkit.bake_normal_map(height_image="nan") == {"CANCELLED"}
    assert "nan_normal" not in bpy.data.images


def test_hybrid_alpha_8bit_zero_height_keeps_normal(clean_blender):
    # Alpha is data: a texel with h = 0 keeps its RGB in the Blender image too.
    h = np.zeros((6, 8), np.float32)
    h[:, 4:] = 1.0
    float_height_image("step", h)
    assert bpy.ops.bumpkit.bake_normal_map(height_image="step", hybrid="alpha", strength=2) == {"FINISHED"}
    px = np.rint(blender_pixels(bpy.data.images["step_hybrid"]) * 255)
    expect = hm.bake_normal_map(h, strength=2, hybrid="alpha", bits=8)
    assert np.array_equal(px, expect)
    assert (px[:, 3, 3] == 0).all() and (px[:, 3, 0] < 128).all()
