# SPDX-License-Identifier: GPL-3.0-or-later
"""PPDM: the reference sphere tracer against relief brute force, and the shaders against it."""

import os

import bpy
import numpy as np
import pytest

from specs import group_spec, spec
import parallax_harness as ph
from addon.io import distance_maps
from addon.core import distance as dist
from addon.core import raymarch as rm
from addon.core.sphere_trace import sphere_trace, sphere_trace_volume
from addon.blender.images import image_to_array

RNG = np.random.default_rng(11)
SHOTS = os.environ.get("BUMPKIT_TEST_RENDERS")  # a folder: keep the previews there


def _rays(n, elevation_deg, S=(2.0, 0.0, 0.0), T=(0.0, 2.0, 0.0), seed=0):
    rng = np.random.default_rng(seed)
    el = np.radians(elevation_deg)
    az = rng.uniform(0, 2 * np.pi, n)
    e = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.full(n, np.sin(el))], 1)
    return rng.random((n, 2)), rm.view_to_texture(e, S, T, (0, 0, 1))


def _sine(n=64):
    y, x = np.mgrid[0:n, 0:n]
    return 0.5 + 0.4 * np.sin(2 * np.pi * x / n * 2) * np.cos(2 * np.pi * y / n)


# -- reference ------------------------------------------------------------------

@pytest.mark.parametrize("elevation", [70, 45, 20])
def test_flat_plane_exact(elevation):
    h = np.full((32, 32), 0.5)  # h * D = 8: the voxelised surface is the true one
    uv0, v = _rays(400, elevation)
    uv, depth, mask = sphere_trace_volume(dist.distance_volume(h, 16), 0.05, 1.0, uv0, v, steps=16)
    assert np.abs(depth - 0.025).max() < 1e-9
    assert np.abs(uv - rm.ray_uv(uv0, v, -depth)).max() < 1e-12
    assert (mask == 1).all()


@pytest.mark.parametrize("slices", [16, 32])
@pytest.mark.parametrize("elevation", [45, 20])
def test_sine_field_against_relief_brute_force(slices, elevation):
    h = _sine()
    H = 0.05
    uv0, v = _rays(600, elevation, seed=slices)
    ref_uv, ref_depth, _ = rm.relief(h, H, 1.0, uv0, v, steps=512, refine_steps=12)
    steps = slices  # Donnelly: 16 steps for 16 slices
    uv, depth, _ = sphere_trace_volume(dist.distance_volume(h, slices), H, 1.0, uv0, v, steps=steps)
    # The voxelised surface lies within half a slice of the relief, plus the
    # slack of interpolating distances between texels (64 here for both D).
    derr = np.abs(depth - ref_depth)
    assert np.median(derr) < 0.3 * H / slices
    assert np.percentile(derr, 99) < 0.75 * H / 16
    uerr = np.abs(uv - ref_uv).max(axis=1)
    shift = np.hypot(v[:, 0], v[:, 1]) / v[:, 2]
    assert np.percentile(uerr / (shift * H / 16), 99) < 1.0
    # These steps have converged: 64 change nothing that matters.
    uv64, _, _ = sphere_trace_volume(dist.distance_volume(h, slices), H, 1.0, uv0, v, steps=64)
    assert np.percentile(np.abs(uv64 - uv).max(axis=1), 99) < 1e-3


def _relief_reference(elevation, seed):
    """The sine relief (H = 0.05), 600 random rays at ``elevation`` and their fine relief hits."""
    h, H = _sine(), 0.05
    uv0, v = _rays(600, elevation, seed=seed)
    ref_uv, ref_depth, _ = rm.relief(h, H, 1.0, uv0, v, steps=512, refine_steps=14)
    return h, H, uv0, v, ref_uv, ref_depth


@pytest.mark.parametrize("elevation", [45, 20])
def test_refinement_reaches_the_relief(elevation):
    """Bisection on the height map after the trace removes the voxelisation error."""
    h, H, uv0, v, ref_uv, ref_depth = _relief_reference(elevation, seed=7)
    vol = dist.distance_volume(h, 16)
    _, plain, _ = sphere_trace_volume(vol, H, 1.0, uv0, v, steps=16)
    uv, depth, _ = sphere_trace_volume(vol, H, 1.0, uv0, v, steps=16, height=h, refine_steps=8)
    e_plain = np.abs(plain - ref_depth)
    e_ref = np.abs(depth - ref_depth)
    # 8 bisections of a 2-slice bracket: 2 H/D / 2^9 at worst where the bracket holds the hit.
    assert np.median(e_ref) < 2 * H / 16 / 2 ** 9 + 1e-12
    assert np.median(e_ref) < 0.05 * np.median(e_plain)
    assert np.percentile(e_ref, 95) <= np.percentile(e_plain, 95)
    with pytest.raises(ValueError):
        sphere_trace_volume(vol, H, 1.0, uv0, v, refine_steps=2)  # no height map


def test_thin_wall_is_never_tunnelled():
    """A one-texel wall full height: rays from the left at grazing angles stop at it."""
    n = 64
    h = np.zeros((n, n))
    h[:, 40] = 1.0
    H = 0.1
    m = 1.0
    k = 300
    uv0 = np.stack([np.full(k, 0.72), RNG.uniform(0.2, 0.8, k)], 1)  # right of the wall
    el = np.radians(RNG.uniform(8, 40, k))
    # Toward the eye points +s: the ray travels to smaller s, toward the wall.
    e = np.stack([np.cos(el), np.zeros(k), np.sin(el)], 1)
    v = rm.view_to_texture(e, (1.0, 0, 0), (0, 1.0, 0), (0, 0, 1))
    uv, depth, _ = sphere_trace_volume(dist.distance_volume(h, 16, wrap="clamp"), H, m, uv0, v, steps=48,
                                       wrap="clamp")
    wall_right = 41.0 / n  # right face of the wall texel
    reaches = (uv0[:, 0] - wall_right) * v[:, 2] / v[:, 0] < H  # the ray meets the wall above the floor
    assert reaches.sum() > 50
    # Stops within a texel of the wall's face, never beyond it.
    assert (uv[reaches, 0] > wall_right - 1.0 / n).all()
    assert (np.abs(uv[reaches, 0] - wall_right) < 1.0 / n).all()


def test_mask_and_bad_input():
    h = _sine(32)
    vol = dist.distance_volume(h, 8, wrap="clamp")
    uv0 = np.array([[0.01, 0.5], [0.5, 0.5]])
    v = rm.view_to_texture(np.array([[1.0, 0, 0.2], [0, 0, 1]]), (1, 0, 0), (0, 1, 0), (0, 0, 1))
    _, _, mask = sphere_trace_volume(vol, 0.05, 1.0, uv0, v, steps=16, wrap="clamp")
    assert mask.tolist() == [0.0, 1.0]
    atlas, layout = dist.pack_atlas(vol)
    with pytest.raises(ValueError):
        sphere_trace(atlas, layout, 0.0, 1.0, uv0, v)
    with pytest.raises(ValueError):
        sphere_trace(atlas, layout, 0.05, 1.0, uv0, v, steps=0)


# -- shaders ------------------------------------------------------------------

H_RENDER = 0.15


def _scene(tmp_path, elevation, n=32, resolution=(48, 48)):
    y, x = np.mgrid[0:n, 0:n]
    h = (0.5 + 0.4 * np.sin(2 * np.pi * x / n * 2) * np.cos(2 * np.pi * y / n)).astype(np.float32)
    sc = ph.build_plane_scene(elevation_deg=elevation, resolution=resolution)
    img, _ = ph.height_image(h, tmp_path)
    atlas, layout = distance_maps.ensure_distance_atlas(img, slices=16)
    return sc, img, atlas, layout, h


def _material(group, steps=None):
    mat = bpy.data.materials.new("PPDM test")
    if not bpy.app.version >= (5, 0, 0):
        mat.use_nodes = True
    nt = mat.node_tree
    uvn = nt.nodes.new("ShaderNodeUVMap")
    gn = nt.nodes.new("ShaderNodeGroup")
    gn.node_tree = group
    gn.inputs["Height Scale"].default_value = H_RENDER
    if steps is not None:
        gn.inputs["Steps"].default_value = steps
    nt.links.new(uvn.outputs["UV"], gn.inputs["UV"])
    return mat, gn


def _reference(sc, atlas, layout, steps=16, height=None, refine_steps=0):
    uv0, v, hit, _ = sc.rays()
    a = image_to_array(atlas)[:, :, 0]
    uv = np.full(uv0.shape, np.nan)
    depth = np.full(hit.shape, np.nan)
    idx = hit.ravel()
    u, d, _ = sphere_trace(a, layout, H_RENDER, 1.0, uv0.reshape(-1, 2)[idx], v.reshape(-1, 3)[idx], steps,
                           height=height, refine_steps=refine_steps)
    uv.reshape(-1, 2)[idx] = u
    depth.reshape(-1)[idx] = d
    valid = ~ph.discontinuity_mask(uv, uv0, hit) & hit
    return ph.Reference(uv, depth, np.ones(hit.shape), uv0, hit, valid)


def _render(sc, mat, socket, engine, tmp_path, tag, shading_system=False):
    out = tmp_path / f"{tag}.exr"
    r = ph.render_emission(sc, mat, socket, engine, out, shading_system=shading_system)
    if SHOTS:
        ph.save_preview(os.path.join(SHOTS, f"ppdm_{tag}.png"), r)
    return r


def test_group_interface(clean_blender, tmp_path):
    from addon.blender.nodes import common
    from addon.blender.nodes.ppdm import ensure_ppdm_group

    _, img, atlas, layout, _ = _scene(tmp_path, 45)
    g = ensure_ppdm_group(group_spec("PPDM", img, steps=16), atlas, layout)
    ins, outs = common.group_sockets(g)
    assert ins == ["UV", "Height Scale", "Midlevel", "Steps", "Refine Steps", "UV Size"]
    assert outs == ["UV", "Depth", "Normal", "Mask", "Shadow"]
    assert g.name.startswith("BumpKit PPDM v1") and f"[{img.name}]" in g.name
    assert ensure_ppdm_group(group_spec("PPDM", img, steps=16), atlas, layout) == g  # reused, not rebuilt
    gs = ensure_ppdm_group(group_spec("PPDM", img, shadow="HARD"), atlas, layout)
    assert common.group_sockets(gs)[0][-3:] == ["Shadow Steps", "Light Direction", "Shadow Softness"]
    with pytest.raises(ValueError):
        ensure_ppdm_group(group_spec("PPDM", img, shadow="BOGUS"), atlas, layout)
    with pytest.raises(ValueError, match="between 1 and 128"):
        ensure_ppdm_group(group_spec("PPDM", img, steps=256), atlas, layout)  # Cycles would render it black
    with pytest.raises(ValueError, match="gather-packed"):
        ensure_ppdm_group(group_spec("PPDM", img), atlas, layout, filtering="MANUAL")


@pytest.mark.parametrize("elevation,refine", [(45, 0), (45, 6), (20, 6)])
def test_cycles_repeat_zone_matches_reference(clean_blender, tmp_path, elevation, refine):
    from addon.blender.nodes.ppdm import ensure_ppdm_group

    sc, img, atlas, layout, h = _scene(tmp_path, elevation)
    g = ensure_ppdm_group(group_spec("PPDM", img, steps=16, tangent_source="ATTRIBUTE", refine_steps=refine), atlas, layout)
    mat, gn = _material(g)
    r = _render(sc, mat, gn.outputs["UV"], "CYCLES", tmp_path, f"cycles_{elevation}_{refine}")
    ref = _reference(sc, atlas, layout, height=h, refine_steps=refine)
    stats = ph.compare_uv(r, ref)
    assert stats["valid"] > (0.8 if elevation > 30 else 0.7) * stats["pixels"]
    # Cycles lands within ~0.05 px of pixel centres; the march itself agrees to float precision.
    assert stats["median"] < 2e-4 and stats["max"] < 2e-3, stats
    # The shift is real (not the unshifted UV).
    assert np.nanmax(np.abs(ref.uv - ref.uv0)) > 0.03


def test_cycles_depth_and_unrolled(clean_blender, tmp_path):
    from addon.blender.nodes.ppdm import ensure_ppdm_group

    sc, img, atlas, layout, h = _scene(tmp_path, 45, resolution=(32, 32))
    ref = _reference(sc, atlas, layout, height=h, refine_steps=6)
    g = ensure_ppdm_group(group_spec("PPDM", img, steps=16, tangent_source="ATTRIBUTE"), atlas, layout)
    mat, gn = _material(g)
    d = _render(sc, mat, gn.outputs["Depth"], "CYCLES", tmp_path, "cycles_depth")
    err = np.abs(d[..., 0] - ref.depth)[ref.valid]
    assert np.median(err) < 1e-4 and err.max() < 2e-3
    gu = ensure_ppdm_group(group_spec("PPDM", img, steps=16, unrolled=True, tangent_source="ATTRIBUTE"), atlas, layout)
    assert "unrolled16+6" in gu.name
    assert (gu != g) == (bpy.app.version >= (5, 0, 0))  # 4.x builds unrolled groups by default
    mat2, gn2 = _material(gu)
    r = _render(sc, mat2, gn2.outputs["UV"], "CYCLES", tmp_path, "cycles_unrolled")
    stats = ph.compare_uv(r, ref)
    assert stats["median"] < 2e-4 and stats["max"] < 2e-3, stats
    # Steps below the unrolled count are honoured.
    mat3, gn3 = _material(gu, steps=2)
    r2 = _render(sc, mat3, gn3.outputs["UV"], "CYCLES", tmp_path, "cycles_unrolled2")
    stats2 = ph.compare_uv(r2, _reference(sc, atlas, layout, steps=2, height=h, refine_steps=6))
    assert stats2["median"] < 2e-4, stats2


@pytest.mark.parametrize("elevation", [45, 20])
def test_eevee_matches_reference(clean_blender, tmp_path, elevation):
    from addon.blender.nodes.ppdm import ensure_ppdm_group

    sc, img, atlas, layout, h = _scene(tmp_path, elevation)
    g = ensure_ppdm_group(group_spec("PPDM", img, steps=16, tangent_source="ATTRIBUTE"), atlas, layout)
    mat, gn = _material(g)
    r = _render(sc, mat, gn.outputs["UV"], ph.eevee_engine(), tmp_path, f"eevee_{elevation}")
    stats = ph.compare_uv(r, _reference(sc, atlas, layout, height=h, refine_steps=6))
    assert stats["valid"] > (0.8 if elevation > 30 else 0.7) * stats["pixels"]
    # Eevee lands on pixel centres but computes in GPU float (atlas in half float): ~1e-4.
    assert stats["median"] < 5e-4 and stats["p99"] < 2e-3, stats


@pytest.mark.parametrize("elevation", [45, 20])
def test_osl_matches_reference(clean_blender, tmp_path, elevation):
    from addon.blender.osl import add_ppdm_script_node

    sc, img, atlas, layout, h = _scene(tmp_path, elevation)
    mat = bpy.data.materials.new("PPDM OSL")
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    node = add_ppdm_script_node(mat.node_tree, spec("PPDM", img, height_scale=H_RENDER, steps=16, tangent_source="ATTRIBUTE"), atlas, layout, scene=sc.scene)
    r = _render(sc, mat, node.outputs["UV"], "CYCLES", tmp_path, f"osl_{elevation}", shading_system=True)
    stats = ph.compare_uv(r, _reference(sc, atlas, layout, height=h, refine_steps=6))
    assert stats["valid"] > (0.8 if elevation > 30 else 0.7) * stats["pixels"]
    assert stats["median"] < 2e-4 and stats["max"] < 2e-3, stats


def _ppdm_node(mat):
    for node in mat.node_tree.nodes:
        if node.bl_idname == "ShaderNodeGroup" and node.node_tree and node.node_tree.name.startswith("BumpKit PPDM v"):
            return node
    raise AssertionError("no PPDM group node in the material")


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_setup_material_one_click(clean_blender, tmp_path, engine):
    """bumpkit.setup_material with PPDM bakes the atlas and renders the reference's UVs (MikkTSpace frame)."""
    sc = ph.build_plane_scene(elevation_deg=45, resolution=(32, 32))
    n = 32
    y, x = np.mgrid[0:n, 0:n]
    h = (0.5 + 0.4 * np.sin(2 * np.pi * x / n * 2) * np.cos(2 * np.pi * y / n)).astype(np.float32)
    img, _ = ph.height_image(h, tmp_path)
    bpy.context.view_layer.objects.active = sc.plane
    sc.plane.select_set(True)
    before = set(bpy.data.images)
    result = bpy.ops.bumpkit.setup_material(height_image=img.name, technique="PPDM", height_scale=H_RENDER, steps=16)
    assert result == {"FINISHED"}
    atlases = [im for im in bpy.data.images if im not in before and distance_maps.image_layout(im)]
    assert len(atlases) == 1  # baked because it was missing
    mat = sc.plane.active_material
    node = _ppdm_node(mat)
    eng = "CYCLES" if engine == "CYCLES" else ph.eevee_engine()
    r = _render(sc, mat, node.outputs["UV"], eng, tmp_path, f"material_{engine.lower()}")
    stats = ph.compare_uv(r, _reference(sc, atlases[0], distance_maps.image_layout(atlases[0]), height=h,
                                        refine_steps=6))
    assert stats["valid"] > 0.7 * stats["pixels"]
    assert stats["median"] < 1e-3 and stats["p99"] < 1e-2, stats


def test_cycles_clamp_mask(clean_blender, tmp_path):
    """Clamped edges: the Mask output is 0 where the hit leaves [0, 1]^2, as the reference says."""
    from addon.blender.nodes.ppdm import ensure_ppdm_group

    n = 32
    y, x = np.mgrid[0:n, 0:n]
    h = (0.5 + 0.4 * np.sin(2 * np.pi * x / n * 2) * np.cos(2 * np.pi * y / n)).astype(np.float32)
    sc = ph.build_plane_scene(elevation_deg=25, resolution=(40, 40))
    img, _ = ph.height_image(h, tmp_path)
    atlas, layout = distance_maps.ensure_distance_atlas(img, slices=16, wrap="clamp")
    assert layout["wrap"] == "clamp"
    g = ensure_ppdm_group(group_spec("PPDM", img, steps=16, tangent_source="ATTRIBUTE"), atlas, layout)
    assert "clamp" in g.name
    mat, gn = _material(g)
    r = _render(sc, mat, gn.outputs["Mask"], "CYCLES", tmp_path, "cycles_clamp_mask")
    uv0, v, hit, _ = sc.rays()
    idx = hit.ravel()
    a = image_to_array(atlas)[:, :, 0]
    _, _, mask = sphere_trace(a, layout, H_RENDER, 1.0, uv0.reshape(-1, 2)[idx], v.reshape(-1, 3)[idx], 16,
                              height=h, refine_steps=6)
    got = r[..., 0].reshape(-1)[idx] > 0.5
    assert (mask == 0).sum() > 20  # the far edge really is cut
    assert np.mean(got == (mask > 0.5)) > 0.97


def test_cycles_hard_shadow(clean_blender, tmp_path):
    """The shadow variant's Shadow output against raymarch.shadow from the reference hits."""
    from addon.blender.nodes.ppdm import ensure_ppdm_group

    sc, img, atlas, layout, h = _scene(tmp_path, 45)
    g = ensure_ppdm_group(group_spec("PPDM", img, steps=16, tangent_source="ATTRIBUTE", shadow="HARD"), atlas, layout)
    mat, gn = _material(g)
    light = np.array([0.8, 0.2, 0.15])
    light /= np.linalg.norm(light)
    gn.inputs["Light Direction"].default_value = tuple(light)
    r = _render(sc, mat, gn.outputs["Shadow"], "CYCLES", tmp_path, "cycles_shadow")
    ref = _reference(sc, atlas, layout, height=h, refine_steps=6)
    valid = ref.valid
    lt = rm.view_to_texture(light, sc.S, sc.T, sc.N)
    lit = rm.shadow(h, H_RENDER, 1.0, ref.uv[valid], ref.depth[valid], np.repeat(lt, valid.sum(), axis=0),
                    steps=16, mode="HARD")
    assert 0.1 < lit.mean() < 0.9  # both lit and shadowed pixels
    assert np.mean((r[..., 0][valid] > 0.5) == (lit > 0.5)) > 0.97


# -- CONE (cone step mapping, Dummer 2006) ------------------------------------

def test_cone_ratios_are_conservative():
    rng = np.random.default_rng(4)
    h = rng.random((12, 14)) ** 3
    cones = dist.cone_ratios(h, radius=20, wrap="clamp")
    # Brute force over every pair: no texel pokes into any cone.
    r, c = np.indices(h.shape)
    for i in range(h.shape[0]):
        for j in range(h.shape[1]):
            d = np.hypot(r - i, c - j)
            higher = h > h[i, j]
            if higher.any():
                exact = (d[higher] / (h[higher] - h[i, j])).min()
                assert cones[i, j] == pytest.approx(min(exact, 20.0), rel=1e-6)


@pytest.mark.parametrize("elevation", [45, 20])
def test_cone_step_against_relief(elevation):
    from addon.core.sphere_trace import cone_step

    h, H, uv0, v, ref_uv, ref_depth = _relief_reference(elevation, seed=3)
    uv, depth, _ = cone_step(h, dist.cone_ratios(h, 32), H, 1.0, uv0, v, steps=32)
    err = np.abs(uv - ref_uv).max(axis=1) * 64
    assert np.median(err) < 0.01 and np.percentile(err, 95) < 0.5
    flat = np.full((16, 16), 0.25)
    # Flat: every cone is the widest (ratio = radius); the gap shrinks by g / (g + c) per step.
    _, d, _ = cone_step(flat, dist.cone_ratios(flat, 8), H, 1.0, uv0, v, steps=32)
    assert np.abs(d - 0.75 * H).max() < 1e-4 * H
    assert (d <= 0.75 * H + 1e-12).all()  # from above, never through


def test_cone_thin_wall_is_never_tunnelled():
    from addon.core.sphere_trace import cone_step

    n = 64
    h = np.zeros((n, n))
    h[:, 40] = 1.0
    k = 300
    uv0 = np.stack([np.full(k, 0.72), RNG.uniform(0.2, 0.8, k)], 1)
    el = np.radians(RNG.uniform(8, 40, k))
    e = np.stack([np.cos(el), np.zeros(k), np.sin(el)], 1)
    v = rm.view_to_texture(e, (1.0, 0, 0), (0, 1.0, 0), (0, 0, 1))
    uv, _, _ = cone_step(h, dist.cone_ratios(h, 32, wrap="clamp"), 0.1, 1.0, uv0, v, steps=64, wrap="clamp")
    wall_right = 41.0 / n
    reaches = (uv0[:, 0] - wall_right) * v[:, 2] / v[:, 0] < 0.1
    assert reaches.sum() > 50
    # The bilinear wall's right flank starts at the wall texel's centre; never beyond it.
    assert (uv[reaches, 0] >= 40.5 / n - 1e-9).all()


def test_cone_group_cycles_and_eevee(clean_blender, tmp_path):
    from addon.core.sphere_trace import cone_step
    from addon.blender.nodes.cone import ensure_cone_group

    sc, img, _, _, h = _scene(tmp_path, 45)
    cone_img, layout = distance_maps.ensure_cone_map(img, radius=16)
    assert distance_maps.ensure_cone_map(img, radius=16)[0] == cone_img  # reused
    tiles = dist.unpack_atlas(image_to_array(cone_img)[:, :, 0], layout)
    g = ensure_cone_group(group_spec("CONE", img, steps=16, tangent_source="ATTRIBUTE"), cone_img, layout)
    uv0, v, hit, _ = sc.rays()
    idx = hit.ravel()
    uv = np.full(uv0.shape, np.nan)
    uv.reshape(-1, 2)[idx] = cone_step(tiles[0], tiles[1], H_RENDER, 1.0, uv0.reshape(-1, 2)[idx],
                                       v.reshape(-1, 3)[idx], steps=16)[0]
    valid = ~ph.discontinuity_mask(uv, uv0, hit) & hit
    ref = ph.Reference(uv, np.zeros(hit.shape), np.ones(hit.shape), uv0, hit, valid)
    for engine, tol in (("CYCLES", 2e-4), (ph.eevee_engine(), 5e-4)):
        mat, gn = _material(g)
        r = _render(sc, mat, gn.outputs["UV"], engine, tmp_path, f"cone_{engine.lower()}")
        stats = ph.compare_uv(r, ref)
        assert stats["valid"] > 0.8 * stats["pixels"]
        print(engine, {k: v for k, v in stats.items() if k != "error"})
        assert stats["median"] < tol and stats["p99"] < 10 * tol, (engine, stats)


def test_long_names_are_found_again(clean_blender):
    """Blender 4.x keeps 63 bytes of a name: long group and atlas names are shortened stably."""
    from addon.blender.images import array_to_image
    from addon.blender.nodes.ppdm import MAX_NAME, ensure_ppdm_group, fit_name

    img = array_to_image("a very long height map name for a brick wall texture v2", np.full((8, 8), 0.5),
                         float_buffer=True)
    atlas, layout = distance_maps.ensure_distance_atlas(img, slices=4)
    assert distance_maps.ensure_distance_atlas(img, slices=4)[0] == atlas
    g = ensure_ppdm_group(group_spec("PPDM", img, steps=4, unrolled=True), atlas, layout)
    assert ensure_ppdm_group(group_spec("PPDM", img, steps=4, unrolled=True), atlas, layout) == g
    assert len(g.name.encode()) <= MAX_NAME and len(atlas.name.encode()) <= MAX_NAME
    assert fit_name("short") == "short" and fit_name("x" * 80) != fit_name("x" * 79 + "y")


# -- self-shadowing on flat tops (the parallax family's start rule) ----------

def _terraces(width=32, top=0.7, floor=0.1, period=16, groove=5):
    """Flat-topped blocks (h = top) between grooves (h = floor), tiling: (W, W) file order."""
    i = np.arange(width)
    g = (i % period) < groove
    return np.where(g[:, None] | g[None, :], floor, top).astype(np.float32)


TOPS_LIGHT = np.array([-0.6, 0.5, 0.45]) / np.linalg.norm([-0.6, 0.5, 0.45])


def _check_flat_tops(out, sc, atlas, layout, h, refine):
    """Every pixel whose reference hit lies on a top is lit; the floors behind
    the walls are dark; the rest agrees with raymarch.shadow (start on the
    surface) from the reference hits."""

    ref = _reference(sc, atlas, layout, height=h, refine_steps=refine)
    valid = ref.valid & (out[..., 3] > 0.999)
    lt = rm.view_to_texture(TOPS_LIGHT, sc.S, sc.T, sc.N)
    lit = rm.shadow(h, H_RENDER, 1.0, ref.uv[valid], None, np.repeat(lt, valid.sum(), axis=0), steps=24)
    r = out[..., 0][valid]
    on_top = ph.on_flat_tops(h, ref.uv[valid])
    assert on_top.sum() > 100 and (~on_top).sum() > 50
    assert np.all(lit[on_top] == 1.0)
    assert np.all(r[on_top] > 0.999), np.mean(r[on_top] <= 0.999)
    assert np.mean(r[~on_top] < 0.5) > 0.1  # the march does shadow the floors behind the walls
    assert np.mean(np.abs(r - lit) > 0.5) < 0.03, np.mean(np.abs(r - lit) > 0.5)


def _tops_scene(tmp_path):
    h = _terraces()
    sc = ph.build_plane_scene(elevation_deg=40.0, resolution=(40, 40))
    img, _ = ph.height_image(h, tmp_path)
    atlas, layout = distance_maps.ensure_distance_atlas(img, slices=16)
    return sc, img, atlas, layout, h


@pytest.mark.parametrize("engine,refine", [("CYCLES", 0), ("CYCLES", 6), ("EEVEE", 6)])
def test_flat_tops_lit(clean_blender, tmp_path, engine, refine):
    """The light march starts on the surface at the hit UV, not at the trace's
    depth (up to half a slice off the surface unrefined): no self-shadowing."""
    from addon.blender.nodes.ppdm import ensure_ppdm_group

    sc, img, atlas, layout, h = _tops_scene(tmp_path)
    g = ensure_ppdm_group(group_spec("PPDM", img, steps=16, tangent_source="ATTRIBUTE", shadow="HARD",
                          refine_steps=refine), atlas, layout)
    mat, gn = _material(g)
    gn.inputs["Light Direction"].default_value = tuple(TOPS_LIGHT)
    gn.inputs["Shadow Steps"].default_value = 24
    eng = "CYCLES" if engine == "CYCLES" else ph.eevee_engine()
    out = _render(sc, mat, gn.outputs["Shadow"], eng, tmp_path, f"{engine.lower()}_tops_{refine}")
    _check_flat_tops(out, sc, atlas, layout, h, refine)


@pytest.mark.parametrize("refine", [0, 6])
def test_osl_flat_tops_lit(clean_blender, tmp_path, refine):
    from addon.blender.osl import add_ppdm_script_node

    sc, img, atlas, layout, h = _tops_scene(tmp_path)
    mat = bpy.data.materials.new("PPDM OSL tops")
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    node = add_ppdm_script_node(mat.node_tree, spec("PPDM", img, height_scale=H_RENDER, steps=16,
                                refine_steps=refine, shadow="HARD", shadow_steps=24,
                                light_direction=tuple(TOPS_LIGHT), tangent_source="ATTRIBUTE"), atlas, layout, scene=sc.scene)
    out = _render(sc, mat, node.outputs["Shadow"], "CYCLES", tmp_path, f"osl_tops_{refine}", shading_system=True)
    _check_flat_tops(out, sc, atlas, layout, h, refine)
