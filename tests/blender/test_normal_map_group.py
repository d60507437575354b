# SPDX-License-Identifier: GPL-3.0-or-later
"""Renders of the BumpKit normal-map groups (tiny emission renders, Cycles and Eevee).

Each test renders the quantity of interest as emission into a 32-bit EXR and
compares pixels with an independent reference: the stored attribute numbers,
Blender's own Normal Map node, or the analytic normal of the mapped surface.
"""

import math
import os

import bpy
import numpy as np
import pytest

from addon.blender import mesh as mesh_glue
from addon.blender.nodes.normal_map import TANGENT_GROUP, TEXTURE_GROUP, ensure_normal_map_group

from blender_scenes import bumpy_grid, ortho_scene, render_bottom_up

RES = 32


def _eevee():
    ids = [i.identifier for i in bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items]
    return "BLENDER_EEVEE_NEXT" if "BLENDER_EEVEE_NEXT" in ids else "BLENDER_EEVEE"


ENGINES = ["CYCLES", _eevee()]


def _scene(engine):
    scene = ortho_scene(RES, 2.4, (0.0, 0.0, 6.0))
    r = scene.render
    r.engine = engine
    if engine == "CYCLES":
        scene.cycles.device = "CPU"
        scene.cycles.samples = 1
        scene.cycles.use_denoising = False
        scene.cycles.filter_width = 0.01
    else:
        scene.eevee.taa_render_samples = 1
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_depth = "32"
    return scene


def _render(path):
    """Render the scene; returns RGBA (RES, RES, 4) float (rows bottom-up, as Blender stores)."""
    return render_bottom_up(path)


def _emission_material(name, build):
    """Material whose emission colour is ``build(tree) * scale + offset`` (a vector socket)."""
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender < 5.0 creates materials without nodes
        mat.use_nodes = True
    tree = mat.node_tree
    tree.nodes.clear()
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    emit = tree.nodes.new("ShaderNodeEmission")
    vec, scale, offset = build(tree)
    enc = tree.nodes.new("ShaderNodeVectorMath")
    enc.operation = "MULTIPLY_ADD"
    tree.links.new(vec, enc.inputs[0])
    enc.inputs[1].default_value = (scale,) * 3
    enc.inputs[2].default_value = (offset,) * 3
    tree.links.new(enc.outputs[0], emit.inputs["Color"])
    tree.links.new(emit.outputs[0], out.inputs["Surface"])
    return mat


def _normal_image(name, normals):
    """Float Non-Color image of unit normals (H, W, 3), encoded (n + 1) / 2, rows bottom-up."""
    h, w, _ = normals.shape
    img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True)
    img.colorspace_settings.name = "Non-Color"
    rgba = np.concatenate([(normals + 1) / 2, np.ones((h, w, 1))], axis=2).astype(np.float32)
    img.pixels.foreach_set(rgba.ravel())
    img.pack()
    return img


def _image_node(tree, img):
    node = tree.nodes.new("ShaderNodeTexImage")
    node.image = img
    node.interpolation = "Closest"
    return node


def _group_node(tree, space, color, hybrid=0.0):
    node = tree.nodes.new("ShaderNodeGroup")
    node.node_tree = ensure_normal_map_group(space)
    if isinstance(color, bpy.types.NodeSocket):
        tree.links.new(color, node.inputs["Color"])
    else:
        node.inputs["Color"].default_value = color
    node.inputs["Hybrid Blue"].default_value = hybrid
    return node


def _opaque(img):
    return img[..., 3] > 0.999


def _assign(obj, mat):
    obj.data.materials.clear()
    obj.data.materials.append(mat)


def _wavy_grid():
    """Grid with bumps (smooth normals vary) and a swirled UV map (tangents vary)."""
    obj = bumpy_grid(9, 0.15, 2.5, 2.0)
    me = obj.data
    uv = np.empty(len(me.loops) * 2, np.float32)
    me.uv_layers[0].uv.foreach_get("vector", uv)
    uv = uv.reshape(-1, 2) - 0.5
    a = 0.8 * (0.6 - np.hypot(uv[:, 0], uv[:, 1]))
    uv = np.c_[np.cos(a) * uv[:, 0] - np.sin(a) * uv[:, 1], np.sin(a) * uv[:, 0] + np.cos(a) * uv[:, 1]] + 0.5
    me.uv_layers[0].uv.foreach_set("vector", uv.ravel())
    bpy.ops.object.shade_smooth()
    me.update()
    return obj


def test_group_interfaces(clean_blender):
    from addon.blender.nodes.common import group_sockets

    for space, name in (("TANGENT", TANGENT_GROUP), ("TEXTURE", TEXTURE_GROUP)):
        group = ensure_normal_map_group(space)
        assert group.name == name
        assert group_sockets(group) == (["Color", "Strength", "Hybrid Blue", "Baked Size", "Alpha"], ["Normal", "Height"])
        assert ensure_normal_map_group(space) is group  # reused, not duplicated
    with pytest.raises(ValueError):
        ensure_normal_map_group("WORLD")


@pytest.mark.parametrize("engine", ENGINES)
def test_attribute_node_is_object_space_and_group_goes_to_world(clean_blender, tmp_path, engine):
    _scene(engine)
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    obj = bpy.context.object
    obj.data.transform(np.diag([1.5, 1.0, 1.0, 1.0]).tolist())  # S = (3, 0, 0), T = (0, 2, 0)
    assert bpy.ops.bumpkit.compute_tangents(method="LENGYEL", space="TEXTURE") == {"FINISHED"}
    rot = (math.radians(25), math.radians(-15), math.radians(40))
    obj.rotation_euler = rot
    obj.scale = (0.5, 0.9, 1.3)
    obj.location = (0.1, -0.05, 0.2)
    bpy.context.view_layer.update()

    def attr(tree):
        node = tree.nodes.new("ShaderNodeAttribute")
        node.attribute_name = mesh_glue.TANGENT_ATTR
        return node.outputs["Vector"], 0.1, 0.5

    _assign(obj, _emission_material("attr", attr))
    img = _render(tmp_path / "attr.exr")
    mask = _opaque(img)
    assert mask.sum() > 100
    got = (img[mask][:, :3] - 0.5) / 0.1
    # the stored object-space numbers, untouched by rotation, scale and location
    np.testing.assert_allclose(got, np.tile([3.0, 0.0, 0.0], (mask.sum(), 1)), atol=0.02)

    # The group with a constant map colour: the normal of z = -0.75 x in object space,
    # seen through the non-uniform object scale (inverse transpose) and rotation.
    n_ts = np.array([0.6, 0.0, 0.8])
    bpy.ops.object.select_all(action="SELECT")
    assert bpy.ops.bumpkit.compute_tangents(method="LENGYEL", space="TANGENT") == {"FINISHED"}

    def group(tree):
        node = _group_node(tree, "TANGENT", (*((n_ts + 1) / 2), 1.0))
        return node.outputs["Normal"], 0.5, 0.5

    _assign(obj, _emission_material("grp", group))
    img = _render(tmp_path / "grp.exr")
    mask = _opaque(img)
    got = img[mask][:, :3] * 2 - 1
    M = np.array(obj.matrix_world.to_3x3())
    want = np.linalg.inv(M).T @ n_ts
    want /= np.linalg.norm(want)
    err = np.degrees(np.arccos(np.clip(got @ want / np.linalg.norm(got, axis=1), -1, 1)))
    assert np.median(err) < 0.3 and err.max() < 1.0, (np.median(err), err.max())


@pytest.mark.parametrize("engine", ENGINES)
def test_matches_blenders_normal_map_node_with_mikktspace(clean_blender, tmp_path, engine):
    _scene(engine)
    obj = _wavy_grid()
    assert bpy.ops.bumpkit.compute_tangents(method="MIKKTSPACE", space="TANGENT") == {"FINISHED"}
    yy, xx = np.mgrid[0:16, 0:16] / 16.0
    n = np.stack([0.5 * np.sin(2 * np.pi * xx), 0.4 * np.cos(2 * np.pi * yy), np.ones_like(xx)], axis=2)
    n /= np.linalg.norm(n, axis=2)[..., None]
    img_map = _normal_image("nmap", n)

    def blender(tree):
        tex = _image_node(tree, img_map)
        nm = tree.nodes.new("ShaderNodeNormalMap")
        nm.space = "TANGENT"
        nm.uv_map = "UVMap"
        tree.links.new(tex.outputs["Color"], nm.inputs["Color"])
        return nm.outputs["Normal"], 0.5, 0.5

    def ours(tree):
        tex = _image_node(tree, img_map)
        return _group_node(tree, "TANGENT", tex.outputs["Color"]).outputs["Normal"], 0.5, 0.5

    _assign(obj, _emission_material("blender", blender))
    ref = _render(tmp_path / "blender.exr")
    _assign(obj, _emission_material("ours", ours))
    got = _render(tmp_path / "ours.exr")
    mask = _opaque(ref) & _opaque(got)
    assert mask.sum() > 0.6 * RES * RES
    a = ref[mask][:, :3] * 2 - 1
    b = got[mask][:, :3] * 2 - 1
    err = np.degrees(np.arccos(np.clip(np.sum(a * b, 1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1), -1, 1)))
    # the map really tilts the normals (else the comparison proves nothing)
    tilt = np.degrees(np.arccos(np.clip(b[:, 2] / np.linalg.norm(b, axis=1), -1, 1)))
    assert np.percentile(tilt, 90) > 15
    assert np.median(err) < 0.2 and np.percentile(err, 99) < 1.0, (np.median(err), np.percentile(err, 99), err.max())


@pytest.mark.parametrize("engine", ENGINES)
def test_mirrored_island_lights_both_halves(clean_blender, tmp_path, engine):
    """Plane x in [-1, 1] with s = |x| (continuous UVs across a mirror seam at x = 0).

    A map tilting the normal toward +s must tilt it toward -x on the left half
    and toward +x on the right half, in Blender's node and in ours.
    """
    _scene(engine)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=4, y_subdivisions=3, size=2.0)
    obj = bpy.context.object
    me = obj.data
    cv = np.empty(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", cv)
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)[cv]
    me.uv_layers[0].uv.foreach_set("vector", np.c_[np.abs(co[:, 0]), (co[:, 1] + 1) / 2].ravel())
    me.update()
    n_ts = np.array([0.6, 0.0, 0.8])
    color = (*((n_ts + 1) / 2), 1.0)
    cols = (np.arange(RES) + 0.5) / RES * 2.4 - 1.2  # pixel centres in x
    results = {}
    for method in ("MIKKTSPACE", "LENGYEL"):
        assert bpy.ops.bumpkit.compute_tangents(method=method, space="TANGENT") == {"FINISHED"}

        def ours(tree):
            return _group_node(tree, "TANGENT", color).outputs["Normal"], 0.5, 0.5

        _assign(obj, _emission_material("ours", ours))
        results[method] = _render(tmp_path / f"{method}.exr")

    def blender(tree):
        nm = tree.nodes.new("ShaderNodeNormalMap")
        nm.uv_map = "UVMap"
        nm.inputs["Color"].default_value = color
        return nm.outputs["Normal"], 0.5, 0.5

    _assign(obj, _emission_material("blender", blender))
    results["blender"] = _render(tmp_path / "blender.exr")
    for name, img in results.items():
        mask = _opaque(img)
        for side, sel, want in (("left", cols < -0.1, [-0.6, 0, 0.8]), ("right", cols > 0.1, [0.6, 0, 0.8])):
            m = mask & sel[None, :]
            assert m.sum() > 50
            got = img[m][:, :3] * 2 - 1
            np.testing.assert_allclose(got, np.tile(want, (m.sum(), 1)), atol=0.02, err_msg=f"{name} {side}")


@pytest.mark.parametrize("engine", ENGINES)
def test_texture_space_group_gives_the_height_field_normal(clean_blender, tmp_path, engine):
    """S = (2, 0, 0), T = (0, 1, 0) (anisotropic UV scale) and a mirrored variant.

    A map normal n = (-z_s, -z_t, 1) / |.| describes the surface P + z(s, t) N;
    its normal is (S + z_s N) x (T + z_t N), computed here with numpy.
    """
    _scene(engine)
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    obj = bpy.context.object
    me = obj.data
    uv = np.empty(len(me.loops) * 2, np.float32)
    me.uv_layers[0].uv.foreach_get("vector", uv)
    uv = uv.reshape(-1, 2)
    z_s, z_t = -0.5, 0.3
    n_ts = np.array([-z_s, -z_t, 1.0])
    n_ts /= np.linalg.norm(n_ts)
    for flip in (1.0, -1.0):
        # s spans [0, 1] over x in [-1, 1]: S = (2, 0, 0); t over y twice: T = (0, 1, 0); flip mirrors s
        me.uv_layers[0].uv.foreach_set("vector", np.c_[0.5 + flip * (uv[:, 0] - 0.5), 2 * uv[:, 1]].ravel())
        me.update()
        assert bpy.ops.bumpkit.compute_tangents(method="LENGYEL", space="TEXTURE") == {"FINISHED"}
        S, T, N = np.array([2.0 * flip, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])
        want = np.cross(S + z_s * N, T + z_t * N)
        want *= np.sign(np.dot(np.cross(S, T), N))  # outward
        want /= np.linalg.norm(want)

        def ours(tree):
            node = _group_node(tree, "TEXTURE", (*((n_ts + 1) / 2), 1.0))
            return node.outputs["Normal"], 0.5, 0.5

        _assign(obj, _emission_material("tex", ours))
        img = _render(tmp_path / f"tex{flip:+.0f}.exr")
        mask = _opaque(img)
        assert mask.sum() > 100
        np.testing.assert_allclose(img[mask][:, :3] * 2 - 1, np.tile(want, (mask.sum(), 1)), atol=0.01)

    # blue hybrid: R, G carry n_x, n_y; B is height (0.25 here), n_z rebuilt
    def hybrid(tree):
        node = _group_node(tree, "TEXTURE", ((0.6 + 1) / 2, 0.5, 0.25, 1.0), hybrid=1.0)
        comb = tree.nodes.new("ShaderNodeCombineXYZ")
        sep = tree.nodes.new("ShaderNodeSeparateXYZ")
        tree.links.new(node.outputs["Normal"], sep.inputs[0])
        tree.links.new(sep.outputs[0], comb.inputs[0])
        tree.links.new(sep.outputs[2], comb.inputs[1])
        tree.links.new(node.outputs["Height"], comb.inputs[2])
        return comb.outputs[0], 0.5, 0.5

    me.uv_layers[0].uv.foreach_set("vector", uv.ravel())  # S = T = 2 units per UV unit again
    me.update()
    assert bpy.ops.bumpkit.compute_tangents(method="LENGYEL", space="TEXTURE") == {"FINISHED"}
    _assign(obj, _emission_material("hyb", hybrid))
    img = _render(tmp_path / "hybrid.exr")
    mask = _opaque(img)
    got = img[mask][:, :3] * 2 - 1
    # texture space with |S| = |T| = 2: slope halves, n ~ (0.6 / 2, 0, 0.8) before normalising
    n = np.array([0.3, 0.0, 0.8]) / np.linalg.norm([0.3, 0.0, 0.8])
    np.testing.assert_allclose(got, np.tile([n[0], n[2], 0.25], (mask.sum(), 1)), atol=0.01)


def _assert_same_render(obj, blender, ours, folder, tag, coverage):
    """Render ``obj`` with Blender's node chain and with ours: the same normals (0.01) where both cover."""
    imgs = []
    for f in (blender, ours):
        _assign(obj, _emission_material(f.__name__, f))
        imgs.append(_render(folder / f"{f.__name__}{tag}.exr"))
    mask = _opaque(imgs[0]) & _opaque(imgs[1])
    assert mask.sum() > coverage * RES * RES
    np.testing.assert_allclose(imgs[1][mask][:, :3], imgs[0][mask][:, :3], atol=0.01)


def test_strength_matches_blenders_normal_map_node(clean_blender, tmp_path):
    """Strength 0.5 and 2 (Cycles): the same mix rule as Blender's node."""
    _scene("CYCLES")
    obj = _wavy_grid()
    assert bpy.ops.bumpkit.compute_tangents(method="MIKKTSPACE", space="TANGENT") == {"FINISHED"}
    color = (0.8, 0.35, 0.85, 1.0)
    for strength in (0.5, 2.0):
        def blender(tree):
            nm = tree.nodes.new("ShaderNodeNormalMap")
            nm.uv_map = "UVMap"
            nm.inputs["Color"].default_value = color
            nm.inputs["Strength"].default_value = strength
            return nm.outputs["Normal"], 0.5, 0.5

        def ours(tree):
            node = _group_node(tree, "TANGENT", color)
            node.inputs["Strength"].default_value = strength
            return node.outputs["Normal"], 0.5, 0.5

        _assert_same_render(obj, blender, ours, tmp_path, f"{strength}", 0.6)


@pytest.mark.parametrize(
    "scale, rotation",
    [((-1.0, 0.8, 1.2), (0.3, -0.2, 0.5)), ((0.6, 1.4, 1.0), (0.3, -0.2, 0.5)), ((1.0, 1.0, 1.0), (math.pi, 0.2, 0.0))],
    ids=["negative-scale", "non-uniform-scale", "back-faces"],
)
def test_object_scale_and_back_faces_match_blender(clean_blender, tmp_path, scale, rotation):
    """Mirrored, non-uniformly scaled, and seen from behind (Cycles), tilted map."""
    _scene("CYCLES")
    obj = _wavy_grid()
    obj.scale = scale
    obj.rotation_euler = rotation
    bpy.context.view_layer.update()
    assert bpy.ops.bumpkit.compute_tangents(method="MIKKTSPACE", space="TANGENT") == {"FINISHED"}
    color = (0.8, 0.35, 0.85, 1.0)

    def blender(tree):
        nm = tree.nodes.new("ShaderNodeNormalMap")
        nm.uv_map = "UVMap"
        nm.inputs["Color"].default_value = color
        return nm.outputs["Normal"], 0.5, 0.5

    def ours(tree):
        return _group_node(tree, "TANGENT", color).outputs["Normal"], 0.5, 0.5

    _assert_same_render(obj, blender, ours, tmp_path, "", 0.4)
