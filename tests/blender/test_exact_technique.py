# SPDX-License-Identifier: GPL-3.0-or-later
"""EXACT reaches every view of the technique table: operator, Add menu, OSL, comparison."""

import json
import os

import bpy
import numpy as np
import pytest

import parallax_harness as ph
from relief_maps import scanned, terraces
from addon import techniques
from addon.blender import materials
from addon.cli import main as cli_main
from addon.io import imageio
from addon.ui import menus

H = 0.08


def _plane():
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    return bpy.context.active_object


def test_operator_enum_builds_exact_with_nodes_and_osl(clean_blender, tmp_path):
    items = bpy.ops.bumpkit.setup_material.get_rna_type().properties["technique"].enum_items.keys()
    assert "EXACT" in items
    obj = _plane()
    img, _ = ph.height_image(scanned(32, 1).astype(np.float32), tmp_path)
    assert bpy.ops.bumpkit.setup_material(height_image=img.name, technique="EXACT", height_scale=H,
                                          steps=20) == {"FINISHED"}
    mat = obj.active_material
    assert mat["bumpkit_technique"] == "EXACT"
    node = materials.parallax_node(mat)
    assert node.bl_idname == "ShaderNodeGroup" and node.node_tree["bumpkit_technique"] == "EXACT"
    assert node.inputs["Steps"].default_value == 20
    assert bpy.ops.bumpkit.setup_material(height_image=img.name, technique="EXACT", height_scale=H,
                                          engine="OSL") == {"FINISHED"}
    node = materials.parallax_node(obj.active_material)
    assert node.bl_idname == "ShaderNodeScript"
    assert {"UV", "Depth", "Normal", "Mask", "Shadow"} <= set(node.outputs.keys())
    assert bpy.context.scene.cycles.shading_system


def test_add_menu_offers_exact(clean_blender, tmp_path):
    assert "EXACT" in [k for k, *_ in menus.KINDS]
    img, _ = ph.height_image(terraces(16, 1).astype(np.float32), tmp_path)
    g = menus.build_group("EXACT", img)
    assert g["bumpkit_technique"] == "EXACT"
    assert menus.build_group("EXACT", img) == g  # reused
    assert techniques.get("exact").key in techniques.keys(compared=True)


def test_compare_renders_exact(clean_blender, tmp_path):
    hp = tmp_path / "terraces.png"
    imageio.write_image(str(hp), terraces(32, 2), bits=16, overwrite=True)
    out = tmp_path / "cmp"
    code = cli_main(["compare", str(hp), "--out", str(out), "--engine", "cycles", "--angles", "45",
                     "--techniques", "pom,exact", "--shading", "emission", "--height-scale", str(H),
                     "--resolution", "48", "--samples", "2", "--steps", "64"])
    assert code == 0
    with open(os.path.join(out, "metrics.json"), encoding="utf-8") as fh:
        rows = {r["technique"]: r for r in json.load(fh)["results"]}
    assert {"exact", "pom", "displace"} <= set(rows)
    print({k: (r["psnr"], r.get("psnr_inside")) for k, r in rows.items()})
    assert float(rows["exact"]["psnr"]) > float(rows["pom"]["psnr"]) - 0.5


def test_operator_passes_finish_cells_and_step_texels(clean_blender, tmp_path):
    obj = _plane()
    img, _ = ph.height_image(terraces(16, 4).astype(np.float32), tmp_path)
    assert bpy.ops.bumpkit.setup_material(height_image=img.name, technique="PPDM", height_scale=H, steps=8,
                                          finish_cells=10) == {"FINISHED"}
    assert materials.parallax_node(obj.active_material).inputs["Finish Cells"].default_value == 10
    assert bpy.ops.bumpkit.setup_material(height_image=img.name, technique="POM", height_scale=H,
                                          step_texels=0.5) == {"FINISHED"}
    assert materials.parallax_node(obj.active_material).inputs["Step Texels"].default_value == pytest.approx(0.5)
    assert bpy.ops.bumpkit.setup_material(height_image=img.name, technique="EXACT", height_scale=H, steps=40,
                                          search_steps=8) == {"FINISHED"}
    node = materials.parallax_node(obj.active_material)
    assert node.inputs["Search Steps"].default_value == 8 and node.inputs["Walk Cells"].default_value == 8
    # options a technique does not use stay off
    assert bpy.ops.bumpkit.setup_material(height_image=img.name, technique="CONE", height_scale=H,
                                          step_texels=0.5, finish_cells=3, search_steps=4) == {"FINISHED"}
    assert "Search Steps" not in materials.parallax_node(obj.active_material).inputs


def test_lit_material_with_many_cells_compiles_in_cycles(clean_blender, tmp_path):
    """The whole lit material (colour, facet normal, BSDF) with 96 cells fits Cycles' SVM stack:
    a shader that does not renders black or pink; here it renders like POM under the same sun."""
    sc = ph.build_plane_scene(35.0, resolution=(32, 32))
    img, _ = ph.height_image(scanned(32, 2).astype(np.float32), tmp_path)
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sc.scene.collection.objects.link(sun)
    sc.scene.render.engine = "CYCLES"
    sc.scene.cycles.samples = 4
    sc.scene.render.image_settings.file_format = "OPEN_EXR"
    shots = {}
    for tech, steps in (("POM", 64), ("EXACT", 96)):
        sc.plane.data.materials.clear()
        materials.build_material(sc.plane, materials_spec(tech, img, steps))
        sc.scene.render.filepath = str(tmp_path / f"{tech}.exr")
        bpy.ops.render.render(write_still=True)
        shots[tech] = imageio.read_image(str(tmp_path / f"{tech}.exr")).pixels[..., :3]
    on = shots["POM"].sum(axis=-1) > 0.05
    assert on.mean() > 0.3
    diff = np.abs(shots["EXACT"] - shots["POM"])[on]
    print("lit EXACT vs POM mean abs diff %.4f" % diff.mean())
    assert diff.mean() < 0.05


def materials_spec(tech, img, steps):
    from addon.spec import March, MaterialSpec

    return MaterialSpec(tech, img, height_scale=H, march=March(steps=steps, min_steps=16))
