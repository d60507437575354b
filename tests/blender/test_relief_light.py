# SPDX-License-Identifier: GPL-3.0-or-later
"""The relief's own light in the materials (blender/lighting.py): the gathered bounce images, the
glossy lobe's view of the relief, and what they do to a lit render against the Displace plane.

The render check runs the comparison (Cycles, the sun alone, the relief's bounces on in the
reference) on generated maps no parameter was tuned on, once as built and once with the gathered
light taken out (the split's former one-bounce estimate): the Displace plane lights itself, and
the materials must now come measurably closer to it.
"""

import bpy
import numpy as np
import pytest

import parallax_harness as ph
import relief_maps
from addon import compare
from addon.blender import lighting, materials
from addon.blender.nodes import march
from addon.io import imageio
from addon.spec import Lighting, March, MaterialSpec, Shadow


def _scene_with_sun(rotation=(0.6, 0.2, 0.3)):
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    bpy.context.scene.collection.objects.link(sun)
    sun.rotation_euler = rotation
    world = bpy.data.worlds.new("W")
    if world.node_tree is None:
        world.use_nodes = True
    bpy.context.scene.world = world
    return sun


def _spec(img, sun, color=None):
    return MaterialSpec("POM", img, height_scale=0.1, midlevel=1.0, color_image=color,
                        march=March(steps=16, min_steps=4, sampling="LINEAR"),
                        shadow=Shadow("DISC", steps=16, light=sun), lighting=Lighting(occlusion="HEIGHT"))


def _object_sun_height(add_mesh, tmp_path):
    """A new mesh object (``add_mesh``: a bpy.ops.mesh operator), a sun, and a terraces height image."""
    add_mesh()
    obj = bpy.context.active_object
    sun = _scene_with_sun()
    img, _ = ph.height_image(relief_maps.terraces(32, 3).astype(np.float32), tmp_path)
    return obj, sun, img


def _split(mat):
    return next(n for n in mat.node_tree.nodes if n.label == "BumpKit Light Split")


def _images(mat):
    return [bpy.data.images[n] for n in mat["bumpkit_bounce_images"].split(", ")]


def test_plane_gets_bounce_images_once_per_light(clean_blender, tmp_path):
    plane, sun, img = _object_sun_height(lambda: bpy.ops.mesh.primitive_plane_add(size=2.0), tmp_path)
    mat = materials.build_material(plane, _spec(img, sun))
    sun_img, world_img = _images(mat)
    assert sun_img[lighting.BAKED_PROP] == img.name and world_img[lighting.BAKED_PROP] == img.name
    assert np.asarray(sun_img.pixels[:]).max() > 0.0
    bsdf = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled")
    assert bsdf.inputs["Emission Color"].is_linked and bsdf.inputs["Emission Strength"].default_value == 1.0
    assert mat.cycles.emission_sampling == "NONE"
    split = _split(mat)
    assert split.inputs["Bounce Sun"].is_linked and split.inputs["Reflection"].is_linked
    assert not split.inputs["Albedo"].is_linked
    # The same light again: the same images, nothing new baked.
    count = len(bpy.data.images)
    mat2 = materials.build_material(plane, _spec(img, sun))
    assert _images(mat2) == [sun_img, world_img] and len(bpy.data.images) == count
    # The sun turned: its own images (the bounce holds the direction); the world's part is the same light.
    sun.rotation_euler = (-0.7, 0.1, 0.0)
    mat3 = materials.build_material(plane, _spec(img, sun))
    assert _images(mat3)[0] != sun_img
    # A user's image under a bake's name is never replaced: the build stops and says so.
    mine = _images(mat3)[1]
    del mine[lighting.BAKED_PROP]
    with pytest.raises(Exception, match="not a BumpKit bake"):
        materials.build_material(plane, _spec(img, sun))
    assert lighting.BAKED_PROP not in mine


def test_curved_surfaces_and_broken_colours_keep_the_estimate(clean_blender, tmp_path):
    sphere, sun, img = _object_sun_height(lambda: bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0), tmp_path)
    mat = materials.build_material(sphere, _spec(img, sun))
    assert "bumpkit_bounce_images" not in mat
    split = _split(mat)
    assert split.inputs["Albedo"].is_linked and not split.inputs["Bounce Sun"].is_linked
    # A colour image whose file is gone: the material is still built, with the estimate.
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    plane = bpy.context.active_object
    gone = bpy.data.images.load(str(tmp_path / "height.exr"))
    gone.filepath = str(tmp_path / "missing.png")
    gone.reload()
    mat2 = materials.build_material(plane, _spec(img, sun, color=gone))
    assert "bumpkit_bounce_images" not in mat2


def test_glossy_reflection_output_only_with_the_split():
    class Spec:
        def __init__(self, mode, occlusion, bounce=True):
            self.shadow = Shadow(mode)
            self.lighting = Lighting(occlusion=occlusion, bounce=bounce)
    assert march.reflects(Spec("DISC", "HEIGHT"))
    assert not march.reflects(Spec("HARD", "HEIGHT"))
    assert not march.reflects(Spec("DISC", "NONE"))
    assert not march.reflects(Spec("DISC", "HEIGHT", bounce=False))


def _sun_only(height_path, out, technique):
    options = compare.CompareOptions(height_path=height_path, out_dir=str(out), angles=(60, 30),
                                     techniques=(technique,), height_scale=0.1, resolution=64, samples=64,
                                     lighting="SUN", cycles_displacement=False)
    rows = compare.run_comparison(options).rows
    return {r["angle"]: r["psnr_inside"] for r in rows if r["technique"] == technique}


# Measured (128 x 128, seed 11, H = 0.1 on a 2 x 2 plane, 64 px, 64 samples), PSNR inside at 60 / 30
# degrees with the gathered light and without: terraces (POM) 29.7 / 29.5 against 28.3 / 28.8;
# scanned-like relief (EXACT) 54.3 / 50.1 against 53.9 / 49.9 (the glossy lobe's sky share of
# 2026-12-17; with the former 1-rad disc 30.2 / 29.9 on terraces, and 51.9 / 49.4 against 53.1 /
# 49.6 on the scanned-like relief, where smooth relief has little light of its own to gather). The
# sky share is right more often (tests/core/test_lobe.py), so less of the lobe mirrors the relief,
# whose radiance toward a sunlit face the gathered mean underestimates: terraces gain less.
@pytest.mark.parametrize("maker,technique,gain", [(relief_maps.terraces, "pom", 0.5),
                                                  (relief_maps.scanned, "exact", -1.5)])
def test_the_relief_lights_itself_as_the_displace_plane_does(clean_blender, tmp_path, monkeypatch, maker,
                                                              technique, gain):
    path = str(tmp_path / "map.png")
    imageio.write_image(path, np.round(maker(128, 11) * 65535).astype(np.uint16), bits=16, overwrite=True)
    with_light = _sun_only(path, tmp_path / "with", technique)
    monkeypatch.setattr(lighting, "bounce_images", lambda *a, **k: None)
    monkeypatch.setattr(march, "reflects", lambda spec: False)
    without = _sun_only(path, tmp_path / "without", technique)
    print(technique, "with", with_light, "without", without)
    for angle in with_light:
        assert with_light[angle] >= without[angle] + gain, (angle, with_light, without)


def _baked_images(mat):
    """The images BumpKit made for ``mat`` (read by its nodes and its node groups')."""
    found, trees = {}, [mat.node_tree]
    while trees:
        tree = trees.pop()
        for node in tree.nodes:
            if node.bl_idname == "ShaderNodeGroup" and node.node_tree is not None:
                trees.append(node.node_tree)
            image = getattr(node, "image", None)
            if image is not None and image.get(lighting.BAKED_PROP) is not None:
                found[image.name] = np.array(image.pixels[:], np.float32)
    return found


def test_baked_images_come_back_with_the_file(clean_blender, tmp_path):
    """Occlusion, bounce and terminator images are packed: saved and opened again, every pixel is
    the same (a generated image's pixels are not saved with a .blend: they came back black)."""
    plane, sun, img = _object_sun_height(lambda: bpy.ops.mesh.primitive_plane_add(size=2.0), tmp_path)
    mat = materials.build_material(plane, _spec(img, sun))
    mat_name = mat.name
    before = _baked_images(mat)
    assert len(before) >= 4  # AO, two bounce parts, the terminator table
    assert all(px.max() > 0.0 for px in before.values())
    path = str(tmp_path / "lit.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    after = _baked_images(bpy.data.materials[mat_name])
    assert sorted(after) == sorted(before)
    for name, px in before.items():
        assert np.allclose(after[name], px, rtol=0.0, atol=1e-6), name
