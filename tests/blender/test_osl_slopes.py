# SPDX-License-Identifier: GPL-3.0-or-later
"""The OSL shaders' shading normal (one read of the slope file) against raymarch.surface_normal.

Each render gives the shader's own hit UV and its normal from the same shading
points (same seed, one sample); the reference normal is the four-read central
difference of :func:`addon.core.raymarch.surface_normal` at that UV, so the
check isolates the slope read from the march.
"""

import os

import bpy
import numpy as np
import pytest

from specs import spec
import parallax_harness as ph
from relief_maps import noise_steps
from addon.blender import osl
from addon.core import raymarch as rm
from addon.core.constants import REC709
from addon.core.errors import BumpKitError
from addon.io.imageio import write_image

RES = (72, 60)
# Measured: largest angle error 7.6e-6 rad, median 3.4e-7 (float32 shader arithmetic and texture weights);
# sampling the clamp image without its ring gives 0.65 rad at the borders of these maps.
ANGLE_MAX = 5e-5
ANGLE_MEDIAN = 5e-6


def _render(scene, technique, height_file, wrap, tmp_path, name, H=0.15):
    mat = bpy.data.materials.new(name)
    node = osl.add_parallax_script_node(
        mat.node_tree, spec(technique, None, tangent_source="ATTRIBUTE", height_scale=H, midlevel=1.0, steps=24,
                            wrap=wrap), height_file=height_file, scene=scene.scene)
    uv = ph.render_emission(scene, mat, node.outputs["UV"], "CYCLES", tmp_path / f"{name}_uv.exr",
                            shading_system=True)
    normal = ph.render_emission(scene, mat, node.outputs["Normal"], "CYCLES", tmp_path / f"{name}_n.exr",
                                shading_system=True)
    return uv, normal, node


def _angles(height, H, scene, uv, normal, wrap):
    covered = (uv[..., 3] > 0.999) & (normal[..., 3] > 0.999)
    ref = rm.surface_normal(height, H, uv[covered][:, :2], scene.S, scene.T, scene.N, wrap=wrap)
    got = normal[covered][:, :3].astype(np.float64)
    got /= np.linalg.norm(got, axis=1, keepdims=True)
    cos = np.clip(np.sum(got * ref, axis=1), -1.0, 1.0)
    return np.arccos(cos), uv[covered][:, :2], ref


def test_pom_normal_repeat(clean_blender, tmp_path):
    height = noise_steps(40, 48, seed=11)
    scene = ph.build_plane_scene(45.0, azimuth_deg=25.0, resolution=RES, uv_repeat=(1.5, 1.25))
    _, path = ph.height_image(height, tmp_path)
    uv, normal, node = _render(scene, "POM", path, "REPEAT", tmp_path, "rep")
    angle, hit_uv, ref = _angles(height, 0.15, scene, uv, normal, "repeat")
    assert angle.size > 0.5 * RES[0] * RES[1]
    assert np.any(hit_uv > 1.0) and np.any(hit_uv < 0.0)  # the hit UVs cross the tile borders
    assert np.percentile(np.degrees(np.arccos(ref[:, 2])), 90) > 20.0  # steep normals, not a flat map
    assert np.max(angle) < ANGLE_MAX and np.median(angle) < ANGLE_MEDIAN, (np.max(angle), np.median(angle))
    assert os.path.dirname(node.inputs["Slope File"].default_value) != os.fspath(tmp_path)


def test_pom_normal_clamp_rgb_file(clean_blender, tmp_path):
    """Clamp with a 16-bit RGB PNG (the height is its Rec.709 luminance), UVs near every border."""
    rows, cols = 20, 24  # big texels: many pixels within half a texel of a border
    rng = np.random.default_rng(4)
    lum = noise_steps(rows, cols, seed=7)
    tint = rng.uniform(-0.08, 0.08, (rows, cols, 3))
    tint -= (tint @ np.asarray(REC709))[..., None]  # colours whose luminance is the height
    rgb = np.clip(lum[..., None] + tint, 0.0, 1.0)
    codes = np.round(rgb * 65535.0).astype(np.uint16)
    path = os.fspath(tmp_path / "height_rgb.png")
    write_image(path, codes, bits=16)
    height = (codes.astype(np.float64) / 65535.0) @ np.asarray(REC709)
    assert np.abs(height - codes[..., 0] / 65535.0).max() > 0.02  # channel 0 alone would differ
    scene = ph.build_plane_scene(50.0, azimuth_deg=-30.0, resolution=RES, size=(2.0, 2.0))
    uv, normal, _ = _render(scene, "POM", path, "CLAMP", tmp_path, "clamp")
    angle, hit_uv, _ = _angles(height, 0.15, scene, uv, normal, "clamp")
    half = 0.5 / np.array([cols, rows])
    border = np.any((np.abs(hit_uv) < half) | (np.abs(hit_uv - 1.0) < half), axis=1)
    assert border.sum() > 20, border.sum()
    assert np.max(angle) < ANGLE_MAX and np.median(angle) < ANGLE_MEDIAN, (np.max(angle), np.median(angle))
    assert np.max(angle[border]) < ANGLE_MAX


def test_slope_file_reused_and_private(clean_blender, tmp_path):
    height = noise_steps(8, 10, seed=1)
    _, path = ph.height_image(height, tmp_path)
    first, transform = osl.slope_file_for_osl(path, "clamp")
    assert os.path.dirname(first) == os.path.abspath(osl.user_folder())
    assert transform == pytest.approx((10 / 12, 1 / 12, 8 / 10, 1 / 10))
    mtime = os.stat(first).st_mtime_ns
    again, _ = osl.slope_file_for_osl(path, "CLAMP")
    assert again == first and os.stat(again).st_mtime_ns == mtime
    repeat, transform = osl.slope_file_for_osl(path, "repeat")
    assert repeat != first and transform == (1.0, 0.0, 1.0, 0.0)
    assert sorted(os.listdir(tmp_path)) == ["height.exr"]  # nothing written beside the user's file
    with pytest.raises(BumpKitError, match="no such height file"):
        osl.slope_file_for_osl(tmp_path / "missing.exr", "repeat")


@pytest.mark.parametrize("wrap", ["repeat", "clamp"])
def test_ppdm_normal(clean_blender, tmp_path, wrap):
    """The PPDM shader's normal reads the same slope file."""
    from addon.io import distance_maps

    height = noise_steps(32, 32, seed=21)
    scene = ph.build_plane_scene(45.0, azimuth_deg=15.0, resolution=RES)
    img, path = ph.height_image(height, tmp_path)
    atlas, layout = distance_maps.ensure_distance_atlas(img, slices=8, wrap=wrap)
    mat = bpy.data.materials.new("ppdm")
    node = osl.add_ppdm_script_node(mat.node_tree, spec("PPDM", img, height_scale=0.15, steps=12,
                                                        tangent_source="ATTRIBUTE", wrap=wrap.upper()),
                                    atlas, layout, scene=scene.scene, height_file=path)
    uv = ph.render_emission(scene, mat, node.outputs["UV"], "CYCLES", tmp_path / "p_uv.exr", shading_system=True)
    normal = ph.render_emission(scene, mat, node.outputs["Normal"], "CYCLES", tmp_path / "p_n.exr",
                                shading_system=True)
    angle, _, ref = _angles(height, 0.15, scene, uv, normal, wrap)
    assert angle.size > 0.5 * RES[0] * RES[1]
    assert np.percentile(np.degrees(np.arccos(ref[:, 2])), 90) > 20.0
    assert np.max(angle) < ANGLE_MAX and np.median(angle) < ANGLE_MEDIAN, (np.max(angle), np.median(angle))


def test_ppdm_reads_the_luminance_of_an_rgb_height(clean_blender, tmp_path):
    """PPDM's march and refinement read an RGB height file as its Rec.709 luminance (conventions):
    the refined hit lies on the luminance relief, not on channel 0's."""
    from addon.core.texture import sample_bilinear
    from addon.io import distance_maps

    rows = cols = 32
    rng = np.random.default_rng(9)
    lum = noise_steps(rows, cols, seed=11)
    tint = rng.uniform(-0.1, 0.1, (rows, cols, 3))
    tint -= (tint @ np.asarray(REC709))[..., None]
    codes = np.round(np.clip(lum[..., None] + tint, 0.0, 1.0) * 65535.0).astype(np.uint16)
    path = os.fspath(tmp_path / "ppdm_rgb.png")
    write_image(path, codes, bits=16)
    height = (codes.astype(np.float64) / 65535.0) @ np.asarray(REC709)
    red = codes[..., 0] / 65535.0
    img = bpy.data.images.load(path)
    img.colorspace_settings.name = "Non-Color"
    H = 0.15
    scene = ph.build_plane_scene(50.0, azimuth_deg=25.0, resolution=(48, 40))
    atlas, layout = distance_maps.ensure_distance_atlas(img, slices=8, wrap="repeat")
    mat = bpy.data.materials.new("ppdm_rgb")
    node = osl.add_ppdm_script_node(mat.node_tree, spec("PPDM", img, height_scale=H, steps=16, refine_steps=8,
                                                        tangent_source="ATTRIBUTE"),
                                    atlas, layout, scene=scene.scene, height_file=path)
    uv = ph.render_emission(scene, mat, node.outputs["UV"], "CYCLES", tmp_path / "q_uv.exr", shading_system=True)
    depth = ph.render_emission(scene, mat, node.outputs["Depth"], "CYCLES", tmp_path / "q_d.exr",
                               shading_system=True)
    covered = (uv[..., 3] > 0.999) & (depth[..., 3] > 0.999)
    s, t = uv[covered][:, 0], uv[covered][:, 1]
    z_hit = -depth[covered][:, 0].astype(np.float64)
    on_lum = np.abs(z_hit - (sample_bilinear(height, s, t, "repeat") - 1.0) * H)
    on_red = np.abs(z_hit - (sample_bilinear(red, s, t, "repeat") - 1.0) * H)
    assert covered.sum() > 500
    # Refinement: 8 bisections of H / 8 leave H / 2048; steep steps make a few pixels worse.
    assert np.median(on_lum) < 1e-3 * H, np.median(on_lum)
    assert np.median(on_red) > 5 * np.median(on_lum)
