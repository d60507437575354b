# SPDX-License-Identifier: GPL-3.0-or-later
"""One technique node per engine output (addon/blender/engines.py) and the AUTO engine.

Cycles' output of a marching material reads each height sample once (Linear,
exact in Cycles) or runs the OSL script; Eevee's keeps the four Closest reads,
always as node groups. The Cycles output still lands on the numpy reference.
"""

import bpy
import numpy as np
import pytest

import parallax_harness as ph
from specs import spec
from addon.blender import engines, materials, osl
from addon.spec import March

H, M = 0.15, 1.0
STEPS, MIN_STEPS, REFINE = 16, 4, 5


def _height():
    """Ridges plus a carved square and a thin wall (depth steps a march can miss)."""
    yy, xx = np.mgrid[0:32, 0:32] / 32.0
    h = 0.55 + 0.4 * np.sin(2 * np.pi * xx * 3) * np.sin(2 * np.pi * yy)
    h[6:14, 18:26] = 0.05
    h[:, 4] = 1.0
    return np.clip(h, 0.0, 1.0).astype(np.float32)


def _reads(tree):
    """{interpolation: Image Texture nodes} in ``tree`` and its nested groups (each instance counted)."""
    out = {}
    for node in tree.nodes:
        if node.bl_idname == "ShaderNodeTexImage":
            out[node.interpolation] = out.get(node.interpolation, 0) + 1
        elif node.bl_idname == "ShaderNodeGroup" and node.node_tree is not None:
            for k, v in _reads(node.node_tree).items():
                out[k] = out.get(k, 0) + v
    return out


def _outputs(mat):
    return sorted(n.target for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial")


@pytest.mark.parametrize("technique", ["PARALLAX", "RELIEF", "POM"])
def test_cycles_node_reads_linear_eevee_node_exact(clean_blender, tmp_path, technique):
    sc = ph.build_plane_scene(elevation_deg=45.0, resolution=(8, 8))
    img, _ = ph.height_image(_height(), tmp_path)
    mat = materials.build_material(sc.plane, spec(technique, img, steps=STEPS, min_steps=MIN_STEPS,
                                                  refine_steps=REFINE))
    assert _outputs(mat) == ["CYCLES", "EEVEE"]
    cyc, eev = materials.parallax_node(mat, "CYCLES"), materials.parallax_node(mat, "EEVEE")
    assert cyc != eev and cyc.node_tree is not eev.node_tree
    r_c, r_e = _reads(cyc.node_tree), _reads(eev.node_tree)
    # Cycles: no Closest read at all; Eevee: only Closest reads, four per Linear read of Cycles.
    assert r_c.get("Closest", 0) == 0 and r_c["Linear"] > 0, r_c
    assert r_e.get("Linear", 0) == 0 and r_e["Closest"] == 4 * r_c["Linear"], (r_c, r_e)
    # Each output is wired to its own node: the Cycles BSDF never sees the Eevee node and back.
    for out in (n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"):
        want = cyc if out.target == "CYCLES" else eev
        bsdf = out.inputs["Surface"].links[0].from_node
        assert bsdf.inputs["Normal"].links[0].from_node == want


def test_linear_sampling_keeps_one_node(clean_blender, tmp_path):
    sc = ph.build_plane_scene(elevation_deg=45.0, resolution=(8, 8))
    img, _ = ph.height_image(_height(), tmp_path)
    mat = materials.build_material(sc.plane, spec("POM", img, sampling="LINEAR"))
    assert _outputs(mat) == ["ALL"]
    assert materials.parallax_node(mat, "EEVEE") == materials.parallax_node(mat, "CYCLES")


@pytest.mark.parametrize("technique,elevation", [("POM", 45.0), ("POM", 20.0), ("RELIEF", 45.0),
                                                 ("RELIEF", 20.0), ("PARALLAX", 45.0)])
def test_cycles_output_matches_reference(clean_blender, tmp_path, technique, elevation):
    """The material's own Cycles node (one Linear read per sample) against raymarch.march."""
    hgt = _height()
    sc = ph.build_plane_scene(elevation_deg=elevation, resolution=(48, 48))
    img, _ = ph.height_image(hgt, tmp_path)
    mat = materials.build_material(sc.plane, spec(technique, img, height_scale=H, midlevel=M, steps=STEPS,
                                                  min_steps=MIN_STEPS, refine_steps=REFINE,
                                                  tangent_source="ATTRIBUTE"))
    node = materials.parallax_node(mat, "CYCLES")
    assert "exact" not in node.node_tree.name
    out = ph.render_emission(sc, mat, node.outputs["UV"], "CYCLES", tmp_path / "uv.exr")
    ref = ph.reference(sc, technique, hgt, H, M, steps=STEPS, min_steps=MIN_STEPS, refine_steps=REFINE)
    ref.valid &= out[..., 3] > 0.999
    st = ph.compare_uv(out, ref)
    assert st["valid"] > 0.6 * np.count_nonzero(out[..., 3] > 0.999), st
    assert st["median"] < 1e-4 and st["p99"] < 1e-3 and st["max"] < 0.01, {k: v for k, v in st.items()
                                                                           if k != "error"}


def _auto(sc, technique, img, **kw):
    mat = materials.build_material(sc.plane, spec(technique, img, **kw).with_(
        march=March(engine="AUTO", steps=8, min_steps=4, refine_steps=3)))
    return mat["bumpkit_engine"], mat


def test_auto_engine_follows_the_scene_without_switching_it(clean_blender, tmp_path):
    sc = ph.build_plane_scene(elevation_deg=45.0, resolution=(8, 8))
    img, _ = ph.height_image(_height(), tmp_path)
    scene = sc.scene
    # SVM (the default): node groups everywhere, and the scene stays SVM.
    ph.configure_engine(scene, "CYCLES", shading_system=False)
    for tech in ("PARALLAX", "RELIEF", "POM", "PPDM", "CONE"):
        assert _auto(sc, tech, img)[0] == "NODES", tech
    assert not scene.cycles.shading_system
    # OSL on the CPU: the script for every technique with an OSL branch (node groups would run
    # through OSL too), CONE's included.
    ph.configure_engine(scene, "CYCLES", shading_system=True)
    scene.cycles.device = "CPU"
    got = {tech: _auto(sc, tech, img)[0] for tech in ("PARALLAX", "PARALLAX_LIMITED", "RELIEF", "POM", "PPDM", "CONE")}
    assert got == {"PARALLAX": "OSL", "PARALLAX_LIMITED": "OSL", "RELIEF": "OSL", "POM": "OSL",
                   "PPDM": "OSL", "CONE": "OSL"}
    engine, mat = _auto(sc, "CONE", img)
    node = materials.parallax_node(mat, "CYCLES")
    assert node.bl_idname == "ShaderNodeScript" and node.script.name.startswith(osl.CONE_SHADER)
    assert node.inputs["Refine Steps"].default_value == 0  # CONE has no refinement option: as its groups
    assert materials.parallax_node(mat, "EEVEE").bl_idname == "ShaderNodeGroup"
    engine, mat = _auto(sc, "POM", img)
    assert materials.parallax_node(mat, "CYCLES").bl_idname == "ShaderNodeScript"
    eev = materials.parallax_node(mat, "EEVEE")
    assert eev.bl_idname == "ShaderNodeGroup" and "exact" in eev.node_tree.name  # Eevee cannot run OSL
    # A GPU device: node groups (OSL runs on the CPU).
    scene.cycles.device = "GPU"
    assert _auto(sc, "POM", img)[0] == "NODES"
    # Eevee: node groups.
    scene.render.engine = ph.eevee_engine()
    assert _auto(sc, "RELIEF", img)[0] == "NODES"


def test_auto_engine_without_a_scene_or_with_a_normal_map(clean_blender):
    from addon.spec import Lighting, MaterialSpec, NormalSource, Shadow

    osl_scene = bpy.context.scene
    osl.enable_osl(osl_scene)
    plain = MaterialSpec("POM", None, march=March(engine="AUTO"))
    assert engines.auto_engine(plain, osl_scene) == "OSL"
    assert engines.auto_engine(plain, None) == "NODES"  # no scene: nothing renders with OSL
    # What only the node groups have keeps the node groups, OSL scene or not.
    for spec in (plain.with_(normal=NormalSource(normal_image=object())),
                 plain.with_(shadow=Shadow("DISC")),
                 plain.with_(lighting=Lighting(occlusion="HEIGHT"))):
        assert engines.auto_engine(spec, osl_scene) == "NODES"


def test_operator_auto_reports_instead_of_switching(clean_blender, tmp_path):
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    obj = bpy.context.active_object
    img, _ = ph.height_image(_height(), tmp_path)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.shading_system = False
    assert bpy.ops.bumpkit.setup_material(height_image=img.name, technique="POM", engine="AUTO") == {"FINISHED"}
    assert obj.active_material["bumpkit_engine"] == "NODES"
    assert not scene.cycles.shading_system
    # PARALLAX has no measured OSL gain: no hint either way, node groups.
    assert bpy.ops.bumpkit.setup_material(height_image=img.name, technique="PARALLAX", engine="AUTO") == {"FINISHED"}
    assert obj.active_material["bumpkit_engine"] == "NODES" and not scene.cycles.shading_system
    scene.cycles.shading_system = True
    scene.cycles.device = "CPU"
    assert bpy.ops.bumpkit.setup_material(height_image=img.name, technique="RELIEF", engine="AUTO") == {"FINISHED"}
    assert obj.active_material["bumpkit_engine"] == "OSL"
    assert materials.parallax_node(obj.active_material).bl_idname == "ShaderNodeScript"


def test_operator_warns_of_heights_outside_the_unit_range(clean_blender, tmp_path, capfd):
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    img, _ = ph.height_image((_height() * 3.0 - 1.0).astype(np.float32), tmp_path)  # a float image, -1 .. 2
    lo, hi = float(np.min(_height() * 3.0 - 1.0)), float(np.max(_height() * 3.0 - 1.0))
    capfd.readouterr()
    assert bpy.ops.bumpkit.setup_material(height_image=img.name, technique="POM", height_scale=0.1,
                                          midlevel=1.0) == {"FINISHED"}
    out = "".join(capfd.readouterr())
    assert "outside [0, 1]" in out and f"Height Scale {0.1 * (hi - lo):.4g}" in out, out
    # In range (the plain map): no warning.
    img2, _ = ph.height_image(_height(), tmp_path, name="plain.exr")
    assert bpy.ops.bumpkit.setup_material(height_image=img2.name, technique="POM") == {"FINISHED"}
    assert "outside [0, 1]" not in "".join(capfd.readouterr())
