# SPDX-License-Identifier: GPL-3.0-or-later
"""Comparison renders: scene builder, a tiny end-to-end run, reruns, outputs, CLI, operator."""

import dataclasses
import json
import math
import os

import bpy
import numpy as np
import pytest
from mathutils import Vector

from addon import compare
from addon.core.exact import walk_cells
from addon.io import imageio
from addon.cli import main as cli_main
from addon.core import metrics
from addon.core.texture import sample_bilinear
from addon.core.errors import BumpKitError, OutputExistsError

from specs import break_technique

H = 0.06
M = 1.0
ANGLES = (90, 30)
TECHS = ("flat", "bump", "parallax", "pom")


def _bricks(path, n=64):
    """A 64 x 64 brick height map: mortar grooves at 0, bricks at 1 (16-bit PNG)."""
    yy, xx = np.mgrid[0:n, 0:n]
    off = ((yy // 8) % 2) * 8
    mortar = ((yy % 8) < 2) | (((xx + off) % 16) < 2)
    imageio.write_image(path, np.where(mortar, 0.0, 1.0), bits=16, overwrite=True)
    return str(path)


@pytest.fixture(scope="module")
def height_path(tmp_path_factory):
    return _bricks(tmp_path_factory.mktemp("height") / "bricks64.png")


def _options(height, out, **kw):
    base = dict(height_path=height, out_dir=str(out), engines=("cycles",), angles=ANGLES,
                techniques=TECHS, height_scale=H, midlevel=M, resolution=32, samples=1)
    base.update(kw)
    return compare.CompareOptions(**base)


@pytest.fixture(scope="module")
def runs(height_path, tmp_path_factory):
    """The same tiny comparison twice: once through the API, once through the CLI."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    before = {k: len(getattr(bpy.data, k)) for k in ("objects", "meshes", "materials", "scenes", "images")}
    out1 = tmp_path_factory.mktemp("cmp1")
    first = compare.run_comparison(_options(height_path, out1))
    after = {k: len(getattr(bpy.data, k)) for k in before}
    out2 = tmp_path_factory.mktemp("cmp2")
    code = cli_main(["compare", height_path, "--out", str(out2), "--engine", "cycles", "--angles", "90,30",
                     "--techniques", ",".join(TECHS), "--height-scale", str(H), "--midlevel", str(M),
                     "--resolution", "32", "--samples", "1"])
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return {"first": first, "out1": out1, "out2": out2, "cli_code": code, "before": before, "after": after}


# ---------------------------------------------------------------------------
# scene builder (no renders)
# ---------------------------------------------------------------------------

def test_scene_builder_cameras_and_height_scale(clean_blender, height_path, tmp_path):
    opts = _options(height_path, tmp_path, angles=(90, 45, 15), techniques=("flat", "bump", "parallax", "pom"))
    cs = compare.build_scene(opts)
    assert set(cs.cameras) == {90, 45, 15}
    target, normal, _toward, _dist = compare.scene.VIEW["plane"]
    for angle, cam in cs.cameras.items():
        loc = cam.matrix_world.translation
        to_cam = (loc - Vector(target)).normalized()
        elevation = 90.0 - math.degrees(to_cam.angle(Vector(normal)))
        assert elevation == pytest.approx(angle, abs=1e-4)
        forward = -(cam.matrix_world.to_3x3() @ Vector((0, 0, 1)))
        # The optical axis passes through the shared look-at point.
        assert forward.cross(-to_cam).length < 1e-5
        assert forward.dot(-to_cam) > 0.999
    # Every rendered object sits exactly where the surface is.
    for tech, obj in cs.objects.items():
        assert obj.matrix_world == cs.surface.matrix_world, tech
    assert set(cs.objects) == {"displace", "cycles_displacement", "flat", "bump", "parallax", "pom"}
    # One H and m everywhere: materials, node inputs, the modifier, Cycles displacement.
    for tech in ("flat", "bump", "parallax", "pom"):
        mat = cs.objects[tech].active_material
        assert mat["bumpkit_height_scale"] == pytest.approx(H)
        assert mat["bumpkit_midlevel"] == pytest.approx(M)
        for node in mat.node_tree.nodes:
            sock = node.inputs.get("Height Scale") if node.bl_idname == "ShaderNodeGroup" else None
            if sock is not None:
                assert sock.default_value == pytest.approx(H)
            if node.bl_idname == "ShaderNodeBump":
                assert node.inputs["Distance"].default_value == pytest.approx(H)
    groups = [n for n in cs.objects["pom"].active_material.node_tree.nodes
              if n.bl_idname == "ShaderNodeGroup" and "Height Scale" in n.inputs]
    assert groups, "the POM material has no node with a Height Scale input"
    gt = cs.objects["displace"]
    disp = [m for m in gt.modifiers if m.type == "DISPLACE"]
    assert len(disp) == 1
    assert disp[0].strength == pytest.approx(H) and disp[0].mid_level == pytest.approx(M)
    assert disp[0].direction == "NORMAL" and disp[0].texture_coords == "UV"
    # One quad per texel of the 64 px map on the 1-quad plane: 64 x 64 quads.
    assert cs.vertices["displace"] == 65 * 65
    cd = cs.objects["cycles_displacement"].active_material
    dnode = next(n for n in cd.node_tree.nodes if n.bl_idname == "ShaderNodeDisplacement")
    assert dnode.inputs["Scale"].default_value == pytest.approx(H)
    assert dnode.inputs["Midlevel"].default_value == pytest.approx(M)
    assert cd.displacement_method == "DISPLACEMENT"
    assert cs.vertices["cycles_displacement"] == cs.vertices["displace"]
    assert cs.vertices["flat"] == 4


def test_camera_matrix_straight_down_keeps_far_side_up():
    mat = compare.camera_matrix((0, 0, 0), (0, 0, 1), (0, -1, 0), 90, 3.0)
    assert tuple(mat.translation) == pytest.approx((0, 0, 3))
    up = mat.to_3x3() @ Vector((0, 1, 0))
    assert tuple(up) == pytest.approx((0, 1, 0), abs=1e-9)  # +y (away from the camera side) is up


@pytest.mark.parametrize("kind", ["plane", "sphere", "cylinder"])
def test_surfaces_have_scaled_uvs(clean_blender, kind):
    mesh = compare.scene.surface_mesh(kind, 3.0, f"t {kind}")
    assert len(mesh.polygons) > 0 and mesh.uv_layers.active is not None
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    mesh.uv_layers.active.data.foreach_get("uv", uv)
    assert uv.max() == pytest.approx(3.0, abs=1e-5) and uv.min() == pytest.approx(0.0, abs=1e-5)
    if kind == "cylinder":
        assert len(mesh.polygons) == 48 * 16  # rings keep the references' subdivision balanced
        assert compare.scene.subdivision_levels(mesh, 64) == 4  # UV edges: 3/48 and 3/16 of 64 texels


def test_subdivision_levels_one_quad_per_texel(clean_blender):
    mesh = compare.scene.surface_mesh("plane", 1.0, "p")
    assert compare.scene.subdivision_levels(mesh, 64) == 6
    assert compare.scene.subdivision_levels(mesh, 100) == 7  # 128 >= 100
    mesh2 = compare.scene.surface_mesh("plane", 2.0, "p2")
    assert compare.scene.subdivision_levels(mesh2, 64) == 7  # the map tiles twice


def _displaced_vertices(cs):
    """``(co (V, 3), uv (V, 2))`` of the comparison's Displace plane as its scene evaluates it."""
    with bpy.context.temp_override(scene=cs.scene, view_layer=cs.scene.view_layers[0]):
        me = cs.objects["displace"].evaluated_get(bpy.context.evaluated_depsgraph_get()).data
        n = len(me.vertices)
        co = np.empty(n * 3)
        me.vertices.foreach_get("co", co)
        uv = np.empty(len(me.loops) * 2)
        me.uv_layers.active.data.foreach_get("uv", uv)
        corner = np.empty(len(me.loops), dtype=np.int64)
        me.loops.foreach_get("vertex_index", corner)
    vuv = np.zeros((n, 2))
    vuv[corner] = uv.reshape(-1, 2)
    return co.reshape(-1, 3), vuv


def test_texel_quads_put_the_plane_vertices_on_the_texel_corners(clean_blender):
    plane = compare.scene.surface_mesh("plane", 1.0, "p")
    assert compare.scene.texel_quads(plane, (64, 64)) == (64, 64)
    assert compare.scene.texel_quads(plane, (100, 37)) == (100, 37)  # no power of two, not square
    assert compare.scene.texel_quads(compare.scene.surface_mesh("plane", 2.0, "p2"), (100, 37)) == (200, 74)
    # 1.3 tiles of 64 texels end inside a texel: no grid puts every vertex on a corner.
    assert compare.scene.texel_quads(compare.scene.surface_mesh("plane", 1.3, "p3"), (64, 64)) is None
    assert compare.scene.texel_quads(compare.scene.surface_mesh("sphere", 1.0, "s"), (64, 64)) is None


def test_references_of_a_map_of_no_power_of_two_size_have_one_quad_per_texel(clean_blender, tmp_path):
    path = tmp_path / "h40x24.png"
    imageio.write_image(path, np.random.default_rng(5).random((24, 40)), bits=16, overwrite=True)
    cs = compare.build_scene(_options(str(path), tmp_path, angles=(45,), techniques=("flat",)))
    assert cs.vertices["displace"] == cs.vertices["cycles_displacement"] == 41 * 25
    # Vertices where the Displace modifier displaced them: on the texel corners, at the bilinear
    # height there (the mean of the four texels around each corner).
    z = np.sort(_displaced_vertices(cs)[0][:, 2])
    h = imageio.read_height(path).astype(np.float64)
    corners = (h + np.roll(h, 1, 0) + np.roll(h, 1, 1) + np.roll(np.roll(h, 1, 0), 1, 1)) / 4.0
    # 41 x 25 vertices repeat the first row and column of the 40 x 24 corners.
    rows = np.r_[np.arange(24), 0]
    cols = np.r_[np.arange(40), 0]
    want = np.sort(((corners[np.ix_(rows, cols)] - M) * H).ravel())
    np.testing.assert_allclose(z, want, atol=2e-6)


def test_a_height_map_with_alpha_displaces_the_reference_by_its_luminance_alone(clean_blender, tmp_path):
    """conventions.md: the height of RGB(A) is the Rec.709 luminance, alpha never multiplied in. The
    Displace modifier's image texture folds an alpha channel into its intensity; the references
    read a plain float image of the height instead, as every technique does."""
    rng = np.random.default_rng(8)
    rgb = rng.random((16, 16, 3))
    alpha = (rng.random((16, 16)) > 0.3).astype(np.float64)  # holes
    path = tmp_path / "rgba.png"
    imageio.write_image(path, np.dstack([rgb, alpha]), bits=16, overwrite=True)
    cs = compare.build_scene(_options(str(path), tmp_path, angles=(45,), techniques=("pom",)))
    assert cs.height_image.name.endswith(" height") and cs.height_image.is_float
    co, vuv = _displaced_vertices(cs)
    lum = imageio.read_height(path).astype(np.float64)  # Rec.709 of RGB, alpha left out
    want = (sample_bilinear(lum, vuv[:, 0], vuv[:, 1], "repeat") - M) * H
    np.testing.assert_allclose(co[:, 2], want, atol=2e-6)


def test_heights_outside_the_unit_range_are_noted_with_the_settings_that_fit(clean_blender, tmp_path):
    path = tmp_path / "signed.exr"
    imageio.write_image(path, np.linspace(-1.0, 2.0, 16 * 16, dtype=np.float32).reshape(16, 16), bits=32,
                        overwrite=True)
    cs = compare.build_scene(_options(str(path), tmp_path, angles=(45,), techniques=("pom",)))
    note = [n for n in cs.notes if "outside [0, 1]" in n]
    assert len(note) == 1 and f"Height Scale {3.0 * H:.4g}" in note[0], cs.notes
    ok = tmp_path / "unit.exr"
    imageio.write_image(ok, np.linspace(0.0, 1.0, 16 * 16, dtype=np.float32).reshape(16, 16), bits=32,
                        overwrite=True)
    cs2 = compare.build_scene(_options(str(ok), tmp_path, angles=(45,), techniques=("pom",)))
    assert not [n for n in cs2.notes if "outside [0, 1]" in n]


def test_unavailable_technique_is_reported_not_faked(clean_blender, height_path, tmp_path, monkeypatch):
    break_technique(monkeypatch, "POM", BumpKitError("POM is not built yet"))
    cs = compare.build_scene(_options(height_path, tmp_path, techniques=("flat", "pom")))
    assert "pom" in cs.unavailable and "not built yet" in cs.unavailable["pom"]
    assert "pom" not in cs.objects and "flat" in cs.objects


def test_options_are_checked(height_path, tmp_path):
    for bad in (dict(engines=("vray",)), dict(angles=(0,)), dict(angles=(95,)), dict(techniques=("magic",)),
                dict(surface="torus"), dict(midlevel=1.5), dict(resolution=2), dict(height_scale=-1.0),
                dict(angles=(30, 30))):
        with pytest.raises(BumpKitError):
            _options(height_path, tmp_path, **bad).check()


# ---------------------------------------------------------------------------
# end to end
# ---------------------------------------------------------------------------

def test_outputs_exist_and_json_schema(runs):
    out = runs["out1"]
    for name in compare.OUTPUT_FILES:
        assert os.path.isfile(os.path.join(out, name)), name
    cols = ["displace", "cycles_displacement", *TECHS]
    for angle in ANGLES:
        for tech in cols:
            path = os.path.join(out, compare.render_name("cycles", angle, tech))
            img = imageio.read_image(path)
            assert img.pixels.shape == (32, 32, 4)
    with open(os.path.join(out, "metrics.json"), encoding="utf-8") as fh:
        doc = json.load(fh)
    assert set(doc) == {"heightmap", "height_scale", "midlevel", "resolution", "samples", "results"}
    assert doc["height_scale"] == pytest.approx(H) and doc["midlevel"] == M
    assert doc["resolution"] == 32 and doc["samples"] == 1
    assert len(doc["results"]) == len(ANGLES) * len(cols)
    for row in doc["results"]:
        assert tuple(row) == compare.RESULT_KEYS
        assert row["engine"] == "cycles" and row["angle"] in ANGLES
        assert row["render_seconds"] > 0 and row["vertices"] >= 4
        assert row["peak_memory_mb"] is None or row["peak_memory_mb"] > 10
    md = open(os.path.join(out, "metrics.md"), encoding="utf-8").read()
    assert md.count("| cycles |") == len(doc["results"])
    # The noise floor: the Displace plane again with another seed, at every angle, finite (not the
    # same render twice) and reported with the result.
    floor_line = next(line for line in md.splitlines() if line.startswith("- cycles: "))
    assert floor_line.count(" deg ") == len(ANGLES)
    floors = runs["first"].noise_floor
    assert sorted(a for _e, a in floors) == sorted(ANGLES)
    assert all(math.isfinite(v) and v > 10.0 for v in floors.values())
    assert "python -m addon compare" in md


def test_ground_truth_row_is_infinite(runs):
    doc = runs["first"].document
    gt = [r for r in doc["results"] if r["technique"] == "displace"]
    assert len(gt) == len(ANGLES)
    for r in gt:
        assert r["psnr"] == "inf" and float(r["psnr"]) == math.inf
        assert r["ssim"] == pytest.approx(1.0) and r["rmse"] == 0.0


def test_ground_truth_rendered_twice_is_identical(runs):
    # An independent second render (the CLI run) of the reference: infinite PSNR.
    for angle in ANGLES:
        name = compare.render_name("cycles", angle, "displace")
        a = compare.read_rgba(os.path.join(runs["out1"], name))
        b = compare.read_rgba(os.path.join(runs["out2"], name))
        assert metrics.psnr(a, b) == math.inf
        assert metrics.compare_images(a, b)["psnr"] == math.inf


def test_rerun_gives_identical_metrics(runs):
    assert runs["cli_code"] == 0
    with open(os.path.join(runs["out2"], "metrics.json"), encoding="utf-8") as fh:
        second = json.load(fh)
    first = runs["first"].document
    keys = ("technique", "engine", "angle", "psnr", "ssim", "rmse", "vertices")
    assert [[r[k] for k in keys] for r in first["results"]] == [[r[k] for k in keys] for r in second["results"]]


def test_same_camera_for_every_technique(runs):
    # Coverage of the flat plane and the displaced one (carved inward, m = 1)
    # agree at each angle, and differ between angles: one camera per angle.
    cov = {}
    for angle in ANGLES:
        for tech in ("displace", "flat", "pom"):
            rgba = compare.read_rgba(os.path.join(runs["out1"], compare.render_name("cycles", angle, tech)))
            cov[angle, tech] = rgba[:, :, 3] > 0.5
    for angle in ANGLES:
        a, b = cov[angle, "displace"], cov[angle, "flat"]
        # (not 1: at 32 px the carved mortar at the plane's edges moves its outline)
        assert (a & b).sum() / (a | b).sum() > 0.8
        assert (cov[angle, "pom"] == cov[angle, "flat"]).mean() > 0.95
    a, b = cov[90, "flat"], cov[30, "flat"]
    assert (a & b).sum() / (a | b).sum() < 0.7


def test_parallax_family_beats_flat_at_an_angle(runs):
    rows = {(r["technique"], r["angle"]): r for r in runs["first"].document["results"]}
    # The second reference is close to the first; a carved surface seen at
    # 30 degrees is closer with POM than with no relief at all.
    assert rows["cycles_displacement", 30]["psnr"] == "inf" or rows["cycles_displacement", 30]["psnr"] > 30
    assert rows["pom", 30]["psnr"] > rows["flat", 30]["psnr"] + 1.0
    assert rows["pom", 30]["ssim"] > rows["flat", 30]["ssim"]


def test_run_leaves_blender_data_as_it_was(runs):
    assert runs["before"] == runs["after"]


def test_sheets_have_a_tile_per_render(runs):
    sheet = imageio.read_image(os.path.join(runs["out1"], "contact_sheet.png")).pixels
    err = imageio.read_image(os.path.join(runs["out1"], "error_sheet.png")).pixels
    assert sheet.shape[0] >= 16 + 2 * 32 and sheet.shape[1] >= 96 + 6 * 32
    assert err.shape[1] == sheet.shape[1]
    # One colour scale: zero error is black, the top of the scale is bright.
    assert compare.error_colors(np.zeros((2, 2))).max() == 0.0
    assert compare.error_colors(np.full((2, 2), compare.ERROR_SCALE)).min() > 0.5


def test_existing_outputs_are_not_replaced(runs, height_path):
    out = runs["out1"]
    path = os.path.join(out, "metrics.json")
    stamp = os.stat(path).st_mtime_ns
    with pytest.raises(OutputExistsError):
        compare.run_comparison(_options(height_path, out))
    assert os.stat(path).st_mtime_ns == stamp
    code = cli_main(["compare", height_path, "--out", str(out), "--angles", "90,30",
                     "--techniques", ",".join(TECHS), "--resolution", "32", "--samples", "1"])
    assert code == 1
    assert os.stat(path).st_mtime_ns == stamp


def test_cli_usage_errors(tmp_path, height_path):
    assert cli_main(["compare", height_path, "--out", str(tmp_path), "--techniques", "flat,magic"]) == 2
    assert cli_main(["compare", height_path, "--out", str(tmp_path), "--angles", "a,b"]) == 2
    assert cli_main(["compare", height_path, "--out", str(tmp_path), "--angles", "100"]) == 2
    assert cli_main(["compare", str(tmp_path / "missing.png"), "--out", str(tmp_path)]) == 1
    assert not os.listdir(tmp_path)


def test_operator_registered_and_refuses_bad_input(clean_blender, tmp_path):
    assert hasattr(bpy.ops.bumpkit, "compare")
    assert bpy.types.BUMPKIT_OT_compare.bl_options == {"REGISTER", "UNDO"}
    with pytest.raises(RuntimeError):
        # Reported as an error; the operator returns CANCELLED (bpy raises on reported errors).
        bpy.ops.bumpkit.compare(height_path=str(tmp_path / "missing.png"), out_dir=str(tmp_path))
    assert not os.listdir(tmp_path)
    cls = bpy.types.BUMPKIT_OT_compare
    op_result = cls.execute(type("Fake", (), {"height_path": "", "out_dir": str(tmp_path),
                                              "report": lambda self, *a: None})(), bpy.context)
    assert op_result == {"CANCELLED"}


def test_eevee_end_to_end(clean_blender, height_path, tmp_path):
    # Eevee runs on software OpenGL here (about 10 s a render): one angle, two techniques.
    opts = _options(height_path, tmp_path, engines=("eevee",), angles=(40,), techniques=("flat", "pom"))
    result = compare.run_comparison(opts)
    rows = {r["technique"]: r for r in result.document["results"]}
    assert set(rows) == {"displace", "flat", "pom"}  # no Cycles displacement row in Eevee
    assert all(r["engine"] == "eevee" for r in rows.values())
    assert rows["displace"]["psnr"] == "inf"
    # At 32 px Eevee's POM is only as close as flat (isolated wrong pixels,
    # see docs/comparison.md); it must still render the surface and shift it.
    assert 12.0 < rows["pom"]["psnr"] < math.inf and rows["pom"]["ssim"] > 0.5
    px = {t: compare.read_rgba(os.path.join(tmp_path, compare.render_name("eevee", 40, t))) for t in rows}
    assert np.abs(px["pom"] - px["flat"]).max() > 0.1
    assert (px["pom"][:, :, 3] > 0.5).sum() > 200


def test_shadow_option_uses_the_scene_sun(clean_blender, height_path, tmp_path):
    cs = compare.build_scene(_options(height_path, tmp_path, techniques=("pom",), shadow="HARD"))
    mat = cs.objects["pom"].active_material
    node = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeGroup" and "Light Direction" in n.inputs)
    light = Vector(node.inputs["Light Direction"].default_value)
    # The material's light direction is the sun's: toward the light = the sun's +Z axis.
    toward_sun = cs.sun.matrix_world.to_3x3() @ Vector((0, 0, 1))
    assert (light.normalized() - toward_sun.normalized()).length < 1e-6
    assert any(n.bl_idname == "ShaderNodeMix" and n.blend_type == "MULTIPLY" for n in mat.node_tree.nodes)
    with pytest.raises(BumpKitError):
        _options(height_path, tmp_path, shadow="FUZZY").check()


def test_emission_shading_keeps_the_shifted_uv(clean_blender, height_path, tmp_path):
    cs = compare.build_scene(_options(height_path, tmp_path, techniques=("flat", "pom"), shading="EMISSION"))
    for tech, obj in cs.objects.items():
        tree = obj.active_material.node_tree
        out = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
        src = out.inputs["Surface"].links[0].from_node
        assert src.bl_idname == "ShaderNodeEmission", tech
        # The emission colour comes from the colour texture the technique drives.
        col = src.inputs["Color"].links[0].from_node
        if col.bl_idname == "ShaderNodeGroup":  # the exact bilinear read of the marchers
            images = {n.image for n in col.node_tree.nodes if n.bl_idname == "ShaderNodeTexImage"}
        else:
            assert col.bl_idname == "ShaderNodeTexImage", tech
            images = {col.image}
        assert images == {cs.color_image}, tech
    tree = cs.objects["pom"].active_material.node_tree
    emits = [n for n in tree.nodes if n.bl_idname == "ShaderNodeEmission"]
    assert len(emits) == 2  # one per engine's output
    for emit in emits:
        col = emit.inputs["Color"].links[0].from_node
        uv_in = col.inputs.get("Vector") or col.inputs.get("UV")
        assert uv_in.links[0].from_node.bl_idname == "ShaderNodeGroup"
        assert "POM" in uv_in.links[0].from_node.node_tree.name
    kinds = {e.inputs["Color"].links[0].from_node.bl_idname for e in emits}
    assert kinds == {"ShaderNodeTexImage", "ShaderNodeGroup"}  # Linear for Cycles, exact for Eevee
    cd = cs.objects["cycles_displacement"].active_material.node_tree
    out = next(n for n in cd.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    assert out.inputs["Displacement"].is_linked


def test_iter_comparison_steps_and_early_close(clean_blender, height_path, tmp_path):
    before = {k: len(getattr(bpy.data, k)) for k in ("objects", "meshes", "materials", "scenes", "images", "node_groups")}
    steps = compare.iter_comparison(_options(height_path, tmp_path, angles=(45,), techniques=("flat",)))
    fractions = []
    renders = 0
    for fraction, message in steps:
        fractions.append(fraction)
        assert isinstance(message, str) and message
        renders += "deg" in message
        if renders == 2:
            break  # the first render is done, the second announced: stop as a UI's Esc would
    steps.close()
    assert fractions == sorted(fractions) and 0.0 <= fractions[0] and fractions[-1] < 1.0
    after = {k: len(getattr(bpy.data, k)) for k in before}
    assert after == before
    # The set is written as a whole or not at all: the finished first render
    # is not left under its final name, and no partial file stays behind.
    assert not os.path.exists(os.path.join(tmp_path, compare.render_name("cycles", 45, "displace")))
    assert not os.path.exists(os.path.join(tmp_path, "metrics.json"))
    assert os.listdir(tmp_path) == []


def test_command_line_round_trip(height_path, tmp_path):
    from addon.cli import build_parser

    opts = _options(height_path, tmp_path, angles=(75, 22.5), techniques=("relief", "ppdm"), uv_scale=2.0,
                    surface="cylinder", shadow="SOFT", shading="EMISSION", steps=12, engines=("cycles", "eevee"))
    line = compare.command_line(opts)
    import shlex
    args = build_parser().parse_args(shlex.split(line)[3:])
    assert args.height == height_path and args.out == str(tmp_path) and args.engine == "both"
    assert [float(a) for a in args.angles.split(",")] == [75.0, 22.5]
    assert args.techniques == "relief,ppdm" and args.uv_scale == 2.0 and args.surface == "cylinder"
    assert args.shadow == "soft" and args.shading == "emission" and args.steps == 12
    assert args.height_scale == pytest.approx(H)


def test_color_image_option(clean_blender, height_path, tmp_path):
    cs = compare.build_scene(_options(height_path, tmp_path, techniques=("flat",), color_path=height_path))
    assert os.path.samefile(bpy.path.abspath(cs.color_image.filepath), height_path)
    assert not cs.color_image.colorspace_settings.is_data
    tree = cs.objects["flat"].active_material.node_tree
    assert any(n.bl_idname == "ShaderNodeTexImage" and n.image == cs.color_image for n in tree.nodes)


def test_cli_exit_1_when_a_technique_is_unavailable(clean_blender, height_path, tmp_path, monkeypatch, capsys):
    break_technique(monkeypatch, "RELIEF", BumpKitError("RELIEF is switched off for this test"))
    code = cli_main(["compare", height_path, "--out", str(tmp_path), "--angles", "45", "--techniques",
                     "flat,relief", "--resolution", "16", "--samples", "1", "--no-cycles-displacement"])
    assert code == 1
    err = capsys.readouterr().err
    assert "relief" in err and "switched off" in err
    with open(os.path.join(tmp_path, "metrics.json"), encoding="utf-8") as fh:
        techs = [r["technique"] for r in json.load(fh)["results"]]
    assert techs == ["displace", "flat"]
    assert "switched off" in open(os.path.join(tmp_path, "metrics.md"), encoding="utf-8").read()


def test_cone_in_the_comparison(clean_blender, height_path, tmp_path):
    """CONE is a full technique: in the default lists, and rendered closer to the modifier than FLAT."""
    from addon.cli import compare as cli_compare
    from addon.ops import compare as ops_compare

    assert "cone" in compare.TECHNIQUES and "cone" in cli_compare._TECHNIQUES
    assert "cone" in ops_compare._TECHNIQUES
    code = cli_main(["compare", height_path, "--out", str(tmp_path), "--angles", "30", "--techniques",
                     "flat,cone", "--height-scale", str(H), "--resolution", "32", "--samples", "1",
                     "--no-cycles-displacement", "--shadow", "hard"])
    assert code == 0  # a shadow request does not make CONE unavailable (it runs unshadowed)
    with open(os.path.join(tmp_path, "metrics.json"), encoding="utf-8") as fh:
        rows = {r["technique"]: r for r in json.load(fh)["results"]}
    assert list(rows) == ["displace", "flat", "cone"]
    assert os.path.isfile(os.path.join(tmp_path, compare.render_name("cycles", 30, "cone")))
    assert rows["cone"]["psnr"] > rows["flat"]["psnr"] + 1.0, rows
    assert rows["cone"]["ssim"] > rows["flat"]["ssim"]


# ---------------------------------------------------------------------------
# EXACT's cell budget follows the texture
# ---------------------------------------------------------------------------
def _deep_tiles(path, n=128):
    """Tiles with full-length grooves along both axes: a ray down a groove crosses more
    cells than the default 32 at 30 deg before it reaches the groove's floor."""
    yy, xx = np.mgrid[0:n, 0:n]
    mortar = ((yy % 32) < 6) | ((xx % 32) < 6)
    rng = np.random.default_rng(4)
    tiles = 0.5 + 0.5 * rng.random((n // 32 + 1, n // 32 + 1))[yy // 32, xx // 32]
    imageio.write_image(path, np.where(mortar, 0.0, tiles), bits=16, overwrite=True)
    return str(path)


def test_exact_budget_covers_the_lowest_camera(clean_blender, tmp_path, monkeypatch):
    path = _deep_tiles(tmp_path / "deep.png")
    opts = _options(path, tmp_path / "a", angles=(30,), techniques=("exact",), height_scale=0.3,
                    resolution=48, samples=1, shading="EMISSION", cycles_displacement=False)
    cs = compare.build_scene(opts)
    scene_mod = compare.scene
    # The perspective camera sees the plane's far edge lower than its look-at point.
    low = scene_mod.lowest_elevation(cs, opts, 30)
    assert 15.0 < low < 30.0
    # 2 x 2 plane, 128 texels: H / tan(elevation) texels of travel, sqrt(2) cells per texel.
    want = math.ceil(math.sqrt(2) * 0.3 / math.tan(math.radians(low)) / (2 / 128)) + 2
    assert scene_mod.exact_cells(cs.objects["exact"], cs.height_image, opts, low) == want

    def steps():
        return {n.inputs["Steps"].default_value for n in cs.objects["exact"].active_material.node_tree.nodes
                if getattr(n, "node_tree", None) is not None and n.node_tree.get("bumpkit_technique") == "EXACT"}

    assert steps() == {want}  # built for the lowest camera
    # A camera higher up needs fewer cells (floored at --steps); set before its render.
    low_floor = dataclasses.replace(opts, steps=4)
    assert scene_mod.set_exact_cells(cs, low_floor, 30) == want and steps() == {want}
    assert scene_mod.exact_cells(cs.objects["exact"], cs.height_image, low_floor, 80.0) < 10
    bpy.ops.wm.read_factory_settings(use_empty=True)
    good = compare.run_comparison(opts)
    inside = {r["technique"]: float(r["psnr_inside"]) for r in good.document["results"]}
    assert inside["exact"] >= 45.0
    # The same with the old fixed 32 cells leaves the far grooves unfinished.
    monkeypatch.setattr(compare.scene, "exact_cells", lambda obj, image, options, angle=None: 32)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    short = compare.run_comparison(_options(path, tmp_path / "b", angles=(30,), techniques=("exact",),
                                            height_scale=0.3, resolution=48, samples=1, shading="EMISSION",
                                            cycles_displacement=False))
    assert {r["technique"]: float(r["psnr_inside"]) for r in short.document["results"]}["exact"] < inside["exact"] - 10.0


# ---------------------------------------------------------------------------
# EXACT's search where a pixel spans many texels
# ---------------------------------------------------------------------------
def test_exact_search_where_a_pixel_spans_many_texels(clean_blender, tmp_path):
    """Auto's first search step is half the texels a pixel spans; a given step sets Search
    Steps and Walk Cells per camera, and lands as the full walk does but on the rays that clip
    a tall tile's corner; auto's probe keeps a step on smooth relief and drops it on thin walls."""
    path = _deep_tiles(tmp_path / "deep512.png", n=512)
    opts = _options(path, tmp_path / "a", angles=(30,), techniques=("exact",), height_scale=0.3,
                    resolution=48, samples=1, shading="EMISSION", cycles_displacement=False, exact_search=5)
    cs = compare.build_scene(opts)
    sm = compare.scene
    obj, img = cs.objects["exact"], cs.height_image
    per_px = sm.pixel_width(opts) / (2.0 / 512)
    assert 11.0 < per_px < 12.0  # 3 units away, 50 mm lens on 36 mm, 48 px, a 512 map on 2 units
    assert sm.largest_search_cells(obj, img, opts) == int(per_px / 2) == 5
    # 320 px: a pixel spans 1.7 texels of this map, under 2 x MIN_SEARCH_CELLS: off
    assert sm.largest_search_cells(obj, img, dataclasses.replace(opts, resolution=320)) == 0
    low = sm.lowest_elevation(cs, opts, 30)
    assert sm.exact_search_cells(obj, img, dataclasses.replace(opts, exact_search=0), low) == 0
    assert sm.exact_search_cells(obj, img, dataclasses.replace(opts, exact_search=9), low) == 9
    assert cs.exact_search == 5
    cells, search = sm.exact_march_counts(obj, img, opts, low, 5)
    assert search == math.ceil(cells / 5) and cells > 100
    nodes = [n for n in obj.active_material.node_tree.nodes
             if getattr(n, "node_tree", None) is not None and n.node_tree.get("bumpkit_technique") == "EXACT"]
    assert nodes and all(n.inputs["Search Steps"].default_value == search for n in nodes)
    assert all(n.inputs["Walk Cells"].default_value == walk_cells(cells, search) for n in nodes)
    # per camera: Search Steps and Walk Cells follow the scene's step (here 3 cells)
    cs.exact_search = 3
    assert sm.set_exact_cells(cs, opts, 30) == cells
    assert all(n.inputs["Search Steps"].default_value == math.ceil(cells / 3) for n in nodes)
    assert all(n.inputs["Walk Cells"].default_value == walk_cells(cells, math.ceil(cells / 3)) for n in nodes)
    # auto: the probe keeps a step on wide smooth tiles, none on 1-texel walls
    smooth = tmp_path / "smooth512.png"
    rng = np.random.default_rng(3)
    s_, t_ = np.meshgrid(np.arange(512) / 512, np.arange(512) / 512)
    imageio.write_image(str(smooth), 0.5 + 0.25 * np.sin(2 * np.pi * (2 * s_ + rng.random())) *
                        np.cos(2 * np.pi * 3 * t_), bits=16, overwrite=True)
    thin = tmp_path / "thin512.png"
    walls = np.full((512, 512), 0.1)
    walls[rng.integers(0, 512, 50), :] = 1.0
    walls[:, rng.integers(0, 512, 50)] = 0.9
    imageio.write_image(str(thin), walls, bits=16, overwrite=True)
    auto = {}
    for name, p in (("smooth", smooth), ("thin", thin)):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        cs2 = compare.build_scene(dataclasses.replace(opts, height_path=str(p), exact_search=-1, height_scale=0.08))
        auto[name] = cs2.exact_search
    assert auto == {"smooth": 5, "thin": 0}, auto
    bpy.ops.wm.read_factory_settings(use_empty=True)
    searched = compare.run_comparison(opts)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    full = compare.run_comparison(dataclasses.replace(opts, out_dir=str(tmp_path / "b"), exact_search=0))
    row = {name: {r["technique"]: {k: float(r[k]) for k in ("psnr_inside", "render_seconds")}
                  for r in run.document["results"]} for name, run in (("searched", searched), ("full", full))}
    print("exact inside: searched %.2f, full %.2f dB; seconds %.2f / %.2f" % (
        row["searched"]["exact"]["psnr_inside"], row["full"]["exact"]["psnr_inside"],
        row["searched"]["exact"]["render_seconds"], row["full"]["exact"]["render_seconds"]))
    assert row["full"]["exact"]["psnr_inside"] >= 45.0
    # One sample per pixel shows every ray the search sends on: those that clip a tall tile's
    # corner in under one step (5 cells) of travel land on what lies behind it. Measured: 14 of
    # the 605 pixels inside (2.3 %); every other pixel is exactly the Displace plane's.
    ref = compare.read_rgba(str(tmp_path / "a" / "cycles_30_displace.png"))
    for out, most in (("a", 0.05), ("b", 0.0)):
        got = compare.read_rgba(str(tmp_path / out / "cycles_30_exact.png"))
        inside = compare.scoring.inside_mask(got, ref)
        off = np.abs(got - ref)[..., :3].max(axis=-1)[inside] > 0.02
        assert inside.sum() > 400 and off.mean() <= most, (out, off.mean())
    assert "--exact-search off" in (tmp_path / "b" / "metrics.md").read_text()
    assert "--exact-search 5" in (tmp_path / "a" / "metrics.md").read_text()
    assert "searched its descent every 5 cells" in (tmp_path / "a" / "metrics.md").read_text()
    assert "searched its descent" not in (tmp_path / "b" / "metrics.md").read_text()
