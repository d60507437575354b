# SPDX-License-Identifier: GPL-3.0-or-later
"""The EXACT node group (nodes/exact.py) against core/exact.py per pixel, in Cycles and Eevee.

The reference is :func:`addon.core.exact.intersect` on the same grid (the
Displace surface of the height, one quad per texel) with the plain DDA
(``levels=0``) and the group's cell budget (``max_cells = Steps``), marched
along the camera rays of the test scene (tests/support/parallax_harness.py).
Pixels off the plane and on depth discontinuities are left out.
"""

from dataclasses import replace

import numpy as np
import pytest

import bpy
import parallax_harness as ph
from relief_maps import noise, scanned, terraces, walls
import specs
from specs import spec
from addon.blender import materials
from addon.blender.nodes import common, exact as exn
from addon.core import exact as ex
from addon.core import raymarch as rm
from addon.io import distance_maps

H, M = 0.12, 1.0
SIZE = 32
RES = (48, 40)


def reference(scene, height, wrap, steps, midlevel=M, split=True, search=0):
    uv0, view_ts, hit, _ = scene.rays()
    h, w = hit.shape
    uv = np.full((h, w, 2), np.nan)
    depth = np.full((h, w), np.nan)
    idx = hit.ravel()
    # The plane's cells split as Blender splits them (the group's fold from the frame's lengths).
    grid = ex.displace_grid(height, None, wrap)
    if split:
        grid = ex.blender_split(grid, H, (scene.S[0], scene.T[1]))
    u0, v = uv0.reshape(-1, 2)[idx], view_ts.reshape(-1, 3)[idx]
    if search:
        start = ex.search_start(grid, H, midlevel, u0, v, search)
        tau, _ = ex.intersect(grid, H, midlevel, u0, v, levels=0, tau_start=start,
                              max_cells=ex.walk_cells(steps, search))
    else:
        tau, _ = ex.intersect(grid, H, midlevel, u0, v, levels=0, max_cells=steps)
    z = (1.0 - midlevel) * H - tau
    uv.reshape(-1, 2)[idx] = rm.ray_uv(u0, v, z)
    depth.reshape(-1)[idx] = -z
    valid = ~ph.discontinuity_mask(uv, uv0, hit) & hit
    return ph.Reference(uv, depth, np.ones((h, w)), uv0, hit, valid)


def group_material(scene, height, tmp_path, wrap="REPEAT", steps=48, loop=None, sampling="EXACT", midlevel=M,
                   search=0):
    img, _ = ph.height_image(height, tmp_path)
    cells, layout = distance_maps.ensure_exact_cells(img, wrap=wrap.lower())
    sp = spec("EXACT", img, steps=steps, wrap=wrap, loop=loop, sampling=sampling, tangent_source="ATTRIBUTE")
    sp = sp.with_(march=replace(sp.march, search_steps=search))
    g = exn.ensure_exact_group(sp, cells, layout)
    mat, node = specs.group_material(g, {"Height Scale": H, "Midlevel": midlevel}, "exact test")
    return mat, node, g


def errors(out, ref):
    ref.valid &= out[..., 3] > 0.999
    err = np.linalg.norm(out[..., :2] - ref.uv, axis=-1)[ref.valid] * SIZE  # in texels
    return err


@pytest.mark.parametrize("elev", [45.0, 20.0])
@pytest.mark.parametrize("maker,wrap,tiling,m", [(scanned, "REPEAT", 1, M), (terraces, "REPEAT", 2, M),
                                                 (walls, "CLAMP", 1, M), (scanned, "REPEAT", 3, 0.5)])
def test_cycles_group_matches_the_reference(clean_blender, tmp_path, elev, maker, wrap, tiling, m):
    height = maker(SIZE, 4)
    scene = ph.build_plane_scene(elev, resolution=RES, uv_repeat=(tiling, tiling))
    steps = 48 * tiling
    mat, node, _ = group_material(scene, height, tmp_path, wrap, steps=steps, midlevel=m)
    out = ph.render_emission(scene, mat, node.outputs["UV"], "CYCLES", tmp_path / "uv.exr")
    ref = reference(scene, height, wrap.lower(), steps, m)
    err = errors(out, ref)
    ph.save_preview(tmp_path / "exact_nodes.png", np.repeat(np.clip(out[..., :1] % 1, 0, 1), 3, axis=2))
    print(maker.__name__, wrap, tiling, m, elev, "valid", err.size, "median %.2e p99 %.2e max %.2e texel"
          % (np.median(err), np.percentile(err, 99), err.max()))
    assert err.size > 300
    # float32 node arithmetic and Cycles' sample jitter (as the OSL shader's bounds).
    assert np.median(err) < 2e-3 * tiling, np.median(err)
    assert np.mean(err > 0.05) < 0.02, np.mean(err > 0.05)
    mat2, node2, _ = group_material(scene, height, tmp_path, wrap, steps=steps, midlevel=m)
    depth = ph.render_emission(scene, mat2, node2.outputs["Depth"], "CYCLES", tmp_path / "d.exr")
    d_err = np.abs(depth[..., 0] - ref.depth)[ref.valid]
    assert np.median(d_err) < H * 1e-3


def test_cycles_group_splits_folded_quads_as_blender(clean_blender, tmp_path):
    """White noise tiled 4 times: 7.7 % of the cells fold (core/exact.Grid.flips) and the group,
    taking the fold from its frame's lengths, splits them on the other diagonal as the reference."""
    height = noise(SIZE, 4)
    scene = ph.build_plane_scene(35.0, resolution=RES, uv_repeat=(4, 4))
    assert ex.split_flips(ex.displace_grid(height), H, (scene.S[0], scene.T[1])).mean() > 0.05
    mat, node, _ = group_material(scene, height, tmp_path, steps=192)
    out = ph.render_emission(scene, mat, node.outputs["UV"], "CYCLES", tmp_path / "uv.exr")
    ref = reference(scene, height, "repeat", 192)
    err = errors(out, ref)
    plain = reference(scene, height, "repeat", 192, split=False)
    plain.valid = ref.valid.copy()
    off = np.linalg.norm(out[..., :2] - plain.uv, axis=-1)[plain.valid] * SIZE
    print("split: median %.2e, over 0.05 %.4f; UV diagonal: over 0.05 %.4f"
          % (np.median(err), np.mean(err > 0.05), np.mean(off > 0.05)))
    assert err.size > 300
    assert np.median(err) < 8e-3, np.median(err)
    assert np.mean(err > 0.05) < 0.02, np.mean(err > 0.05)
    assert np.mean(off > 0.05) > 2 * np.mean(err > 0.05) + 0.01


def test_eevee_group_matches_the_reference(clean_blender, tmp_path, no_aniso):
    height = scanned(SIZE, 5)
    scene = ph.build_plane_scene(25.0, resolution=RES)
    mat, node, _ = group_material(scene, height, tmp_path, steps=48)
    out = ph.render_emission(scene, mat, node.outputs["UV"], ph.eevee_engine(), tmp_path / "uv.exr", offset=1.0)
    ref = reference(scene, height, "repeat", 48)
    err = errors(out, ref)
    print("eevee median %.2e p99 %.2e texel" % (np.median(err), np.percentile(err, 99)))
    assert err.size > 300
    # Eevee renders half floats: ulp 2^-10 of a UV in [1, 2) = 0.03 texel of 32.
    assert np.median(err) < 0.03, np.median(err)
    assert np.mean(err > 0.1) < 0.03, np.mean(err > 0.1)


def test_a_small_cell_budget_stops_above_the_surface_like_the_reference(clean_blender, tmp_path):
    height = walls(SIZE, 2)
    scene = ph.build_plane_scene(20.0, resolution=(32, 24))
    mat, node, _ = group_material(scene, height, tmp_path, steps=3)
    out = ph.render_emission(scene, mat, node.outputs["UV"], "CYCLES", tmp_path / "uv.exr")
    ref = reference(scene, height, "repeat", 3)
    full = reference(scene, height, "repeat", 200)
    err = errors(out, ref)
    assert np.median(err) < 2e-3
    # the budget matters: the full traversal lands elsewhere on many pixels
    moved = np.linalg.norm(full.uv - ref.uv, axis=-1)[ref.valid] * SIZE
    assert np.mean(moved > 0.5) > 0.2


def test_unrolled_equals_repeat_zone(clean_blender, tmp_path):
    height = terraces(SIZE, 3)
    scene = ph.build_plane_scene(30.0, resolution=(32, 24))
    a_mat, a_node, ga = group_material(scene, height, tmp_path, steps=24, loop="REPEAT")
    a = ph.render_emission(scene, a_mat, a_node.outputs["UV"], "CYCLES", tmp_path / "a.exr")
    b_mat, b_node, gb = group_material(scene, height, tmp_path, steps=24, loop="UNROLLED")
    b = ph.render_emission(scene, b_mat, b_node.outputs["UV"], "CYCLES", tmp_path / "b.exr")
    cov = (a[..., 3] > 0.999) & (b[..., 3] > 0.999)
    assert cov.sum() > 300
    assert np.max(np.abs(a[..., :2] - b[..., :2])[cov]) < 1e-5
    zones = [n for n in ga.nodes if n.bl_idname == "GeometryNodeRepeatInput"]
    assert len(zones) == 1 and zones[0].inputs["Iterations"].links[0].from_node.bl_idname == "NodeGroupInput"
    print("nodes: repeat", exn.march.count_nodes(ga), "unrolled 24", exn.march.count_nodes(gb))


@pytest.mark.parametrize("loop", ["REPEAT", "UNROLLED"])
def test_searched_walk_matches_the_reference(clean_blender, tmp_path, loop):
    """Search Steps (core.exact.search_start, then a walk of walk_cells): the group lands where
    the reference's searched walk lands, pixel for pixel, on a map whose thin walls the search
    skips for some rays; where it differs from the plain walk, the hit is later along the ray."""
    height = walls(SIZE, 6)
    scene = ph.build_plane_scene(25.0, resolution=RES, uv_repeat=(2, 2))
    steps, search = 96, 8
    mat, node, g = group_material(scene, height, tmp_path, steps=steps, loop=loop, search=search)
    assert node.inputs["Walk Cells"].default_value == ex.walk_cells(steps, search) == 15
    out = ph.render_emission(scene, mat, node.outputs["UV"], "CYCLES", tmp_path / "uv.exr")
    ref = reference(scene, height, "repeat", steps, search=search)
    plain = reference(scene, height, "repeat", steps)
    err = errors(out, ref)
    moved = np.linalg.norm(plain.uv - ref.uv, axis=-1)[ref.valid] * SIZE
    print(loop, "searched: median %.2e, over 0.05 %.4f; the plain walk lands elsewhere on %.3f"
          % (np.median(err), np.mean(err > 0.05), np.mean(moved > 0.05)))
    assert err.size > 300
    assert np.median(err) < 4e-3, np.median(err)
    assert np.mean(err > 0.05) < 0.02, np.mean(err > 0.05)
    # The test can tell a search from none: the reference's searched walk misses walls here.
    assert np.mean(moved > 0.05) > 2 * np.mean(err > 0.05) + 0.01
    if loop == "REPEAT":
        zones = [n for n in g.nodes if n.bl_idname == "GeometryNodeRepeatInput"]
        assert len(zones) == 2
        for z in zones:
            assert z.inputs["Iterations"].links[0].from_node.bl_idname == "NodeGroupInput"


def test_material_and_cell_cache(clean_blender, tmp_path):
    """build_material makes EXACT from the table row; the cell image is reused while the height is the same."""
    height = scanned(SIZE, 6)
    scene = ph.build_plane_scene(45.0, resolution=(16, 16))
    img, _ = ph.height_image(height, tmp_path)
    mat = materials.build_material(scene.plane, spec("EXACT", img, height_scale=H, steps=40))
    assert mat["bumpkit_technique"] == "EXACT"
    cells = bpy.data.images[mat["bumpkit_exact_cells"]]
    again, layout = distance_maps.ensure_exact_cells(img)
    assert again == cells and layout["gather_size"] == [SIZE, SIZE]
    px = np.empty(len(cells.pixels), np.float32)
    cells.pixels.foreach_get(px)
    quads = px.reshape(SIZE, SIZE, 4)[::-1]  # Blender rows bottom up -> file order
    np.testing.assert_allclose(quads, ex.gather_cells(ex.displace_grid(height)), atol=1e-6)
    node = materials.parallax_node(mat)
    assert node.inputs["Steps"].default_value == 40
    # Self-shadowing from the exact hit is built in the node groups (its OSL shader has none).
    shadowed = materials.parallax_node(materials.build_material(scene.plane, spec("EXACT", img, shadow="HARD")))
    assert "Light Direction" in shadowed.inputs and "shadow-hard" in shadowed.node_tree.name
    with pytest.raises(Exception, match="node groups"):
        materials.build_material(scene.plane, spec("EXACT", img, shadow="HARD", use_osl=True))


@pytest.mark.parametrize("tiling", [1, 2])
def test_normal_is_the_hit_triangles_face_normal(clean_blender, tmp_path, tiling):
    height = scanned(SIZE, 8)
    scene = ph.build_plane_scene(35.0, resolution=RES, uv_repeat=(tiling, tiling))
    mat, node, _ = group_material(scene, height, tmp_path, steps=64 * tiling)
    out = ph.render_emission(scene, mat, node.outputs["Normal"], "CYCLES", tmp_path / "n.exr")
    ref = reference(scene, height, "repeat", 64 * tiling)
    ref.valid &= out[..., 3] > 0.999
    gs, gt = ex.facet_slopes(ex.displace_grid(height), ref.uv[..., 0][ref.valid], ref.uv[..., 1][ref.valid])
    S, T = 2.0 / tiling, 2.0 / tiling  # the plane's object units per UV unit
    n = np.stack([-H * gs * T, -H * gt * S, np.full(gs.shape, S * T)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip(np.sum(n * out[..., :3][ref.valid], axis=-1), -1, 1)))
    print("normal error median %.3f deg, p99 %.3f deg" % (np.median(angle), np.percentile(angle, 99)))
    assert ref.valid.sum() > 300
    # pixels whose sample lands on a neighbouring triangle (jitter next to an edge) show its normal
    assert np.median(angle) < 0.05 and np.mean(angle > 1.0) < 0.05


@pytest.mark.parametrize("maker, steps, light", [(terraces, 24, (0.8, -0.3, 0.5)), (walls, 24, (0.8, -0.3, 0.5)),
                                                 (walls, 3, (0.8, -0.3, 0.5)), (walls, 24, (0.6, 0.6, 0.5))])
def test_disc_shadow_from_the_exact_hit(clean_blender, tmp_path, maker, steps, light):
    """EXACT's sun-disc shadow: core/sunlight.sun_shadow from the reference's exact hits, on the
    Displace grid's triangles (the bilinear relief would shadow the hits on thin walls' sides),
    walking the cells; with 3 steps most rays cross more cells than steps and take steps of at
    least D (core/sunlight.grid_horizon); a sun along the cells' diagonal (its crossing's
    denominator 0)."""
    from addon.core import exact as core_exact
    from addon.core import sunlight
    from addon.spec import Shadow

    height = maker(SIZE, 6)
    scene = ph.build_plane_scene(40.0, resolution=RES)
    img, _ = ph.height_image(height, tmp_path)
    cells, layout = distance_maps.ensure_exact_cells(img, wrap="repeat")
    angle = 0.15
    sp = spec("EXACT", img, steps=64, tangent_source="ATTRIBUTE").with_(shadow=Shadow("DISC", steps=steps,
                                                                                      sun_angle=angle))
    g = exn.ensure_exact_group(sp, cells, layout)
    light = np.array(light) / np.linalg.norm(light)
    mat, node = specs.group_material(g, {"Height Scale": H, "Midlevel": M, "Light Direction": tuple(light),
                                         "Shadow Steps": steps, "Sun Angle": angle}, "exact shadow")
    out = ph.render_emission(scene, mat, node.outputs["Shadow"], "CYCLES", tmp_path / "shadow.exr")
    ref = reference(scene, height, "repeat", 64)
    valid = ref.valid & (out[..., 3] > 0.999)
    l_ts = rm.view_to_texture(light, scene.S, scene.T, scene.N)
    grid = core_exact.displace_grid(height, wrap="repeat")
    lit = sunlight.sun_shadow(height, H, M, ref.uv[valid], np.repeat(l_ts, valid.sum(), 0), sun_angle=angle,
                              steps=steps, grid=grid)
    assert 0.1 < lit.mean() < 0.95
    diff = np.abs(out[..., 0][valid] - lit)
    bilinear = sunlight.sun_shadow(height, H, M, ref.uv[valid], np.repeat(l_ts, valid.sum(), 0), sun_angle=angle,
                                   steps=steps)
    # The bilinear relief is off on 14 % of the points (walls, 24 steps); the node is off by more than
    # 0.05 on none of them (measured).
    assert np.median(diff) < 1e-3 and np.mean(diff > 0.05) < 0.04, (np.median(diff), np.mean(diff > 0.05))
    assert np.mean(np.abs(out[..., 0][valid] - bilinear) > 0.05) > 0.08


@pytest.mark.parametrize("maker", [walls, terraces])
def test_reflection_share_from_the_exact_hit(clean_blender, tmp_path, maker):
    """EXACT's Reflection output (the glossy lobe's sky share): core/sunlight.reflection_share from
    the reference's exact hits, about the hit triangle's face normal, over the Displace grid's
    triangles, with the uniform samples of the Shadow Steps."""
    from addon.core import sunlight
    from addon.spec import Lighting, Shadow

    height = maker(SIZE, 6)
    scene = ph.build_plane_scene(20.0, resolution=RES)
    img, _ = ph.height_image(height, tmp_path)
    cells, layout = distance_maps.ensure_exact_cells(img, wrap="repeat")
    sp = spec("EXACT", img, steps=64, tangent_source="ATTRIBUTE").with_(
        shadow=Shadow("DISC", steps=16), lighting=Lighting(occlusion="HEIGHT"))
    g = exn.ensure_exact_group(sp, cells, layout)
    assert "Reflection" in g.interface.items_tree and "Roughness" in g.interface.items_tree
    mat, node = specs.group_material(g, {"Height Scale": H, "Midlevel": M, "Light Direction": (0.3, 0.2, 0.9),
                                         "Shadow Steps": 16, "Roughness": 0.4}, "exact reflection")
    out = ph.render_emission(scene, mat, node.outputs["Reflection"], "CYCLES", tmp_path / "refl.exr")
    ref = reference(scene, height, "repeat", 64)
    valid = ref.valid & (out[..., 3] > 0.999)
    grid = ex.displace_grid(height, wrap="repeat")
    uv = ref.uv[valid]
    gs, gt = ex.facet_slopes(grid, uv[:, 0], uv[:, 1])
    n = np.stack([-H * gs * 2.0, -H * gt * 2.0, np.full(gs.shape, 4.0)], axis=-1)  # S = T = 2 on the plane
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    _uv0, view_ts, _hit, _cos = scene.rays()
    v = view_ts[valid]
    eye = v[:, :1] * np.asarray(scene.S, float) + v[:, 1:2] * np.asarray(scene.T, float) + v[:, 2:] * np.asarray(
        scene.N, float) / np.linalg.norm(scene.N)
    eye /= np.linalg.norm(eye, axis=1, keepdims=True)
    mirror = 2.0 * np.sum(n * eye, axis=1, keepdims=True) * n - eye
    r_ts = rm.view_to_texture(mirror, scene.S, scene.T, scene.N)
    seen = sunlight.reflection_share(height, H, M, uv, r_ts, roughness=0.4, steps=16, grid=grid)
    assert 0.2 < seen.mean() < 0.97 and np.mean(seen < 0.9) > 0.05  # some lobes meet the relief
    diff = np.abs(out[..., 0][valid] - seen)
    assert np.median(diff) < 2e-3 and np.mean(diff > 0.05) < 0.05, (np.median(diff), np.mean(diff > 0.05))
