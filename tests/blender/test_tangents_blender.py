# SPDX-License-Identifier: GPL-3.0-or-later
"""Tangent frames in Blender: agreement with MikkTSpace, the operator, Edit Mode, n-gons, CLI."""

import hashlib
import os

import bmesh
import bpy
import numpy as np
import pytest

from addon.blender import mesh as mesh_glue
from addon.cli import main as cli_main
from tangent_meshes import angle_deg


def _monkey(kind="quads"):
    bpy.ops.mesh.primitive_monkey_add()
    obj = bpy.context.object
    bpy.ops.object.shade_smooth()
    if kind == "triangles":
        obj.modifiers.new("tri", "TRIANGULATE")
        bpy.ops.object.modifier_apply(modifier="tri")
    elif kind == "subdivided":
        mod = obj.modifiers.new("sub", "SUBSURF")
        mod.levels = 2
        bpy.ops.object.modifier_apply(modifier="sub")
    return obj


def _plane_with_ngon():
    """A plane whose UVs come from (x, y), with a hexagon face."""
    me = bpy.data.meshes.new("ngon")
    pts = [(np.cos(a), np.sin(a), 0.0) for a in np.linspace(0, 2 * np.pi, 7)[:-1]]
    me.from_pydata(pts + [(2, -0.5, 0), (3, -0.5, 0), (3, 0.5, 0), (2, 0.5, 0)], [], [range(6), (6, 7, 8, 9)])
    uv = me.uv_layers.new(name="UVMap")
    co = np.array([me.vertices[l.vertex_index].co[:2] for l in me.loops])  # 10 corners: tiny
    uv.uv.foreach_set("vector", (co * 0.5).ravel())
    obj = bpy.data.objects.new("ngon", me)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _select_only(obj):
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


# Bounds from measurements with bpy 5.0.1 (mean / median / 95th percentile in degrees,
# tangent against Blender's MikkTSpace). LENGYEL differs from MikkTSpace by design:
# it averages unnormalised S (MikkTSpace averages projected unit vectors) and splits
# quads as a fan (MikkTSpace by the shorter diagonal); the gap closes as the mesh
# gets finer (subdivided Suzanne).
@pytest.mark.parametrize(
    "kind, lengyel, approx",
    [
        ("quads", (4.5, 2.5, 15.0), (15.0, 12.0, 40.0)),
        ("triangles", (2.5, 1.0, 9.0), (15.0, 12.0, 40.0)),
        ("subdivided", (0.6, 0.25, 2.0), (14.0, 10.0, 35.0)),
    ],
)
def test_agreement_with_mikktspace_on_suzanne(clean_blender, kind, lengyel, approx):
    me = _monkey(kind).data
    t_m, b_m, s_m = mesh_glue.mikktspace_frames(me)
    # MikkTSpace leaves a few zero tangents / bitangents on the triangulated head
    valid = (np.linalg.norm(t_m, axis=1) > 0.5) & (np.linalg.norm(b_m, axis=1) > 0.5)
    assert valid.mean() > 0.99
    for method, (mean_b, median_b, p95_b) in (("LENGYEL", lengyel), ("APPROXIMATE", approx)):
        frames, uv = mesh_glue.compute_frames(me, method, "TANGENT")
        assert uv == "UVMap"
        err = angle_deg(frames.tangent[valid], t_m[valid])
        assert err.mean() < mean_b, (method, err.mean())
        assert np.median(err) < median_b, (method, np.median(err))
        assert np.percentile(err, 95) < p95_b, (method, np.percentile(err, 95))
        assert np.mean(frames.sign == s_m) > 0.99
        berr = angle_deg(frames.bitangent[valid], b_m[valid])
        assert np.median(berr) < median_b * 1.5
    # CHEAT ignores the UVs: it must be far off (guards against comparing a frame with itself)
    cheat, _ = mesh_glue.compute_frames(me, "CHEAT", "TANGENT")
    assert angle_deg(cheat.tangent[valid], t_m[valid]).mean() > 45


def test_agreement_with_mikktspace_on_uv_sphere(clean_blender):
    bpy.ops.mesh.primitive_uv_sphere_add(segments=32, ring_count=16)
    bpy.ops.object.shade_smooth()
    me = bpy.context.object.data
    t_m, _, s_m = mesh_glue.mikktspace_frames(me)
    frames, _ = mesh_glue.compute_frames(me, "LENGYEL", "TANGENT")
    err = angle_deg(frames.tangent, t_m)
    assert err.max() < 0.5, err.max()  # measured 0.30
    np.testing.assert_array_equal(frames.sign, s_m)


@pytest.mark.parametrize("method", mesh_glue.METHODS)
@pytest.mark.parametrize("space", mesh_glue.SPACES)
def test_operator_writes_corner_attributes(clean_blender, method, space):
    obj = _monkey("quads")
    assert bpy.ops.bumpkit.compute_tangents(method=method, space=space) == {"FINISHED"}
    me = obj.data
    for name in (mesh_glue.TANGENT_ATTR, mesh_glue.BITANGENT_ATTR):
        attr = me.attributes[name]
        assert (attr.domain, attr.data_type) == ("CORNER", "FLOAT_VECTOR")
    t, b = mesh_glue.read_frames(me)
    assert np.isfinite(t).all() and np.isfinite(b).all()
    if space == "TANGENT":
        np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1.0, atol=1e-5)
    if method == "MIKKTSPACE":
        t_m, b_m, _ = mesh_glue.mikktspace_frames(me)
        if space == "TANGENT":
            np.testing.assert_allclose(t, t_m, atol=1e-6)
            np.testing.assert_allclose(b, b_m, atol=1e-6)
        else:  # MikkTSpace directions with LENGYEL's lengths of S and T
            assert angle_deg(t, t_m).max() < 1e-3
            ref, _ = mesh_glue.compute_frames(me, "LENGYEL", "TEXTURE")
            np.testing.assert_allclose(np.linalg.norm(t, axis=1), np.linalg.norm(ref.tangent, axis=1), rtol=1e-5)
            np.testing.assert_allclose(np.linalg.norm(b, axis=1), np.linalg.norm(ref.bitangent, axis=1), rtol=1e-5)
    else:
        frames, _ = mesh_glue.compute_frames(me, method, space)
        np.testing.assert_allclose(t, frames.tangent, rtol=1e-6, atol=1e-6)
    assert "UNDO" in bpy.types.BUMPKIT_OT_compute_tangents.bl_options


def test_mikktspace_bitangent_is_sign_times_n_cross_t(clean_blender):
    me = _monkey("triangles").data
    me.calc_tangents()
    L = len(me.loops)
    bt = np.empty(L * 3, np.float32)
    me.loops.foreach_get("bitangent", bt)  # Blender's own bitangent, an independent reference
    me.free_tangents()
    _, b, _ = mesh_glue.mikktspace_frames(me)
    np.testing.assert_allclose(b, bt.reshape(L, 3), atol=1e-5)


def test_texture_space_lengths_on_a_scaled_plane(clean_blender):
    bpy.ops.mesh.primitive_plane_add(size=2.0)  # UVs cover [0, 1]^2: 2 object units per UV unit
    obj = bpy.context.object
    obj.data.transform(np.diag([1.5, 1.0, 1.0, 1.0]).tolist())  # 3 units along x
    assert bpy.ops.bumpkit.compute_tangents(method="LENGYEL", space="TEXTURE") == {"FINISHED"}
    t, b = mesh_glue.read_frames(obj.data)
    np.testing.assert_allclose(t, np.tile([3.0, 0, 0], (4, 1)), atol=1e-6)
    np.testing.assert_allclose(b, np.tile([0, 2.0, 0], (4, 1)), atol=1e-6)


def test_operator_cancels_without_uvs_or_faces(clean_blender):
    obj = _monkey("quads")
    obj.data.uv_layers.remove(obj.data.uv_layers[0])
    with pytest.raises(RuntimeError, match="no UV map"):
        bpy.ops.bumpkit.compute_tangents()
    assert mesh_glue.TANGENT_ATTR not in obj.data.attributes

    me = bpy.data.meshes.new("points")
    me.from_pydata([(0, 0, 0), (1, 0, 0)], [(0, 1)], [])
    me.uv_layers.new()
    pts = bpy.data.objects.new("points", me)
    bpy.context.scene.collection.objects.link(pts)
    _select_only(pts)
    with pytest.raises(RuntimeError, match="no faces"):
        bpy.ops.bumpkit.compute_tangents()
    with pytest.raises(RuntimeError, match="no UV map 'nope'"):
        _select_only(_monkey("quads"))
        bpy.ops.bumpkit.compute_tangents(uv_map="nope")


def test_operator_reports_each_object_and_keeps_going(clean_blender):
    good = _monkey("quads")
    bad = _monkey("quads")
    bad.data.uv_layers.remove(bad.data.uv_layers[0])
    good.select_set(True)
    bad.select_set(True)
    assert bpy.ops.bumpkit.compute_tangents() == {"FINISHED"}
    assert mesh_glue.TANGENT_ATTR in good.data.attributes
    assert mesh_glue.TANGENT_ATTR not in bad.data.attributes


def test_ngons(clean_blender):
    obj = _plane_with_ngon()
    _select_only(obj)
    with pytest.raises(RuntimeError, match="n-gon"):
        bpy.ops.bumpkit.compute_tangents(method="MIKKTSPACE")
    assert bpy.ops.bumpkit.compute_tangents(method="LENGYEL", space="TEXTURE") == {"FINISHED"}
    t, b = mesh_glue.read_frames(obj.data)
    # UV = (x, y) / 2: S = (2, 0, 0), T = (0, 2, 0) on every corner, hexagon included
    np.testing.assert_allclose(t, np.tile([2.0, 0, 0], (10, 1)), atol=1e-5)
    np.testing.assert_allclose(b, np.tile([0, 2.0, 0], (10, 1)), atol=1e-5)


def test_edit_mode_keeps_edits_and_returns_to_edit_mode(clean_blender):
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    obj = bpy.context.object
    bpy.ops.object.mode_set(mode="EDIT")
    bm = bmesh.from_edit_mesh(obj.data)
    for v in bm.verts:  # an edit not yet written to the mesh data
        v.co.x *= 2.0
    bmesh.update_edit_mesh(obj.data)
    assert bpy.ops.bumpkit.compute_tangents(method="LENGYEL", space="TEXTURE") == {"FINISHED"}
    assert obj.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    assert max(v.co.x for v in obj.data.vertices) == pytest.approx(2.0)  # the edit survived
    t, _ = mesh_glue.read_frames(obj.data)  # and the attribute survived leaving Edit Mode
    np.testing.assert_allclose(t, np.tile([4.0, 0, 0], (4, 1)), atol=1e-6)


def test_chosen_uv_map(clean_blender):
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    me = bpy.context.object.data
    second = me.uv_layers.new(name="Rotated")
    uv = np.empty(len(me.loops) * 2, np.float32)
    me.uv_layers[0].uv.foreach_get("vector", uv)
    uv = uv.reshape(-1, 2)
    second.uv.foreach_set("vector", np.c_[uv[:, 1], -uv[:, 0]].ravel())  # s = v, t = -u: a rotated layout
    assert bpy.ops.bumpkit.compute_tangents(space="TANGENT") == {"FINISHED"}
    t0, _ = mesh_glue.read_frames(me)
    assert bpy.ops.bumpkit.compute_tangents(space="TANGENT", uv_map="Rotated") == {"FINISHED"}
    t1, _ = mesh_glue.read_frames(me)
    np.testing.assert_allclose(t0, np.tile([1.0, 0, 0], (4, 1)), atol=1e-6)
    np.testing.assert_allclose(t1, np.tile([0, 1.0, 0], (4, 1)), atol=1e-6)  # s = v grows along +y


def _digest(path):
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def test_cli(clean_blender, tmp_path):
    _monkey("quads").name = "Head"
    src = str(tmp_path / "in.blend")
    bpy.ops.wm.save_as_mainfile(filepath=src, copy=True)
    before = _digest(src)
    out = str(tmp_path / "out.blend")
    args = ["tangents", src, "--object", "Head", "--method", "lengyel", "--space", "TEXTURE"]

    assert cli_main(args + ["-o", out]) == 0
    assert _digest(src) == before
    bpy.ops.wm.open_mainfile(filepath=out)
    me = bpy.data.objects["Head"].data
    t, _ = mesh_glue.read_frames(me)
    frames, _ = mesh_glue.compute_frames(me, "LENGYEL", "TEXTURE")
    np.testing.assert_allclose(t, frames.tangent, rtol=1e-5, atol=1e-6)

    assert cli_main(args + ["-o", out]) == 1  # exists, no --overwrite
    assert cli_main(args + ["-o", out, "--overwrite"]) == 0
    assert cli_main(args) == 2  # neither -o nor --in-place
    assert cli_main(args + ["-o", out, "--in-place"]) == 2
    assert cli_main(["tangents", src, "--object", "Nope", "-o", str(tmp_path / "x.blend")]) == 1
    assert cli_main(["tangents", str(tmp_path / "missing.blend"), "--object", "Head", "-o", str(tmp_path / "y.blend")]) == 1
    assert not os.path.exists(tmp_path / "x.blend") and not os.path.exists(tmp_path / "y.blend")
    assert _digest(src) == before

    assert cli_main(["tangents", src, "--object", "Head", "--in-place"]) == 0
    assert _digest(src) != before
    bpy.ops.wm.open_mainfile(filepath=src)
    assert mesh_glue.TANGENT_ATTR in bpy.data.objects["Head"].data.attributes
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp.blend")]


def test_cli_as_python_module(clean_blender, tmp_path, root):
    """``python -m addon tangents ...`` in a fresh process (the documented entry point)."""
    import subprocess
    import sys

    bpy.ops.mesh.primitive_plane_add(size=2.0)
    src = str(tmp_path / "plane.blend")
    bpy.ops.wm.save_as_mainfile(filepath=src, copy=True)
    out = str(tmp_path / "plane_tangents.blend")
    cmd = [sys.executable, "-m", "addon", "tangents", src, "--object", "Plane", "--space", "TEXTURE", "-o", out]
    proc = subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "Plane: LENGYEL texture-space frames" in proc.stdout
    bpy.ops.wm.open_mainfile(filepath=out)
    t, b = mesh_glue.read_frames(bpy.data.objects["Plane"].data)
    np.testing.assert_allclose(t, np.tile([2.0, 0, 0], (4, 1)), atol=1e-6)
    np.testing.assert_allclose(b, np.tile([0, 2.0, 0], (4, 1)), atol=1e-6)
    proc = subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1 and "--overwrite" in proc.stderr


def test_edit_mode_does_not_drag_other_selected_objects_into_it(clean_blender):
    bpy.ops.mesh.primitive_plane_add(location=(3, 0, 0))
    other = bpy.context.object
    bpy.ops.mesh.primitive_plane_add()
    editing = bpy.context.object
    other.select_set(False)
    bpy.ops.object.mode_set(mode="EDIT")
    other.select_set(True)
    assert bpy.ops.bumpkit.compute_tangents() == {"FINISHED"}
    assert (editing.mode, other.mode) == ("EDIT", "OBJECT")
    assert other.select_get() and editing.select_get()
    bpy.ops.object.mode_set(mode="OBJECT")
    for obj in (editing, other):
        assert mesh_glue.TANGENT_ATTR in obj.data.attributes
