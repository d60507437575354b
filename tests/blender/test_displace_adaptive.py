# SPDX-License-Identifier: GPL-3.0-or-later
"""DISPLACE_ADAPTIVE: Cycles adaptive subdivision with material displacement shows the surface
of Blender's Displace modifier (same H, m), diced by the camera.

The reference is the Displace modifier on a copy subdivided to one quad per texel; both render
their world-space position as emission (Cycles, one sample at pixel centres), from 50 degrees
above a 2 x 2 plane. Input made here: smooth waves with a ridge (no texel-sized steps, which
neither mesh resolves the same way).
"""

import bpy
import numpy as np
import pytest

import parallax_harness as ph
from specs import spec

from addon import techniques
from addon.blender import adaptive, compat, materials
from addon.compare import options as compare_options
from addon.core.errors import BumpKitError
from addon.spec import MaterialSpec

H = 0.2
W = 48


def _waves():
    s = (np.arange(W) + 0.5) / W
    S, T = np.meshgrid(s, s)
    h = 0.5 + 0.25 * np.sin(2 * np.pi * S) * np.cos(2 * np.pi * T) + 0.2 * np.exp(-((S - 0.6) / 0.12) ** 2)
    return np.clip(h, 0, 1).astype(np.float32)


def _emit_position(mat):
    """Surface = emission of the world position; the displacement link stays."""
    tree = mat.node_tree
    out = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.is_active_output)
    emit = tree.nodes.new("ShaderNodeEmission")
    tree.links.new(tree.nodes.new("ShaderNodeNewGeometry").outputs["Position"], emit.inputs["Color"])
    tree.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    out.target = "ALL"


def _render(sc, path):
    ph.configure_engine(sc.scene, "CYCLES")
    sc.scene.render.image_settings.file_format = "OPEN_EXR"
    sc.scene.render.image_settings.color_depth = "32"
    sc.scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    from addon.io.imageio import read_image
    return read_image(str(path)).pixels.astype(np.float64)


def test_adaptive_displacement_matches_the_displace_modifier(clean_blender, tmp_path):
    sc = ph.build_plane_scene(elevation_deg=50.0, resolution=(64, 64))
    img, _ = ph.height_image(_waves(), tmp_path)
    truth_obj = materials.add_displace_copy(sc.plane, img, height_scale=H, midlevel=0.5)
    _emit_position(materials.build_material(truth_obj, spec("FLAT", img)))
    mat = materials.build_material(sc.plane, spec("DISPLACE_ADAPTIVE", img, height_scale=H, midlevel=0.5))
    assert mat.displacement_method == "DISPLACEMENT"
    mod = sc.plane.modifiers[adaptive.ADAPTIVE_MODIFIER]
    assert sc.plane.modifiers[-1] == mod and mod.subdivision_type == "SIMPLE"
    if hasattr(mod, "use_adaptive_subdivision"):  # 5.0: no experimental feature set to switch on
        assert mod.use_adaptive_subdivision and mod.adaptive_space == "PIXEL" and mod.adaptive_pixel_size == 1.0
        assert list(mat["bumpkit_experimental_scenes"]) == []
    else:  # pragma: no cover - Blender 4.x
        assert sc.scene.cycles.feature_set == "EXPERIMENTAL"
    _emit_position(mat)
    sc.plane.hide_render = True
    truth = _render(sc, tmp_path / "truth.exr")
    sc.plane.hide_render = False
    truth_obj.hide_render = True
    got = _render(sc, tmp_path / "adaptive.exr")
    mask = (truth[..., 3] > 0.999) & (got[..., 3] > 0.999)
    mask[[0, -1], :] = mask[:, [0, -1]] = False
    assert mask.sum() > 1500
    z_truth, z_got = truth[..., 2][mask], got[..., 2][mask]
    assert np.ptp(z_truth) > 0.5 * H  # the relief is there
    dz = np.abs(z_got - z_truth)
    print("adaptive vs Displace: median |dz|", np.median(dz), "p95", np.percentile(dz, 95), "of H", H)
    assert np.median(dz) < 0.01 * H and np.percentile(dz, 95) < 0.05 * H
    # undisplaced it would be far off: the test can tell
    sc.plane.modifiers.remove(mod)
    flat = _render(sc, tmp_path / "flat_cage.exr")
    both = mask & (flat[..., 3] > 0.999)
    assert np.median(np.abs(flat[..., 2][both] - truth[..., 2][both])) > 0.1 * H


def test_row_options_and_refusals(clean_blender):
    row = techniques.get("DISPLACE_ADAPTIVE")
    assert row.family == techniques.GEOMETRY and row.engines == ("cycles",)
    assert "displace_adaptive" in compare_options.TECHNIQUES
    opts = compare_options.CompareOptions("h.png", "out", engines=("cycles", "eevee"),
                                          techniques=("pom", "displace_adaptive"))
    cols = compare_options.columns(opts)
    assert "displace_adaptive" in cols["cycles"] and "displace_adaptive" not in cols["eevee"]
    img = bpy.data.images.new("h", 4, 4)
    for bad in (0.0, -1.0, float("nan"), 5000.0):
        with pytest.raises(BumpKitError, match="dicing rate"):
            MaterialSpec("DISPLACE_ADAPTIVE", img, dicing_rate=bad).check()
    assert callable(compat.adaptive_subdivision)
