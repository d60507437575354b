# SPDX-License-Identifier: GPL-3.0-or-later
"""The OSL parallax shader, rendered in Cycles (CPU), against the numpy reference per pixel.

Also checks the render harness itself (tests/parallax_harness.py) on a plain
UV Map node in both engines, since the node-group tests rely on it.
"""

import math
import os

import bpy
import numpy as np
import pytest

from specs import spec
import parallax_harness as ph
from addon.blender import osl
from addon.core import raymarch as rm
from addon.core.errors import BumpKitError

RES = (48, 40)
# Bounds on valid (non-discontinuity) pixels, UV units. Measured: max ~1e-4 (float32
# shader arithmetic and Cycles' ~0.05 px sample jitter with a 0.01 px box filter).
UV_MAX = 1e-3
UV_MEDIAN = 1e-4


def _smooth_height(n=32):
    yy, xx = np.mgrid[0:n, 0:n] / n
    return (0.5 + 0.5 * np.sin(2 * np.pi * 2 * xx) * np.cos(2 * np.pi * yy)).astype(np.float32)


def _step_height(n=64):
    h = np.zeros((n, n), dtype=np.float32)
    h[:, : n // 2] = 1.0
    h[n // 4: 3 * n // 4, n // 2:] = 0.5
    return h


def _checker(uv, n=8):
    """A checker at the shifted UV: what a colour texture driven by the UV output shows."""
    c = (np.floor(np.nan_to_num(uv[..., 0]) * n) + np.floor(np.nan_to_num(uv[..., 1]) * n)) % 2
    return np.repeat((0.2 + 0.6 * c)[..., None], 3, axis=2)


def _preview(tmp_path, name, rendered, ref):
    ph.save_preview(tmp_path / f"{name}_osl.png", _checker(rendered) * rendered[..., 3:4])
    ph.save_preview(tmp_path / f"{name}_ref.png", _checker(ref.uv) * ref.hit[..., None])


def _osl_material(name, technique, height_file, *, scene=None, tangent_source="ATTRIBUTE", **options):
    """A script node of ``technique`` (``options``: the spec's, as tests/support/specs.spec names them)."""
    mat = bpy.data.materials.new(name)
    node = osl.add_parallax_script_node(mat.node_tree, spec(technique, None, tangent_source=tangent_source, **options),
                                        height_file=height_file, scene=scene)
    return mat, node


def test_harness_uv_map_matches_camera_rays_in_cycles(clean_blender, tmp_path):
    for elev in (45.0, 20.0):
        scene = ph.build_plane_scene(elev, resolution=RES)
        mat = bpy.data.materials.new("uv")
        uv_node = mat.node_tree.nodes.new("ShaderNodeUVMap")
        out = ph.render_emission(scene, mat, uv_node.outputs["UV"], "CYCLES", tmp_path / f"uv{elev}.exr")
        uv0, _, hit, _ = scene.rays()
        assert np.array_equal(out[..., 3] > 0.5, hit)
        err = np.abs(out[..., :2] - uv0)[hit]
        assert err.max() < 5e-4, err.max()
        for obj in list(bpy.data.objects):
            bpy.data.objects.remove(obj)


def test_harness_uv_map_matches_camera_rays_in_eevee(clean_blender, tmp_path):
    scene = ph.build_plane_scene(45.0, resolution=(32, 32))
    mat = bpy.data.materials.new("uv")
    uv_node = mat.node_tree.nodes.new("ShaderNodeUVMap")
    out = ph.render_emission(scene, mat, uv_node.outputs["UV"], ph.eevee_engine(), tmp_path / "uv.exr")
    uv0, _, hit, _ = scene.rays()
    assert np.array_equal(out[..., 3] > 0.5, hit)
    # Eevee's film keeps half floats: 2^-11 relative.
    assert np.abs(out[..., :2] - uv0)[hit].max() < 1e-3


def test_eevee_facts_negative_emission_and_mipmapped_linear(clean_blender, tmp_path):
    """Facts the node-group comparisons must respect (see the harness docstring)."""
    from addon.core.texture import sample_bilinear, sample_nearest

    scene = ph.build_plane_scene(20.0, resolution=(40, 32))
    height = _smooth_height()
    image, _ = ph.height_image(height, tmp_path)
    mat = bpy.data.materials.new("facts")
    tree = mat.node_tree
    uv_node = tree.nodes.new("ShaderNodeUVMap")
    tile = tree.nodes.new("ShaderNodeVectorMath")
    tile.operation = "MULTIPLY"
    tile.inputs[1].default_value = (4.0, 4.0, 4.0)
    tree.links.new(uv_node.outputs["UV"], tile.inputs[0])
    uv0, _, hit, _ = scene.rays()
    hit &= ~ph.discontinuity_mask(uv0, uv0, hit)  # interior pixels: borders blend with the film
    s, t = 4.0 * uv0[..., 0], 4.0 * uv0[..., 1]
    errors = {}
    for interp in ("Linear", "Closest"):
        tex = tree.nodes.new("ShaderNodeTexImage")
        tex.image = image
        tex.interpolation = interp
        tree.links.new(tile.outputs["Vector"], tex.inputs["Vector"])
        out = ph.render_emission(scene, mat, tex.outputs["Color"], ph.eevee_engine(), tmp_path / f"{interp}.exr")
        ref = (sample_bilinear if interp == "Linear" else sample_nearest)(height, s, t)
        errors[interp] = np.abs(out[..., 0] - ref)[hit]
    assert np.median(errors["Closest"]) < 1e-3  # finest level, exact
    assert np.median(errors["Linear"]) > 0.02  # mipmapped: not the bilinear reference
    neg = tree.nodes.new("ShaderNodeCombineXYZ")
    neg.inputs[0].default_value = -0.25
    plain = ph.render_emission(scene, mat, neg.outputs[0], ph.eevee_engine(), tmp_path / "neg.exr")
    shifted = ph.render_emission(scene, mat, neg.outputs[0], ph.eevee_engine(), tmp_path / "neg1.exr", offset=1.0)
    assert np.all(plain[..., 0][hit] == 0.0)  # clamped
    np.testing.assert_allclose(shifted[..., 0][hit], -0.25, atol=1e-3)


def test_osl_agrees_with_node_groups_in_cycles(clean_blender, tmp_path):
    """materials.build_material with use_osl=True and False: the same shifted UV."""
    from addon.blender import materials

    height = _smooth_height()
    H = 0.12
    scene = ph.build_plane_scene(35.0, resolution=RES)
    image, _ = ph.height_image(height, tmp_path)
    for tech in rm.TECHNIQUES:
        outs = []
        for use_osl in (False, True):
            mat = materials.build_material(scene.plane, spec(tech, image, height_scale=H, steps=20, min_steps=6,
                                           refine_steps=5, use_osl=use_osl, tangent_source="ATTRIBUTE"))
            node = materials.parallax_node(mat)
            outs.append(ph.render_emission(scene, mat, node.outputs["UV"], "CYCLES",
                                           tmp_path / f"{tech}{use_osl}.exr", shading_system=use_osl))
        ref = ph.reference(scene, tech, height, H, 1.0, steps=20, min_steps=6, refine_steps=5)
        diff = np.max(np.abs(outs[0][..., :2] - outs[1][..., :2]), axis=-1)[ref.valid]
        assert np.max(diff) < UV_MAX, (tech, np.max(diff))
        assert ph.compare_uv(outs[1], ref)["max"] < UV_MAX


@pytest.mark.parametrize("elev", [45.0, 20.0])
def test_osl_techniques_match_reference(clean_blender, tmp_path, elev):
    height = _smooth_height()
    H, m = 0.15, 1.0
    scene = ph.build_plane_scene(elev, resolution=RES)
    _, path = ph.height_image(height, tmp_path)
    for tech in rm.TECHNIQUES:
        mat, node = _osl_material(tech, tech, path, height_scale=H, midlevel=m, steps=24, min_steps=6,
                                  refine_steps=5, scene=scene.scene)
        out = ph.render_emission(scene, mat, node.outputs["UV"], "CYCLES", tmp_path / f"{tech}.exr",
                                 shading_system=True)
        ref = ph.reference(scene, tech, height, H, m, steps=24, min_steps=6, refine_steps=5)
        stats = ph.compare_uv(out, ref)
        _preview(tmp_path, f"{tech}_{int(elev)}", out, ref)
        assert stats["valid"] > 0.7 * stats["pixels"], stats
        assert stats["max"] < UV_MAX, (tech, elev, stats["max"])
        assert stats["median"] < UV_MEDIAN, (tech, elev, stats["median"])
        # The shift is real: far from the unshifted UV on most pixels.
        shift = np.max(np.abs(ref.uv - ref.uv0), axis=-1)[ref.valid]
        assert np.median(shift) > 20 * UV_MAX
        depth = ph.render_emission(scene, mat, node.outputs["Depth"], "CYCLES", tmp_path / f"{tech}_d.exr",
                                   shading_system=True)
        d_err = np.abs(depth[..., 0] - ref.depth)[ref.valid]
        assert d_err.max() < H * 5e-3, (tech, d_err.max())


def test_osl_pom_on_a_height_outside_the_unit_range_stays_on_its_ray(clean_blender, tmp_path):
    """As tests/blender/test_parallax_nodes.py: heights -1 .. 1.5 from a float file; the POM
    shader's interpolation stays between its two samples, as the numpy reference's."""
    height = (_smooth_height() * 2.5 - 1.0).astype(np.float32)
    H, m = 0.15, 1.0
    scene = ph.build_plane_scene(20.0, resolution=RES)
    _, path = ph.height_image(height, tmp_path)
    mat, node = _osl_material("POM", "POM", path, height_scale=H, midlevel=m, steps=24, min_steps=6,
                              refine_steps=5, scene=scene.scene)
    out = ph.render_emission(scene, mat, node.outputs["UV"], "CYCLES", tmp_path / "pom.exr", shading_system=True)
    ref = ph.reference(scene, "POM", height, H, m, steps=24, min_steps=6, refine_steps=5)
    assert np.all(ref.depth[ref.valid] <= m * H + 1e-6)
    stats = ph.compare_uv(out, ref)
    assert stats["valid"] > 0.7 * stats["pixels"], stats
    assert stats["max"] < UV_MAX, stats["max"]
    assert stats["median"] < UV_MEDIAN, stats["median"]


def test_osl_step_discontinuities_are_excluded_and_counted(clean_blender, tmp_path):
    height = _step_height()
    H, m = 0.2, 1.0
    scene = ph.build_plane_scene(30.0, azimuth_deg=60.0, resolution=RES)
    _, path = ph.height_image(height, tmp_path)
    mat, node = _osl_material("relief", "RELIEF", path, height_scale=H, midlevel=m, steps=64, refine_steps=8,
                              scene=scene.scene)
    out = ph.render_emission(scene, mat, node.outputs["UV"], "CYCLES", tmp_path / "step.exr", shading_system=True)
    ref = ph.reference(scene, "RELIEF", height, H, m, steps=64, refine_steps=8)
    stats = ph.compare_uv(out, ref)
    _preview(tmp_path, "step", out, ref)
    assert stats["excluded"] > 0  # the walls are there
    assert stats["valid"] > 0.6 * stats["pixels"]
    assert stats["p99"] < UV_MAX and stats["median"] < UV_MEDIAN, stats


def test_osl_rotated_object_and_stretched_uvs(clean_blender, tmp_path):
    height = _smooth_height()
    H, m = 0.1, 0.7
    rot = np.eye(4)
    a = math.radians(35.0)
    rot[:3, :3] = [[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]]
    tilt = np.eye(4)
    tilt[:3, :3] = [[1, 0, 0], [0, math.cos(0.4), -math.sin(0.4)], [0, math.sin(0.4), math.cos(0.4)]]
    matrix = tilt @ rot
    matrix[:3, 3] = (0.3, -0.2, 0.1)
    scene = ph.build_plane_scene(50.0, resolution=RES, uv_repeat=(2.0, 1.0), obj_matrix=matrix)
    _, path = ph.height_image(height, tmp_path)
    for tech in ("PARALLAX", "POM"):
        mat, node = _osl_material(tech, tech, path, height_scale=H, midlevel=m, steps=32, min_steps=8,
                                  scene=scene.scene)
        out = ph.render_emission(scene, mat, node.outputs["UV"], "CYCLES", tmp_path / f"rot_{tech}.exr",
                                 shading_system=True)
        ref = ph.reference(scene, tech, height, H, m, steps=32, min_steps=8)
        stats = ph.compare_uv(out, ref)
        assert stats["max"] < UV_MAX and stats["median"] < UV_MEDIAN, (tech, stats["max"], stats["median"])


def test_osl_derivative_frame_matches_attribute_frame(clean_blender, tmp_path):
    height = _smooth_height()
    scene = ph.build_plane_scene(45.0, resolution=RES, uv_repeat=(1.5, 1.0))
    _, path = ph.height_image(height, tmp_path)
    # MIKKTSPACE in OSL: the shader solves the frame from derivatives (no lengths from the Tangent node)
    mat, node = _osl_material("deriv", "POM", path, height_scale=0.1, tangent_source="MIKKTSPACE",
                              scene=scene.scene)
    out = ph.render_emission(scene, mat, node.outputs["UV"], "CYCLES", tmp_path / "deriv.exr", shading_system=True)
    ref = ph.reference(scene, "POM", height, 0.1, 1.0)
    stats = ph.compare_uv(out, ref)
    # Screen-space derivatives of an affine UV are exact up to float rounding.
    assert stats["median"] < UV_MEDIAN and stats["max"] < UV_MAX, (stats["median"], stats["max"])


def test_osl_shadow_normal_and_mask(clean_blender, tmp_path):
    height = _step_height()
    H, m = 0.2, 1.0
    scene = ph.build_plane_scene(60.0, azimuth_deg=0.0, resolution=RES)
    _, path = ph.height_image(height, tmp_path)
    light = np.array([-math.cos(math.radians(40)), 0.0, math.sin(math.radians(40))])  # toward -s: the wall
    mat, node = _osl_material("shadow", "RELIEF", path, height_scale=H, midlevel=m, steps=64, refine_steps=8,
                              shadow="HARD", shadow_steps=32, light_direction=tuple(light), wrap="CLAMP",
                              scene=scene.scene)
    shadow = ph.render_emission(scene, mat, node.outputs["Shadow"], "CYCLES", tmp_path / "shadow.exr",
                                shading_system=True)[..., 0]
    ref = ph.reference(scene, "RELIEF", height, H, m, steps=64, refine_steps=8, wrap="clamp")
    idx = ref.valid
    L_ts = rm.view_to_texture(light, scene.S, scene.T, scene.N)
    ref_shadow = rm.shadow(height, H, m, ref.uv[idx], ref.depth[idx], np.tile(L_ts, (idx.sum(), 1)), steps=32,
                           mode="HARD", wrap="clamp")
    agree = np.abs(shadow[idx] - ref_shadow) < 0.5
    ph.save_preview(tmp_path / "shadow.png", np.repeat(shadow[..., None], 3, axis=2))
    assert 0.05 < ref_shadow.mean() < 0.95  # both lit and shadowed pixels
    assert agree.mean() > 0.97, agree.mean()
    normal = ph.render_emission(scene, mat, node.outputs["Normal"], "CYCLES", tmp_path / "normal.exr",
                                shading_system=True)[..., :3]
    ref_n = rm.surface_normal(height, H, ref.uv[idx], scene.S, scene.T, scene.N, wrap="clamp")
    cos = np.sum(normal[idx] * ref_n, axis=1)
    assert np.median(cos) > 0.9999
    # Soft shadows: the same penumbra values (float32 shader arithmetic).
    node.inputs["Shadow Mode"].default_value = osl.SHADOW_CODES["SOFT"]
    node.inputs["Shadow Softness"].default_value = 0.3
    soft = ph.render_emission(scene, mat, node.outputs["Shadow"], "CYCLES", tmp_path / "soft.exr",
                              shading_system=True)[..., 0]
    ref_soft = rm.shadow(height, H, m, ref.uv[idx], ref.depth[idx], np.tile(L_ts, (idx.sum(), 1)), steps=32,
                         mode="SOFT", softness=0.3, wrap="clamp")
    assert np.any((ref_soft > 0.05) & (ref_soft < 0.95))
    assert np.mean(np.abs(soft[idx] - ref_soft) < 0.02) > 0.97
    mask = ph.render_emission(scene, mat, node.outputs["Mask"], "CYCLES", tmp_path / "mask.exr",
                              shading_system=True)[..., 0]
    assert np.mean(np.abs(mask[idx] - ref.mask[idx]) < 0.5) > 0.99
    leaving = idx & (ref.mask < 0.5)  # rays that leave the clamped texture
    assert leaving.sum() > 5
    assert np.mean(mask[leaving] < 0.5) > 0.9


def _terraces(n=32, top=0.7, floor=0.1, period=16, groove=5):
    """Flat-topped blocks (h = top) between grooves (h = floor), tiling: (n, n) file order."""
    g = (np.arange(n) % period) < groove
    return np.where(g[:, None] | g[None, :], floor, top).astype(np.float32)


@pytest.mark.parametrize("technique", rm.TECHNIQUES)
def test_osl_flat_tops_lit(clean_blender, tmp_path, technique):
    """The shader's light march starts on the surface at the hit UV (raymarch.shadow):
    every pixel whose hit lies on a flat top is lit, floors behind walls are dark,
    and the rest agrees with the reference."""
    from addon.core.texture import sample_bilinear

    height = _terraces()
    H, m = 0.15, 1.0
    scene = ph.build_plane_scene(40.0, resolution=(40, 40))
    _, path = ph.height_image(height, tmp_path)
    light = np.array([-0.6, 0.5, 0.45])
    light /= np.linalg.norm(light)
    mat, node = _osl_material("tops", technique, path, height_scale=H, midlevel=m, steps=32, min_steps=8,
                              refine_steps=6, shadow="HARD", shadow_steps=24, light_direction=tuple(light),
                              scene=scene.scene)
    out = ph.render_emission(scene, mat, node.outputs["Shadow"], "CYCLES", tmp_path / "tops.exr",
                             shading_system=True)
    ref = ph.reference(scene, technique, height, H, m, steps=32, min_steps=8, refine_steps=6)
    idx = ref.valid & (out[..., 3] > 0.999)
    L_ts = rm.view_to_texture(light, scene.S, scene.T, scene.N)
    lit = rm.shadow(height, H, m, ref.uv[idx], ref.depth[idx], np.tile(L_ts, (idx.sum(), 1)), steps=24)
    r = out[..., 0][idx]
    on_top = ph.on_flat_tops(height, ref.uv[idx])
    ph.save_preview(tmp_path / "tops.png", np.repeat(out[..., :1], 3, axis=2))
    assert on_top.sum() > 100 and (~on_top).sum() > 50
    assert np.all(lit[on_top] == 1.0)
    assert np.all(r[on_top] > 0.999), np.mean(r[on_top] <= 0.999)
    assert np.mean(r[~on_top] < 0.5) > 0.1
    assert np.mean(np.abs(r - lit) > 0.5) < 0.03, np.mean(np.abs(r - lit) > 0.5)


@pytest.mark.parametrize("kind", ["SPHERE", "CYLINDER"])
def test_osl_on_curved_meshes_matches_reference_of_rendered_frames(clean_blender, tmp_path, kind):
    """Per-pixel frames (UV, S, T, N, E) rendered exactly in Cycles feed the reference march."""
    height = _smooth_height()
    H = 0.12
    scene = ph.build_mesh_scene(kind, resolution=(40, 40))
    _, path = ph.height_image(height, tmp_path)
    frame = ph.rendered_frame(scene, tmp_path)
    for tech in ("PARALLAX_LIMITED", "RELIEF", "POM"):
        mat, node = _osl_material(tech, tech, path, height_scale=H, steps=24, min_steps=6, refine_steps=5,
                                  scene=scene.scene)
        out = ph.render_emission(scene, mat, node.outputs["UV"], "CYCLES", tmp_path / f"{tech}.exr",
                                 shading_system=True)
        ref = ph.reference_from_frame(frame, tech, height, H, 1.0, steps=24, min_steps=6, refine_steps=5)
        stats = ph.compare_uv(out, ref)
        _preview(tmp_path, f"{kind}_{tech}", out, ref)
        assert stats["valid"] > 0.7 * stats["pixels"], stats
        assert stats["max"] < UV_MAX and stats["median"] < UV_MEDIAN, (tech, stats["max"], stats["median"])
        shift = np.max(np.abs(ref.uv - ref.uv0), axis=-1)[ref.valid]
        assert np.median(shift) > 5 * UV_MAX


def test_osl_rgb_height_file_is_rec709_luminance(clean_blender, tmp_path):
    from addon.io.imageio import read_image, write_image

    rgb = np.stack([_smooth_height(), 1.0 - _smooth_height(), np.full((32, 32), 0.25, np.float32)], axis=2)
    path = tmp_path / "rgb.png"
    write_image(path, rgb, bits=8)
    codes = read_image(path).pixels[..., :3] / 255.0
    height = codes @ np.array([0.2126, 0.7152, 0.0722])
    scene = ph.build_plane_scene(45.0, resolution=RES)
    mat, node = _osl_material("rgb", "PARALLAX", os.fspath(path), height_scale=0.1, scene=scene.scene)
    depth = ph.render_emission(scene, mat, node.outputs["Depth"], "CYCLES", tmp_path / "d.exr",
                               shading_system=True)[..., 0]
    ref = ph.reference(scene, "PARALLAX", height, 0.1, 1.0)
    wrong = ph.reference(scene, "PARALLAX", codes[..., 0], 0.1, 1.0)  # red only
    err = np.abs(depth - ref.depth)[ref.valid]
    assert err.max() < 1e-4, err.max()
    assert np.median(np.abs(depth - wrong.depth)[ref.valid]) > 1e-3


def test_image_file_for_osl_writes_generated_images_once(clean_blender, tmp_path):
    from addon.blender.images import array_to_image

    image = array_to_image("gen height", np.linspace(0, 1, 12, dtype=np.float32).reshape(3, 4), float_buffer=True)
    path = osl.image_file_for_osl(image, folder=os.fspath(tmp_path))
    assert path.startswith(os.fspath(tmp_path)) and os.path.isfile(path)
    from addon.io.imageio import read_image

    data = read_image(path).pixels
    np.testing.assert_allclose(data[..., 0], np.linspace(0, 1, 12).reshape(3, 4), atol=1e-6)
    mtime = os.path.getmtime(path)
    assert osl.image_file_for_osl(image, folder=os.fspath(tmp_path)) == path
    assert os.path.getmtime(path) == mtime
    # A clean file image is used where it is, never rewritten.
    file_image, file_path = ph.height_image(np.zeros((2, 2)), tmp_path, name="user.exr")
    assert osl.image_file_for_osl(file_image) == os.path.abspath(file_path)
    with pytest.raises(BumpKitError):
        osl.image_file_for_osl(None)


def test_bad_options_are_refused(clean_blender):
    mat = bpy.data.materials.new("bad")
    with pytest.raises(BumpKitError):
        osl.add_parallax_script_node(mat.node_tree, spec("CONE", None), height_file="x.exr")
    with pytest.raises(BumpKitError):
        osl.add_parallax_script_node(mat.node_tree, spec("POM", None, shadow="FUZZY"), height_file="x.exr")
    with pytest.raises(BumpKitError, match="no such height file"):
        osl.add_parallax_script_node(mat.node_tree, spec("POM", None), height_file="/nonexistent/height.exr")
