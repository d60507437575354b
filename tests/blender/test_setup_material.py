# SPDX-License-Identifier: GPL-3.0-or-later
"""bumpkit.setup_material and addon/blender/materials.py: every technique, refusals, one H and m."""

import json
import math

import bpy
import numpy as np
import pytest

from specs import spec
import parallax_harness as ph
from addon.blender import materials, osl
from addon.core import heightmap
from addon.blender.nodes import parallax as px

H, M = 0.08, 0.7


def _height():
    yy, xx = np.mgrid[0:32, 0:32] / 32.0
    return (0.5 + 0.4 * np.sin(2 * np.pi * xx) * np.cos(2 * np.pi * yy * 2)).astype(np.float32)


def _plane_with_user_material():
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    obj = bpy.context.active_object
    user = bpy.data.materials.new("User Material")
    obj.data.materials.append(user)
    return obj, user


def _op(**kw):
    return bpy.ops.bumpkit.setup_material(**kw)


def test_operator_registered_and_undoable():
    cls = bpy.types.BUMPKIT_OT_setup_material
    assert cls.bl_idname == "bumpkit.setup_material"
    assert {"REGISTER", "UNDO"} <= set(cls.bl_options)


def test_every_technique_in_one_call(clean_blender, tmp_path):
    obj, user = _plane_with_user_material()
    img, _ = ph.height_image(_height(), tmp_path)
    user_nodes = len(user.node_tree.nodes)
    for i, tech in enumerate(materials.TECHNIQUES):
        before = set(bpy.data.materials)
        assert _op(height_image=img.name, technique=tech, height_scale=H, midlevel=M, steps=8,
                   min_steps=4, refine_steps=3) == {"FINISHED"}, tech
        new = set(bpy.data.materials) - before
        assert len(new) == 1, tech
        mat = new.pop()
        assert mat["bumpkit_technique"] == tech
        assert mat["bumpkit_height_scale"] == pytest.approx(H)
        assert mat["bumpkit_midlevel"] == pytest.approx(M)
        if tech == "DISPLACE_MODIFIER":
            copy = bpy.data.objects[mat["bumpkit_displace_object"]]
            assert copy.active_material == mat
        else:
            assert obj.active_material == mat
            idx = np.empty(len(obj.data.polygons), np.int32)
            obj.data.polygons.foreach_get("material_index", idx)
            assert np.all(idx == obj.active_material_index)
    # the user's material is still in slot 0, unchanged
    assert obj.data.materials[0] == user
    assert len(user.node_tree.nodes) == user_nodes
    assert len(obj.data.materials) == 1 + len(materials.TECHNIQUES) - 1  # the Displace one sits on the copy
    assert img.colorspace_settings.is_data


def test_refusals(clean_blender, tmp_path):
    img, _ = ph.height_image(_height(), tmp_path)
    # no active object
    bpy.context.view_layer.objects.active = None
    assert _op(height_image=img.name) == {"CANCELLED"}
    # not a mesh
    bpy.ops.object.camera_add()
    assert _op(height_image=img.name) == {"CANCELLED"}
    # a mesh without UVs
    mesh = bpy.data.meshes.new("no uv")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (1, 1, 0)], [], [(0, 1, 2)])
    obj = bpy.data.objects.new("no uv", mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    assert _op(height_image=img.name) == {"CANCELLED"}
    assert len(obj.data.materials) == 0
    # missing height image (name, file, nothing)
    plane, _ = _plane_with_user_material()
    n = len(bpy.data.materials)
    assert _op(height_image="nope") == {"CANCELLED"}
    assert _op(height_image=str(tmp_path / "missing.png")) == {"CANCELLED"}
    assert _op(height_image="") == {"CANCELLED"}
    assert _op(height_image=img.name, light="no such light", shadow="HARD") == {"CANCELLED"}
    assert _op(height_image=img.name, technique="BUMP", engine="OSL") == {"CANCELLED"}
    assert len(bpy.data.materials) == n and len(plane.data.materials) == 1


def test_height_from_file_path_and_light_object(clean_blender, tmp_path):
    _, path = ph.height_image(_height(), tmp_path, "fromfile.exr")
    for im in list(bpy.data.images):
        bpy.data.images.remove(im)
    bpy.ops.object.light_add(type="SUN", rotation=(0.5, 0.0, 0.0))
    sun = bpy.context.active_object
    obj, _ = _plane_with_user_material()
    assert _op(height_image=path, technique="POM", shadow="SOFT", light=sun.name) == {"FINISHED"}
    mat = obj.active_material
    node = materials.parallax_node(mat)
    d = np.array(node.inputs["Light Direction"].default_value)
    expect = np.array([0.0, -math.sin(0.5), math.cos(0.5)])
    assert np.allclose(d, expect, atol=1e-6)
    assert "shadow-soft" in node.node_tree.name
    assert bpy.data.images["fromfile.exr"].colorspace_settings.is_data
    # The material follows the light: a driver, not a captured direction.
    sun.rotation_euler = (1.0, 0.3, 0.0)
    bpy.context.view_layer.update()
    assert np.allclose(node.inputs["Light Direction"].default_value, sun.matrix_world.col[2][:3], atol=1e-6)


def test_operator_disc_shadows_and_occlusion_follow_the_sun(clean_blender, tmp_path):
    _, path = ph.height_image(_height(), tmp_path, "disc.exr")
    bpy.ops.object.light_add(type="SUN", rotation=(0.5, 0.0, 0.0))
    sun = bpy.context.active_object
    obj, _ = _plane_with_user_material()
    # No light named: the scene's sun is found and followed.
    assert _op(height_image=path, technique="POM", shadow="DISC", occlusion="HEIGHT") == {"FINISHED"}
    mat = obj.active_material
    node = materials.parallax_node(mat)
    assert mat["bumpkit_occlusion_image"] in bpy.data.images
    sun.data.angle = 0.3
    bpy.context.view_layer.update()
    assert node.inputs["Sun Angle"].default_value == pytest.approx(0.3, abs=1e-6)
    # The relief's own light: baked for the sun found (on by default), or left out when asked.
    assert len(mat["bumpkit_bounce_images"].split(", ")) == 2
    assert _op(height_image=path, technique="POM", shadow="DISC", occlusion="HEIGHT", relief_light=False) == {"FINISHED"}
    assert "bumpkit_bounce_images" not in obj.active_material
    assert "Reflection" not in materials.parallax_node(obj.active_material).outputs


def test_same_height_everywhere(clean_blender, tmp_path):
    """H and m reach every technique's own knob: group inputs, Bump Distance,
    the normal map's k = H / texel_size, the Displace modifier."""
    obj, _ = _plane_with_user_material()
    hgt = _height()
    img, _ = ph.height_image(hgt, tmp_path)
    mats = {t: materials.build_material(obj, spec(t, img, height_scale=H, midlevel=M, steps=8)) for t in materials.TECHNIQUES}
    for t in ("PARALLAX", "PARALLAX_LIMITED", "RELIEF", "POM", "PPDM"):
        node = materials.parallax_node(mats[t])
        assert node.inputs["Height Scale"].default_value == pytest.approx(H), t
        assert node.inputs["Midlevel"].default_value == pytest.approx(M), t
        # 2 x 2 plane with 0..1 UVs: 2 object units per UV unit
        assert tuple(node.inputs["UV Size"].default_value)[:2] == pytest.approx((2.0, 2.0)), t
    bump = next(n for n in mats["BUMP"].node_tree.nodes if n.bl_idname == "ShaderNodeBump")
    assert bump.inputs["Distance"].default_value == pytest.approx(H)
    k = mats["NORMAL_MAP"]["bumpkit_normal_strength"]
    assert k == pytest.approx(H / (2.0 / 32))
    nimg = bpy.data.images[mats["NORMAL_MAP"]["bumpkit_normal_image"]]
    baked = np.empty(32 * 32 * 4, np.float32)
    nimg.pixels.foreach_get(baked)
    baked = baked.reshape(32, 32, 4)[::-1, :, :3] * 2.0 - 1.0  # Blender rows are bottom-up
    ref = heightmap.normals_from_height(hgt, strength=k)
    assert np.max(np.abs(baked - ref)) < 1e-5
    copy = bpy.data.objects[mats["DISPLACE_MODIFIER"]["bumpkit_displace_object"]]
    disp = copy.modifiers["BumpKit Displace"]
    assert disp.strength == pytest.approx(H) and disp.mid_level == pytest.approx(M)
    assert disp.direction == "NORMAL" and disp.texture_coords == "UV"
    assert disp.texture.image == img and disp.texture.extension == "REPEAT"
    sub = copy.modifiers["BumpKit Subdivide"]
    assert sub.subdivision_type == "SIMPLE" and 2 ** sub.levels >= 32
    # the Displace copy leaves the object alone; DISPLACE_ADAPTIVE displaces the object itself (its
    # Subdivision Surface modifier, the way a Cycles user displaces), by its material, with H and m
    from addon.blender import adaptive
    assert copy.data != obj.data and [mod.name for mod in obj.modifiers] == [adaptive.ADAPTIVE_MODIFIER]
    node = next(n for n in mats["DISPLACE_ADAPTIVE"].node_tree.nodes if n.bl_idname == "ShaderNodeDisplacement")
    assert node.inputs["Scale"].default_value == pytest.approx(H)
    assert node.inputs["Midlevel"].default_value == pytest.approx(M)


def test_displace_modifier_technique_leaves_a_height_maps_alpha_out(clean_blender, tmp_path):
    """conventions.md: RGB(A) heights are the luminance of RGB, alpha never multiplied in; the
    modifier's image texture would fold alpha into its heights, so it gets the height alone."""
    from addon.core.texture import sample_bilinear
    from addon.io import imageio

    rng = np.random.default_rng(4)
    rgba = np.dstack([rng.random((16, 16, 3)), (rng.random((16, 16)) > 0.3).astype(float)])
    path = tmp_path / "rgba.png"
    imageio.write_image(path, rgba, bits=16, overwrite=True)
    img = bpy.data.images.load(str(path))
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    obj = bpy.context.active_object
    mat = materials.build_material(obj, spec("DISPLACE_MODIFIER", img, height_scale=H, midlevel=M))
    copy = bpy.data.objects[mat["bumpkit_displace_object"]]
    assert copy.modifiers["BumpKit Displace"].texture.image.name == f"{img.name} height"
    me = copy.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    co = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    s, t = co[:, 0] / 2 + 0.5, co[:, 1] / 2 + 0.5
    lum = imageio.read_height(path).astype(np.float64)
    np.testing.assert_allclose(co[:, 2], (sample_bilinear(lum, s, t) - M) * H, atol=2e-6)
    # An opaque height image is used as it is.
    plain, _ = ph.height_image(_height(), tmp_path)
    mat2 = materials.build_material(obj, spec("DISPLACE_MODIFIER", plain, height_scale=H, midlevel=M))
    assert bpy.data.objects[mat2["bumpkit_displace_object"]].modifiers["BumpKit Displace"].texture.image == plain


def test_displace_copy_shows_the_relief(clean_blender, tmp_path):
    """The evaluated copy's vertices sit at P + (h - m) H N (bilinear h at their UV)."""
    from addon.core.texture import sample_bilinear

    bpy.ops.mesh.primitive_plane_add(size=2.0)
    obj = bpy.context.active_object
    hgt = _height()
    img, _ = ph.height_image(hgt, tmp_path)
    copy = materials.add_displace_copy(obj, img, height_scale=H, midlevel=M, subdivisions=4)
    ev = copy.evaluated_get(bpy.context.evaluated_depsgraph_get())
    me = ev.to_mesh()
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    s, t = co[:, 0] / 2 + 0.5, co[:, 1] / 2 + 0.5
    expect = (sample_bilinear(hgt, s, t) - M) * H
    inner = (s > 0.05) & (s < 0.95) & (t > 0.05) & (t < 0.95)
    assert inner.sum() > 50
    assert np.max(np.abs(co[inner, 2] - expect[inner])) < 0.02 * H
    ev.to_mesh_clear()


def test_uv_size_and_subdivision_levels(clean_blender, tmp_path):
    bpy.ops.mesh.primitive_plane_add(size=3.0)
    obj = bpy.context.active_object
    obj.data.uv_layers[0].data.foreach_set("uv", (np.array([0, 0, 1, 0, 1, 1, 0, 1], np.float32) * 0.5))
    assert materials.uv_size(obj.data) == pytest.approx((6.0, 6.0))
    img = bpy.data.images.new("h", 64, 16)
    assert materials.subdivision_levels(obj.data, img) == 5  # 0.5 UV * 64 px = 32 texels
    bpy.ops.mesh.primitive_cylinder_add(vertices=16, radius=1.0, depth=2.0)
    cyl = bpy.context.active_object
    su, sv = materials.uv_size(cyl.data)
    assert su > 0 and sv > 0 and math.isfinite(su)


def test_engine_choice_osl_switches_scene(clean_blender, tmp_path):
    obj, _ = _plane_with_user_material()
    img, _ = ph.height_image(_height(), tmp_path)
    scene = bpy.context.scene
    assert _op(height_image=img.name, technique="RELIEF", engine="NODES") == {"FINISHED"}
    assert materials.parallax_node(obj.active_material).bl_idname == "ShaderNodeGroup"
    assert _op(height_image=img.name, technique="RELIEF", engine="OSL") == {"FINISHED"}
    assert materials.parallax_node(obj.active_material).bl_idname == "ShaderNodeScript"
    assert scene.render.engine == "CYCLES" and scene.cycles.shading_system
    # AUTO follows the scene: OSL now
    assert _op(height_image=img.name, technique="POM", engine="AUTO") == {"FINISHED"}
    assert materials.parallax_node(obj.active_material).bl_idname == "ShaderNodeScript"


def test_bad_arguments_raise_clear_errors(clean_blender, tmp_path):
    from addon.core.errors import BumpKitError, MeshError

    obj, _ = _plane_with_user_material()
    img, _ = ph.height_image(_height(), tmp_path)
    with pytest.raises(BumpKitError, match="unknown technique"):
        materials.build_material(obj, spec("CONE_STEP", img))
    with pytest.raises(BumpKitError, match="no height image"):
        materials.build_material(obj, spec("POM", None))
    with pytest.raises(BumpKitError, match="steps"):
        materials.build_material(obj, spec("POM", img, steps=0))
    cam = bpy.data.objects.new("c", bpy.data.cameras.new("c"))
    with pytest.raises(MeshError):
        materials.build_material(cam, spec("POM", img))
    # a refusal in the middle of the build leaves no half-built material
    n = len(bpy.data.materials)
    with pytest.raises(MeshError, match="bumpkit_tangent"):
        materials.build_material(obj, spec("POM", img, tangent_source="ATTRIBUTE"))
    assert len(bpy.data.materials) == n
    assert len(obj.data.materials) == 1


# -- integration: CONE, PPDM in OSL, long names, float precision --------------

def _group_node(mat, prefix):
    for node in mat.node_tree.nodes:
        if node.bl_idname == "ShaderNodeGroup" and node.node_tree and node.node_tree.name.startswith(prefix):
            return node
    raise AssertionError(f"no {prefix!r} group node in {mat.name!r}")


def test_cone_material(clean_blender, tmp_path):
    from addon.core.errors import BumpKitError

    obj, user = _plane_with_user_material()
    img, _ = ph.height_image(_height(), tmp_path)
    before = set(bpy.data.images)
    mat = materials.build_material(obj, spec("CONE", img, height_scale=H, midlevel=M, steps=12))
    node = _group_node(mat, "BumpKit CONE v1")
    assert node.node_tree["bumpkit_technique"] == "CONE"
    assert node.inputs["Height Scale"].default_value == pytest.approx(H)
    assert node.inputs["Midlevel"].default_value == pytest.approx(M)
    assert node.inputs["Steps"].default_value == 12
    # UV Size is the plane's (size 2, UVs 0..1): 2 object units per UV unit.
    assert tuple(node.inputs["UV Size"].default_value)[:2] == pytest.approx((2.0, 2.0))
    baked = {im for im in set(bpy.data.images) - before if im.name != materials.GRID_NAME}
    cone = bpy.data.images[mat["bumpkit_cone_map"]]
    assert cone in baked and len(baked) == 1  # the cone map, baked because it was missing
    # The shifted UV drives the colour texture.
    # (an exact bilinear group, as Eevee's mipmapped Linear read speckles at marched UVs)
    tex = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeTexImage"
               or (n.bl_idname == "ShaderNodeGroup" and n.node_tree.name.startswith("BumpKit Bilinear")))
    uv_in = tex.inputs.get("Vector") or tex.inputs.get("UV")
    assert uv_in.links[0].from_node == node
    # A second build reuses the group and the cone map.
    mat2 = materials.build_material(obj, spec("CONE", img, height_scale=H, midlevel=M, steps=12))
    assert _group_node(mat2, "BumpKit CONE v1").node_tree == node.node_tree
    assert {im for im in set(bpy.data.images) - before if im.name != materials.GRID_NAME} == baked
    assert obj.data.materials[0] == user
    # No self-shadowing: refused, nothing half-built left.
    n = len(bpy.data.materials)
    with pytest.raises(BumpKitError, match="no self-shadowing"):
        materials.build_material(obj, spec("CONE", img, shadow="HARD"))
    assert len(bpy.data.materials) == n
    # OSL: the script node on the same cone map (Cycles' output; Eevee's keeps the group).
    mat3 = materials.build_material(obj, spec("CONE", img, height_scale=H, midlevel=M, steps=12, use_osl=True))
    script = materials.parallax_node(mat3, "CYCLES")
    assert script.bl_idname == "ShaderNodeScript" and script.inputs["Steps"].default_value == 12
    assert mat3["bumpkit_cone_map"] == cone.name and mat3["bumpkit_engine"] == "OSL"
    assert materials.parallax_node(mat3, "EEVEE").node_tree == node.node_tree
    bpy.context.view_layer.objects.active = obj
    assert _op(height_image=img.name, technique="CONE", height_scale=H, midlevel=M, steps=8) == {"FINISHED"}
    assert obj.active_material["bumpkit_technique"] == "CONE"
    assert _op(height_image=img.name, technique="CONE", engine="OSL", steps=8) == {"FINISHED"}
    assert obj.active_material["bumpkit_engine"] == "OSL" and bpy.context.scene.cycles.shading_system


@pytest.mark.parametrize("tangents", ["ATTRIBUTE", "MIKKTSPACE"])
def test_ppdm_osl_material_renders_like_the_nodes(clean_blender, tmp_path, tangents):
    """PPDM with use_osl: the Script node's UVs in Cycles equal the node group's, and the reference's."""
    from addon.io import distance_maps
    from addon.core.sphere_trace import sphere_trace
    from addon.blender.images import image_to_array

    hr = 0.15
    sc = ph.build_plane_scene(elevation_deg=45, resolution=(32, 32))
    img, _ = ph.height_image(_height(), tmp_path)
    kw = dict(height_scale=hr, midlevel=1.0, steps=16, refine_steps=6, tangent_source=tangents)
    mat_osl = materials.build_material(sc.plane, spec("PPDM", img, use_osl=True, **kw))
    node = materials.parallax_node(mat_osl)
    assert node.bl_idname == "ShaderNodeScript"
    mat_nodes = materials.build_material(sc.plane, spec("PPDM", img, **kw))
    assert mat_nodes["bumpkit_atlas"] == mat_osl["bumpkit_atlas"]  # one bake serves both
    r_osl = ph.render_emission(sc, mat_osl, node.outputs["UV"], "CYCLES", tmp_path / "osl.exr",
                               shading_system=True)
    r_nodes = ph.render_emission(sc, mat_nodes, _group_node(mat_nodes, "BumpKit PPDM v1").outputs["UV"],
                                 "CYCLES", tmp_path / "nodes.exr")
    atlas = bpy.data.images[mat_osl["bumpkit_atlas"]]
    layout = distance_maps.image_layout(atlas)
    uv0, v, hit, _ = sc.rays()
    idx = hit.ravel()
    uv = np.full(uv0.shape, np.nan)
    uv.reshape(-1, 2)[idx] = sphere_trace(image_to_array(atlas)[:, :, 0], layout, hr, 1.0,
                                          uv0.reshape(-1, 2)[idx], v.reshape(-1, 3)[idx], 16,
                                          height=_height(), refine_steps=6)[0]
    valid = ~ph.discontinuity_mask(uv, uv0, hit) & hit
    ref = ph.Reference(uv, np.zeros(hit.shape), np.ones(hit.shape), uv0, hit, valid)
    for r in (r_osl, r_nodes):
        stats = ph.compare_uv(r, ref)
        print({k: v for k, v in stats.items() if k != "error"})
        # this field's steep slopes put a fifth of the pixels on depth discontinuities
        assert stats["valid"] > 0.7 * stats["pixels"]
        assert stats["median"] < 2e-4 and stats["max"] < 2e-3, stats
    both = valid & (r_osl[..., 3] > 0.99) & (r_nodes[..., 3] > 0.99)
    diff = np.abs(r_osl[..., :2] - r_nodes[..., :2])[both]
    print("osl - nodes", np.median(diff), diff.max(), both.sum(), hit.sum())
    assert both.sum() > 0.7 * hit.sum() and np.median(diff) < 2e-4 and diff.max() < 2e-3
    assert np.nanmax(np.abs(ref.uv - ref.uv0)) > 0.03  # a real shift


def test_long_image_names_reuse_groups(clean_blender, tmp_path):
    """Blender 4.x keeps 63 bytes of a name: long group names are fitted, and found again on rebuild."""
    from addon.blender.nodes import common

    obj, _ = _plane_with_user_material()
    img, _ = ph.height_image(_height(), tmp_path, name="a_rather_long_height_map_name_for_a_brick_wall_v2.exr")
    assert len(f"BumpKit POM v1 exact [{img.name}]".encode()) > common.MAX_NAME_BYTES
    for tech, kw in (("POM", {}), ("RELIEF", dict(loop="UNROLLED", shadow="SOFT", wrap="CLAMP")), ("CONE", {})):
        first = materials.build_material(obj, spec(tech, img, steps=8, **kw))
        n_groups = len(bpy.data.node_groups)
        second = materials.build_material(obj, spec(tech, img, steps=8, **kw))
        g1 = materials.parallax_node(first).node_tree
        assert materials.parallax_node(second).node_tree == g1, tech
        assert len(bpy.data.node_groups) == n_groups, tech  # nothing rebuilt under a new name
        for g in bpy.data.node_groups:
            assert len(g.name.encode()) <= common.MAX_NAME_BYTES, g.name
    assert common.fit_name("x" * 80) != common.fit_name("x" * 79 + "y")
    assert common.fit_name("\u00e9" * 40).encode()  # cut on a character boundary
    assert len(common.fit_name("\u00e9" * 40).encode()) <= common.MAX_NAME_BYTES


def test_float_height_images_sampled_in_full_precision(clean_blender, tmp_path):
    obj, _ = _plane_with_user_material()
    img, _ = ph.height_image(_height(), tmp_path)
    img.use_half_precision = True  # Blender's default for float images
    pixels = np.array(img.pixels[:])
    materials.build_material(obj, spec("POM", img, steps=8))
    assert img.is_float and img.use_half_precision is False
    assert np.array_equal(np.array(img.pixels[:]), pixels)  # the data itself is untouched
    assert not img.is_dirty


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_cone_one_click_renders_the_reference(clean_blender, tmp_path, engine):
    """bumpkit.setup_material CONE (MikkTSpace frame, UV Size measured) lands where core.sphere_trace.cone_step does."""
    from addon.io import distance_maps
    from addon.core import distance as dist
    from addon.core.sphere_trace import cone_step
    from addon.blender.images import image_to_array

    hr = 0.15
    sc = ph.build_plane_scene(elevation_deg=45, resolution=(32, 32))
    img, _ = ph.height_image(_height(), tmp_path)
    bpy.context.view_layer.objects.active = sc.plane
    sc.plane.select_set(True)
    assert _op(height_image=img.name, technique="CONE", height_scale=hr, midlevel=1.0, steps=16) == {"FINISHED"}
    mat = sc.plane.active_material
    cone = bpy.data.images[mat["bumpkit_cone_map"]]
    assert cone.use_half_precision is False and img.use_half_precision is False
    layout = json.loads(cone[distance_maps.CONE_PROP])
    tiles = dist.unpack_atlas(image_to_array(cone)[:, :, 0], layout)
    uv0, v, hit, _ = sc.rays()
    idx = hit.ravel()
    uv = np.full(uv0.shape, np.nan)
    uv.reshape(-1, 2)[idx] = cone_step(tiles[0], tiles[1], hr, 1.0, uv0.reshape(-1, 2)[idx], v.reshape(-1, 3)[idx],
                                       steps=16)[0]
    valid = ~ph.discontinuity_mask(uv, uv0, hit) & hit
    ref = ph.Reference(uv, np.zeros(hit.shape), np.ones(hit.shape), uv0, hit, valid)
    eng = "CYCLES" if engine == "CYCLES" else ph.eevee_engine()
    r = ph.render_emission(sc, mat, materials.parallax_node(mat).outputs["UV"], eng, tmp_path / "cone.exr")
    stats = ph.compare_uv(r, ref)
    print(engine, {k: v for k, v in stats.items() if k != "error"})
    assert stats["valid"] > 0.7 * stats["pixels"]
    tol = 2e-4 if engine == "CYCLES" else 5e-4
    assert stats["median"] < tol and stats["p99"] < 10 * tol, stats
    assert np.nanmax(np.abs(ref.uv - ref.uv0)) > 0.03


def test_one_height_sampler_for_every_group(clean_blender, tmp_path):
    """parallax.ensure_height_group is sampling.py's bilinear group (one implementation)."""
    from addon.blender.nodes import sampling

    img, _ = ph.height_image(_height(), tmp_path)
    for wrap in ("REPEAT", "CLAMP"):
        for exact, mode in ((True, "EXACT"), (False, "LINEAR")):
            g = px.ensure_height_group(img, wrap, exact)
            assert g == sampling.ensure_bilinear_group(img, wrap=wrap, mode=mode)
            assert sorted((s.in_out, s.name) for s in g.interface.items_tree) == [("INPUT", "UV"), ("OUTPUT", "Height")]
    groups = {g.name for g in bpy.data.node_groups}
    materials.build_material(bpy.data.objects.new("o", _plane_mesh()), spec("RELIEF", img, steps=4, sampling="EXACT"))
    used = [g.name for g in bpy.data.node_groups if g.name.startswith("BumpKit Bilinear v1")]
    assert used and not any(g.startswith("BumpKit Height v") for g in {g.name for g in bpy.data.node_groups})
    assert {sampling.group_name(img)} <= groups


def _plane_mesh():
    mesh = bpy.data.meshes.new("plane")
    mesh.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [(0, 1, 2, 3)])
    mesh.uv_layers.new(name="UVMap").data.foreach_set("uv", np.array([0, 0, 1, 0, 1, 1, 0, 1], np.float32))
    return mesh


def test_operator_auto_uses_osl_for_ppdm_in_an_osl_scene(clean_blender, tmp_path):
    obj, _ = _plane_with_user_material()
    img, _ = ph.height_image(_height(), tmp_path)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.shading_system = True
    assert _op(height_image=img.name, technique="PPDM", engine="AUTO", steps=8) == {"FINISHED"}
    assert materials.parallax_node(obj.active_material).bl_idname == "ShaderNodeScript"
    # CONE has its OSL shader too: AUTO takes it in this scene; Eevee's output keeps the group
    assert _op(height_image=img.name, technique="CONE", engine="AUTO", steps=8) == {"FINISHED"}
    node = materials.parallax_node(obj.active_material, "CYCLES")
    assert node.bl_idname == "ShaderNodeScript" and node.script.name.startswith(osl.CONE_SHADER)
    assert materials.parallax_node(obj.active_material, "EEVEE").bl_idname == "ShaderNodeGroup"
    # A normal map has no place in the shader: the operator refuses OSL for it, as for every technique
    assert _op(height_image=img.name, technique="NORMAL_MAP", engine="OSL") == {"CANCELLED"}


# -- every technique refuses what the command line refuses ------------------------

@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_heights_refused_by_every_technique(clean_blender, tmp_path, bad):
    """A float height map with a NaN or infinite texel: refused by every technique, nothing built."""
    from addon.core.errors import BumpKitError

    obj, user = _plane_with_user_material()
    hgt = _height()
    hgt[5, 7] = bad
    img, _ = ph.height_image(hgt, tmp_path)
    n_mats, n_objs = len(bpy.data.materials), len(bpy.data.objects)
    for tech in materials.TECHNIQUES:
        with pytest.raises(BumpKitError, match="not finite"):
            materials.build_material(obj, spec(tech, img, steps=8))
    assert len(bpy.data.materials) == n_mats and len(bpy.data.objects) == n_objs
    assert list(obj.data.materials) == [user]
    bpy.context.view_layer.objects.active = obj
    assert _op(height_image=img.name, technique="POM", steps=8) == {"CANCELLED"}


def test_operator_refuses_bad_light_and_infinite_numbers(clean_blender, tmp_path):
    obj, _ = _plane_with_user_material()
    img, _ = ph.height_image(_height(), tmp_path)
    bpy.context.view_layer.objects.active = obj
    n = len(bpy.data.materials)
    assert _op(height_image=img.name, technique="POM", steps=8, shadow="HARD",
               light_direction=(0.0, 0.0, 0.0)) == {"CANCELLED"}
    assert len(bpy.data.materials) == n
    # (an operator's float property cannot hold infinity: Blender stores FLT_MAX; the spec refuses
    # infinite numbers, tests/core/test_techniques.py)
    from addon.core.errors import BumpKitError
    with pytest.raises(BumpKitError, match="height scale"):
        materials.build_material(obj, spec("POM", img, height_scale=float("inf")))
    # a shadow setting on a technique without shadows is not passed on (the dialog hides it)
    assert _op(height_image=img.name, technique="FLAT", shadow="HARD") == {"FINISHED"}
    # the bake refuses an infinite strength as bake-normal does (shared by the operator and the job)
    from addon.io.bake import resolve_strength
    with pytest.raises(BumpKitError, match="strength"):
        resolve_strength(float("inf"))
