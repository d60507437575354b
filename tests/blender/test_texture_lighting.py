# SPDX-License-Identifier: GPL-3.0-or-later
"""The texture-space lighting group (both engines) and OSL shader (Cycles) against core/lighting.py.

A plane with stretched (|S| = 2) or sheared (20 deg) UVs, rotated and scaled
non-uniformly, is seen by a tilted orthographic camera (one view vector), lit
by one world direction. The map's colour is a linear function of the UV, so
the texture-space normal n' changes over the plane; every pixel's UV is
rendered first and the reference is computed from it with the analytic world
frame (S, T = M times the columns of A^-1, N = normalize(M^-T z)). Both forms
(the lecture's rows and the exact inverse) are checked, and the reference
itself shows that they differ by far more than the tolerance on these frames.
"""

import math

import bpy
import mathutils
import numpy as np
import pytest

import parallax_harness as ph
from blender_scenes import ortho_scene
import tangent_meshes as tm
from addon.blender import lighting_osl
from addon.blender import mesh as mesh_glue
from addon.blender.nodes.common import group_sockets
from addon.blender.nodes.texture_lighting import GROUP, ensure_texture_lighting_group
from addon.core import lighting

RES = 40
SHININESS = 8.0
LIGHT = np.array([-0.5, 0.3, 0.8]) / np.linalg.norm([-0.5, 0.3, 0.8])
VIEW = np.array([0.35, -0.45, 0.82]) / np.linalg.norm([0.35, -0.45, 0.82])
ROTATION = (math.radians(12), math.radians(-8), math.radians(30))
SCALE = (1.3, 0.8, 1.0)
COLOR_SCALE = np.array([0.4, 0.3])
COLOR_OFFSET = np.array([0.3, 0.35, 0.9])
CASES = {
    "stretched": np.diag([0.5, 1.0]),  # S = (2, 0, 0), T = (0, 1, 0)
    "sheared": np.linalg.inv([[1.0, math.sin(math.radians(20))], [0.0, math.cos(math.radians(20))]]),
}
# Largest |rendered - reference| over the plane. Measured (bpy 5.0.1), group and OSL:
# Cycles 2.7e-7 (diffuse) and 6.7e-6 (specular); Eevee (half-float emission and UV
# pass) 1.1e-3 and 1.6e-3.
TOL_DIFFUSE = {"CYCLES": 1e-4, "EEVEE": 4e-3}
TOL_SPECULAR = {"CYCLES": 1e-4, "EEVEE": 6e-3}


def _plane(A):
    m = tm.plane(A, size=(2.0, 2.0), n=(2, 2), offset=(0.0, 0.0))
    uv = m["uvs"]
    uv = uv - uv.min(axis=0) + 0.1  # positive UVs: Eevee clamps negative emission
    me = mesh_glue.new_mesh("plane", m["positions"], m["corner_verts"], m["poly_sizes"], uvs=uv, smooth=True)
    obj = bpy.data.objects.new("plane", me)
    bpy.context.scene.collection.objects.link(obj)
    mesh_glue.store_tangents(me, "LENGYEL", "TEXTURE")
    obj.rotation_euler = ROTATION
    obj.scale = SCALE
    bpy.context.view_layer.update()
    M = np.array(obj.matrix_world)[:3, :3]
    S = M @ m["S"][0]
    T = M @ m["T"][0]
    N = np.linalg.solve(M.T, [0.0, 0.0, 1.0])
    obj.location = -(M @ np.array([1.0, 1.0, 0.0]))  # centre the plane on the origin
    return obj, S, T, N / np.linalg.norm(N)


def _scene(engine):
    scene = ortho_scene(RES, 2.8, tuple(6.0 * VIEW),
                        mathutils.Vector(tuple(-VIEW)).to_track_quat("-Z", "Y").to_euler())
    ph.configure_engine(scene, engine)
    return scene


def _render(obj, socket_of, path, shading_system=False):
    """Render ``socket_of(tree, color)`` as emission; returns (RES, RES, 4) in file row order."""
    mat = bpy.data.materials.new("m")
    tree = mat.node_tree
    uv = tree.nodes.new("ShaderNodeUVMap")
    col = tree.nodes.new("ShaderNodeVectorMath")
    col.operation = "MULTIPLY_ADD"
    tree.links.new(uv.outputs["UV"], col.inputs[0])
    col.inputs[1].default_value = (*COLOR_SCALE, 0.0)
    col.inputs[2].default_value = tuple(COLOR_OFFSET)
    socket = socket_of(tree, col.outputs["Vector"], uv.outputs["UV"])
    info = type("Info", (), {})()
    info.scene = bpy.context.scene
    info.plane = obj
    engine = bpy.context.scene.render.engine
    return ph.render_emission(info, mat, socket, "CYCLES" if engine == "CYCLES" else "EEVEE", path,
                              shading_system=shading_system)


def _combine(tree, a, b):
    c = tree.nodes.new("ShaderNodeCombineXYZ")
    tree.links.new(a, c.inputs[0])
    tree.links.new(b, c.inputs[1])
    return c.outputs[0]


def _group_socket(exact):
    def build(tree, color, _uv):
        node = tree.nodes.new("ShaderNodeGroup")
        node.node_tree = ensure_texture_lighting_group()
        tree.links.new(color, node.inputs["Color"])
        node.inputs["Light Direction"].default_value = tuple(LIGHT)
        node.inputs["Shininess"].default_value = SHININESS
        node.inputs["Exact"].default_value = 1.0 if exact else 0.0
        return _combine(tree, node.outputs["Diffuse"], node.outputs["Specular"])
    return build


def _osl_socket(exact):
    def build(tree, color, _uv):
        node = lighting_osl.add_texture_lighting_script_node(tree, light_direction=tuple(LIGHT),
                                                             shininess=SHININESS, exact=exact)
        tree.links.new(color, node.inputs["Color"])
        return _combine(tree, node.outputs["Diffuse"], node.outputs["Specular"])
    return build


def _uv_pass(obj, tmp_path, tag):
    img = _render(obj, lambda tree, color, uv: uv, tmp_path / f"uv_{tag}.exr")
    return img[..., :2], img[..., 3] > 0.999


def _reference(uv, S, T, N, form):
    c = uv * COLOR_SCALE + COLOR_OFFSET[:2]
    n_tex = np.concatenate([2 * c - 1, np.full(uv.shape[:-1] + (1,), 2 * COLOR_OFFSET[2] - 1)], axis=-1)
    return lighting.texture_space_lighting(n_tex, S, T, N, LIGHT, VIEW, SHININESS, form=form)


def _check(img, mask, uv, S, T, N, form, key):
    d_ref, s_ref = _reference(uv[mask], S, T, N, form)
    err_d = np.abs(img[mask][:, 0] - d_ref).max()
    err_s = np.abs(img[mask][:, 1] - s_ref).max()
    print(key, form, "max diffuse error", err_d, "max specular error", err_s)
    assert err_d < TOL_DIFFUSE[key]
    assert err_s < TOL_SPECULAR[key]


def test_group_interface(clean_blender):
    group = ensure_texture_lighting_group()
    assert group.name == GROUP
    assert group_sockets(group) == (
        ["Color", "Strength", "Hybrid Blue", "Baked Size", "Light Direction", "Shininess", "Exact"],
        ["Diffuse", "Specular"])
    assert ensure_texture_lighting_group() is group


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_group_matches_reference(clean_blender, tmp_path, engine, case):
    _scene(engine)
    obj, S, T, N = _plane(CASES[case])
    uv, mask = _uv_pass(obj, tmp_path, case)
    assert mask.sum() > 0.4 * RES * RES
    rows = _reference(uv[mask], S, T, N, "ROWS")[0]
    exact = _reference(uv[mask], S, T, N, "INVERSE")[0]
    assert np.abs(rows - exact).max() > 0.05  # the two forms differ here: the test can tell them apart
    for exact_form in (False, True):
        img = _render(obj, _group_socket(exact_form), tmp_path / f"{case}_{exact_form}.exr")
        _check(img, mask, uv, S, T, N, "INVERSE" if exact_form else "ROWS", engine)


@pytest.mark.parametrize("case", sorted(CASES))
def test_osl_matches_reference(clean_blender, tmp_path, case):
    _scene("CYCLES")
    obj, S, T, N = _plane(CASES[case])
    uv, mask = _uv_pass(obj, tmp_path, case)
    for exact_form in (False, True):
        img = _render(obj, _osl_socket(exact_form), tmp_path / f"osl_{case}_{exact_form}.exr",
                      shading_system=True)
        _check(img, mask, uv, S, T, N, "INVERSE" if exact_form else "ROWS", "CYCLES")


DECODE_CASES = [  # (colour, Strength, Hybrid Blue, Baked Size)
    ((0.62, 0.41, 0.93), 0.6, 0.0, (1.5, 0.7, 0.0)),
    ((0.30, 0.66, 0.20), 2.5, 1.0, (0.0, 0.0, 0.0)),
]


def _constant_socket(build, color, strength, blue, size):
    def socket_of(tree, _color, uv):
        node = build(tree)
        node.inputs["Color"].default_value = (*color, 1.0)
        node.inputs["Strength"].default_value = strength
        node.inputs["Hybrid Blue"].default_value = blue
        node.inputs["Baked Size"].default_value = size
        return _combine(tree, node.outputs["Diffuse"], node.outputs["Specular"])
    return socket_of


def _lighting_group_node(tree):
    node = tree.nodes.new("ShaderNodeGroup")
    node.node_tree = ensure_texture_lighting_group()
    node.inputs["Light Direction"].default_value = tuple(LIGHT)
    node.inputs["Shininess"].default_value = SHININESS
    return node


def _lighting_osl_node(tree):
    return lighting_osl.add_texture_lighting_script_node(tree, light_direction=tuple(LIGHT), shininess=SHININESS)


@pytest.mark.parametrize("kind", ["GROUP_CYCLES", "GROUP_EEVEE", "OSL"])
def test_strength_hybrid_and_baked_size_as_the_reference(clean_blender, tmp_path, kind):
    """The map decode (Strength rule, blue hybrid, Baked Size) agrees with core.lighting.decode_normal."""
    _scene("EEVEE" if kind == "GROUP_EEVEE" else "CYCLES")
    obj, S, T, N = _plane(CASES["sheared"])
    build = _lighting_osl_node if kind == "OSL" else _lighting_group_node
    key = "EEVEE" if kind == "GROUP_EEVEE" else "CYCLES"
    for i, (color, strength, blue, size) in enumerate(DECODE_CASES):
        img = _render(obj, _constant_socket(build, color, strength, blue, size), tmp_path / f"dec{i}.exr",
                      shading_system=(kind == "OSL"))
        mask = img[..., 3] > 0.999
        n_tex = lighting.decode_normal(color, strength, blue, size)
        d_ref, s_ref = lighting.texture_space_lighting(n_tex, S, T, N, LIGHT, VIEW, SHININESS, form="INVERSE")
        plain = lighting.texture_space_lighting(lighting.decode_normal(color), S, T, N, LIGHT, VIEW, SHININESS)
        assert abs(plain[0] - d_ref) > 0.02  # the decode options change the result
        print(kind, i, np.abs(img[mask][:, 0] - d_ref).max(), np.abs(img[mask][:, 1] - s_ref).max())
        assert np.abs(img[mask][:, 0] - d_ref).max() < TOL_DIFFUSE[key]
        assert np.abs(img[mask][:, 1] - s_ref).max() < TOL_SPECULAR[key]


def test_add_menu_offers_the_lighting_group(clean_blender):
    """Add > BumpKit > Texture-Space Lighting adds the group (no height image asked), reused after."""
    from addon.blender.nodes import texture_lighting
    from addon.ui import menus

    assert "TEXTURE_LIGHTING" in [k for k, *_ in menus.KINDS]
    mat = bpy.data.materials.new("M")
    if mat.node_tree is None:
        mat.use_nodes = True
    for _ in range(2):
        assert bpy.ops.bumpkit.add_node_group(kind="TEXTURE_LIGHTING", material="M") == {"FINISHED"}
    nodes = [n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeGroup"]
    assert len(nodes) == 2 and all(n.node_tree.name == texture_lighting.GROUP for n in nodes)
    assert [g.name for g in bpy.data.node_groups].count(texture_lighting.GROUP) == 1
    assert {"Diffuse", "Specular"} <= set(nodes[0].outputs.keys())
    assert bpy.data.node_groups[texture_lighting.GROUP] in menus.bumpkit_groups()
