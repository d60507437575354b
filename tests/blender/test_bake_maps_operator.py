# SPDX-License-Identifier: GPL-3.0-or-later
"""Operators bake_height_map, bake_ao_map, bake_curvature_map: new Non-Color images, files, refusals."""

import bpy
import numpy as np
import pytest

from addon.core import ao, curvature, heightmap as hm
from addon.io import imageio
from addon.ops import bake_maps

from bake_relief import smooth_noise
from image_data import blender_pixels as pixels, float_image


@pytest.fixture
def height():
    return smooth_noise(32, seed=4).astype(np.float32)


def test_registered_with_undo():
    for cls in bake_maps._CLASSES:
        assert {"REGISTER", "UNDO"} <= set(cls.bl_options)
        module, name = cls.bl_idname.split(".")
        assert hasattr(getattr(bpy.ops, module), name)


def test_height_from_normal_image(clean_blender, height, tmp_path):
    enc = hm.bake_normal_map(height, strength=3, bits=32)
    float_image("rel_normal", enc * 0.5 + 0.5)  # a Blender image holds (n + 1) / 2
    path = tmp_path / "h.png"
    assert bpy.ops.bumpkit.bake_height_map(source_image="rel_normal", strength=3.0, filepath=str(path)) == {"FINISHED"}
    img = bpy.data.images["rel_normal_height"]
    assert img.colorspace_settings.is_data and img.is_float
    # With a bare strength k the height scale is in texels: k times the stored scale.
    g = pixels(img)[..., 0] * img["bumpkit_height_scale"] / 3.0
    d = (g - g.mean()) - (height - height.mean())
    assert np.sqrt(np.mean(d ** 2)) < 0.003
    assert imageio.read_image(path).pixels.dtype == np.uint16


def test_ao_and_curvature_images_equal_core(clean_blender, height):
    float_image("rel", height)
    assert bpy.ops.bumpkit.bake_ao_map(source_image="rel", height_scale=0.1, texel_size=0.01, radius=0.06,
                                       directions=8, bits="32") == {"FINISHED"}
    expect = ao.ambient_occlusion(height, 0.1, 0.01, radius=0.06, directions=8)
    assert np.abs(pixels(bpy.data.images["rel_ao"])[..., 0] - expect).max() < 1e-6
    assert bpy.ops.bumpkit.bake_curvature_map(source_image="rel", height_scale=0.1, texel_size=0.01,
                                              blur="0,1.5", bits="32") == {"FINISHED"}
    img, _ = curvature.curvature_map(height, 0.1, 0.01, sigmas=(0.0, 1.5))
    got = bpy.data.images["rel_curvature"]
    assert got.colorspace_settings.name == "Non-Color"
    assert np.abs(pixels(got)[..., 0] - img).max() < 1e-6


def test_never_replaces(clean_blender, height, tmp_path):
    float_image("rel", height)
    bpy.data.images.new("rel_ao", 4, 4)
    assert bpy.ops.bumpkit.bake_ao_map(source_image="rel", height_scale=0.1, texel_size=0.01) == {"CANCELLED"}
    assert tuple(bpy.data.images["rel_ao"].size) == (4, 4)
    path = tmp_path / "c.png"
    path.write_bytes(b"keep")
    assert bpy.ops.bumpkit.bake_curvature_map(source_image="rel", height_scale=0.1, texel_size=0.01,
                                              filepath=str(path)) == {"CANCELLED"}
    assert path.read_bytes() == b"keep" and "rel_curvature" not in bpy.data.images
    assert bpy.ops.bumpkit.bake_ao_map(source_image="rel", height_scale=0.1, texel_size=0.01,
                                       overwrite=True) == {"FINISHED"}
    assert tuple(bpy.data.images["rel_ao"].size) == (32, 32)


@pytest.mark.parametrize("op,kwargs", [
    ("bake_ao_map", dict(source_image="nope", height_scale=0.1, texel_size=0.01)),
    ("bake_ao_map", dict(source_image="rel", height_scale=0.1, texel_size=0.0)),
    ("bake_ao_map", dict(source_image="rel", height_scale=0.1, texel_size=0.01, directions=3)),
    ("bake_curvature_map", dict(source_image="rel", height_scale=0.1, texel_size=0.01, blur="x")),
    ("bake_height_map", dict(source_image="rel", strength=0.0)),
    ("bake_height_map", dict(source_image="rel", output_name="rel")),
])
def test_cancelled_cases(clean_blender, height, op, kwargs):
    float_image("rel", height)
    assert getattr(bpy.ops.bumpkit, op)(**kwargs) == {"CANCELLED"}


def test_panel_bake_box_draws_the_buttons(clean_blender, height):
    from addon.ui import bake_maps as ui_maps

    class Recorder:
        def __init__(self):
            self.ops, self.labels, self.enabled = [], [], True

        def column(self, align=False):
            return self

        def row(self, align=False):
            return self

        def label(self, text="", icon="NONE"):
            self.labels.append(text)

        def operator(self, idname, text="", icon="NONE"):
            self.ops.append(idname)
            return type("Props", (), {})()

    rec = Recorder()
    ui_maps.draw_bake_maps(rec, bpy.context)
    assert "Pick or load an image" in rec.labels and len(rec.ops) == 3
    bpy.context.scene.bumpkit.height_image = float_image("rel", height)
    rec = Recorder()
    ui_maps.draw_bake_maps(rec, bpy.context)
    assert rec.ops == ["bumpkit.bake_height_map", "bumpkit.bake_ao_map", "bumpkit.bake_curvature_map"]
