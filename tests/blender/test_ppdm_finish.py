# SPDX-License-Identifier: GPL-3.0-or-later
"""PPDM's exact finish in the node group (March.finish_cells) against core.sphere_trace(finish_cells=...).

The sphere trace stops on the voxelised relief; the finish restarts two slices
above and traverses the Displace surface's cells (core/exact.py), so the hit
lands on the triangles rather than on the voxels. Rendered in Cycles on
generated maps (sharp terraces, thin walls), compared per pixel with the
reference along the same camera rays, and against the plain trace.
"""

import bpy
import numpy as np
import pytest

import parallax_harness as ph
from relief_maps import terraces, walls
from specs import spec
from addon.blender import materials
from addon.blender.images import image_to_array
from addon.blender.nodes import ppdm
from addon.core.errors import BumpKitError
from addon.core.sphere_trace import sphere_trace
from addon.io import distance_maps
from addon.spec import March

H, SIZE, SLICES, STEPS, FINISH = 0.12, 32, 16, 16, 24


def reference(sc, atlas, layout, height, finish_cells, refine_steps=0):
    uv0, v, hit, _ = sc.rays()
    a = image_to_array(atlas)[:, :, 0]
    uv = np.full(uv0.shape, np.nan)
    idx = hit.ravel()
    u, _, _ = sphere_trace(a, layout, H, 1.0, uv0.reshape(-1, 2)[idx], v.reshape(-1, 3)[idx], STEPS,
                           height=height, refine_steps=refine_steps, finish_cells=finish_cells)
    uv.reshape(-1, 2)[idx] = u
    valid = ~ph.discontinuity_mask(uv, uv0, hit) & hit
    return ph.Reference(uv, np.zeros(hit.shape), np.ones(hit.shape), uv0, hit, valid)


def render(sc, img, atlas, layout, tmp_path, finish_cells, tag):
    cells = distance_maps.ensure_exact_cells(img) if finish_cells else None
    s = spec("PPDM", img, tangent_source="ATTRIBUTE").with_(
        march=March(steps=STEPS, refine_steps=6, finish_cells=finish_cells))
    g = ppdm.ensure_ppdm_group(s, atlas, layout, cells=cells)
    mat = bpy.data.materials.new(tag)
    nt = mat.node_tree
    gn = nt.nodes.new("ShaderNodeGroup")
    gn.node_tree = g
    gn.inputs["Height Scale"].default_value = H
    nt.links.new(nt.nodes.new("ShaderNodeUVMap").outputs["UV"], gn.inputs["UV"])
    return ph.render_emission(sc, mat, gn.outputs["UV"], "CYCLES", tmp_path / f"{tag}.exr"), g


@pytest.mark.parametrize("maker,elev", [(terraces, 40.0), (walls, 20.0)])
def test_finish_matches_the_reference_and_lands_on_the_triangles(clean_blender, tmp_path, maker, elev):
    height = maker(SIZE, 9).astype(np.float32)
    sc = ph.build_plane_scene(elevation_deg=elev, resolution=(48, 40))
    img, _ = ph.height_image(height, tmp_path)
    atlas, layout = distance_maps.ensure_distance_atlas(img, slices=SLICES)
    out, g = render(sc, img, atlas, layout, tmp_path, FINISH, "finish")
    assert "Finish Cells" in g.interface.items_tree and "finish" in g.name
    ref = reference(sc, atlas, layout, height, FINISH)
    ref.valid &= out[..., 3] > 0.999
    err = np.linalg.norm(out[..., :2] - ref.uv, axis=-1)[ref.valid] * SIZE
    plain = reference(sc, atlas, layout, height, 0, refine_steps=6)
    moved = np.linalg.norm(plain.uv - ref.uv, axis=-1)[ref.valid] * SIZE
    print(maker.__name__, elev, "finish vs reference median %.2e p99 %.2e texel; bisection differs by > 0.1 texel "
          "on %.1f %%" % (np.median(err), np.percentile(err, 99), 100 * np.mean(moved > 0.1)))
    assert ref.valid.sum() > 300
    assert np.median(err) < 2e-3 and np.mean(err > 0.05) < 0.02, (np.median(err), np.mean(err > 0.05))
    assert np.mean(moved > 0.1) > 0.01  # the finish changes the answer: the test can tell them apart


def test_material_with_finish_and_refusals(clean_blender, tmp_path):
    sc = ph.build_plane_scene(elevation_deg=45.0, resolution=(16, 16))
    img, _ = ph.height_image(terraces(16, 1).astype(np.float32), tmp_path)
    base = spec("PPDM", img, steps=8)
    mat = materials.build_material(sc.plane, base.with_(march=March(steps=8, finish_cells=12)))
    node = materials.parallax_node(mat)
    assert node.inputs["Finish Cells"].default_value == 12 and mat["bumpkit_exact_cells"]
    pom = spec("POM", img)
    with pytest.raises(BumpKitError, match="no exact finish"):
        pom.with_(march=March(finish_cells=4)).check()
    atlas, layout = distance_maps.ensure_distance_atlas(img)
    with pytest.raises(ppdm.PPDMOptionError, match="cell image"):
        ppdm.ensure_ppdm_group(base.with_(march=March(finish_cells=4)), atlas, layout)
