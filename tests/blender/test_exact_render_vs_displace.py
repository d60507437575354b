# SPDX-License-Identifier: GPL-3.0-or-later
"""Cycles renders of the hit UV: the Displace plane itself against EXACT (OSL and node group), POM and RELIEF.

The Displace plane (materials.add_displace_copy, subdivided as the comparison
does) renders its own interpolated UV, which is the UV of the true hit on the
mesh; each marcher renders the UV it lands on. Both go through the same
camera, so the difference is each technique's UV error against the geometry,
pixel for pixel (pixels on the outline or on a jump of the hit UV excluded
and counted).
"""

import bpy
import numpy as np
import pytest

import parallax_harness as ph
from addon.spec import March, MaterialSpec, NormalSource
from addon import compare
from addon.blender import materials, osl
from addon.blender.nodes import exact as exact_nodes
from addon.io import distance_maps
from addon.core import exact as ex
from relief_maps import scanned, terraces

SIZE = 64
H, M = 0.08, 1.0
RES = (96, 72)


def uv_material(name):
    mat = bpy.data.materials.new(name)
    node = mat.node_tree.nodes.new("ShaderNodeUVMap")
    return mat, node.outputs["UV"]


def render_on(info, obj, mat, socket, path, others):
    for o in others:
        o.hide_render = o is not obj
    view = ph.PlaneScene(info.scene, obj, info.camera, info.size, info.uv_repeat, info.resolution)
    return ph.render_emission(view, mat, socket, "CYCLES", path, shading_system=True)


@pytest.mark.parametrize("maker", [scanned, terraces])
@pytest.mark.parametrize("elev", [45.0, 25.0])
def test_exact_lands_where_the_displace_plane_is(clean_blender, tmp_path, maker, elev):
    h = maker(SIZE, 8)
    info = ph.build_plane_scene(elev, resolution=RES)
    image, path = ph.height_image(h, tmp_path)
    levels = compare.scene.subdivision_levels(info.plane.data, SIZE)
    gt = materials.add_displace_copy(info.plane, image, height_scale=H, midlevel=M, subdivisions=levels)
    objs = (info.plane, gt)
    mat, socket = uv_material("truth")
    truth = render_on(info, gt, mat, socket, tmp_path / "displace.exr", objs)

    uv0, view_ts, hit, _ = info.rays()
    ref_uv, _, _ = ex.exact(h, H, M, uv0[hit], view_ts[hit])
    uv = np.full(uv0.shape, np.nan)
    uv[hit] = ref_uv
    valid = hit & ~ph.discontinuity_mask(uv, uv0, hit) & (truth[..., 3] > 0.999)

    pyr = osl.pyramid_file(h, folder=str(tmp_path))
    rows = {}
    frame = NormalSource(tangent_source="ATTRIBUTE")
    for tech in ("EXACT", "EXACT_NODES", "POM", "RELIEF"):
        mat = bpy.data.materials.new(tech)
        if tech == "EXACT":
            spec = MaterialSpec("EXACT", None, height_scale=H, midlevel=M, march=March(steps=128), normal=frame)
            node = osl.add_exact_script_node(mat.node_tree, spec, pyramid=pyr, scene=info.scene)
        elif tech == "EXACT_NODES":
            spec = MaterialSpec("EXACT", image, height_scale=H, midlevel=M, march=March(steps=64), normal=frame)
            cells, layout = distance_maps.ensure_exact_cells(image)
            node = mat.node_tree.nodes.new("ShaderNodeGroup")
            node.node_tree = exact_nodes.ensure_exact_group(spec, cells, layout)
            mat.node_tree.links.new(mat.node_tree.nodes.new("ShaderNodeUVMap").outputs["UV"], node.inputs["UV"])
            node.inputs["Height Scale"].default_value = H
            node.inputs["Midlevel"].default_value = M
        else:
            spec = MaterialSpec(tech, None, height_scale=H, midlevel=M,
                                march=March(steps=32, min_steps=8, refine_steps=6),
                                normal=NormalSource(tangent_source="ATTRIBUTE"))
            node = osl.add_parallax_script_node(mat.node_tree, spec, height_file=path, scene=info.scene)
        out = render_on(info, info.plane, mat, node.outputs["UV"], tmp_path / f"{tech}.exr", objs)
        ok = valid & (out[..., 3] > 0.999)
        err = np.max(np.abs(out[..., :2] - truth[..., :2]), axis=-1)[ok] * SIZE
        rows[tech] = (np.median(err), np.percentile(err, 99), 100 * np.mean(err > 0.1), 100 * np.mean(err > 1.0))
        print(f"{maker.__name__} {elev:.0f} deg {tech}: median {rows[tech][0]:.1e} texel, p99 {rows[tech][1]:.1e}, "
              f"> 0.1 texel {rows[tech][2]:.2f} %, > 1 texel {rows[tech][3]:.2f} % ({ok.sum()} px, "
              f"{int(hit.sum() - ok.sum())} excluded)")
    for tech in ("EXACT", "EXACT_NODES"):
        assert rows[tech][0] < 0.01, rows
        assert rows[tech][3] < 1.0, rows
        # Measured: EXACT's median ~5e-6 texel (float32), POM's and RELIEF's 0.009 to 0.08.
        assert rows[tech][0] < 0.1 * min(rows["POM"][0], rows["RELIEF"][0]), rows
        assert rows[tech][2] <= min(rows["POM"][2], rows["RELIEF"][2]), rows
