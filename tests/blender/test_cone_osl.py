# SPDX-License-Identifier: GPL-3.0-or-later
"""CONE in OSL (shaders/bumpkit_cone.osl) against its numpy authority, sphere_trace.cone_step.

The material is built as a user gets it (engine OSL); its Cycles script node is rendered as
emission with one sample. The reference marches the same camera rays with the SAME steps and no
early exit, on the heights and cone ratios of the material's own cone map, so the check covers the
min-corner cone image (one Closest read per step), the early exit and the refinement together.
Maps: noise with sharp steps (repeat, UVs over tile borders), one-texel walls (clamp), and a 16-bit
RGB file whose height is its Rec.709 luminance (repeat).
"""

import os

import numpy as np
import pytest

import parallax_harness as ph
from relief_maps import noise_steps
from specs import spec
from addon.blender import materials, osl
from addon.blender.images import image_to_array
from addon.core import distance as dist
from addon.core import raymarch as rm
from addon.blender.images import load_image
from addon.core.constants import DISTANCE_SLICES, REC709
from addon.core.sphere_trace import cone_step
from addon.io.distance_maps import ensure_cone_map
from addon.io.imageio import write_image

H = 0.12
RES = (64, 56)
STEPS = 24
#: UV units (a texel is about 0.02). Measured with the early exit: median 1.8e-5 / 1.6e-5, 99th
#: percentile 6.1e-5 / 3.2e-5, largest 2.9e-4 / 1.2e-3 (noise-repeat / walls-clamp); with the exit
#: switched off (CONE_EXIT 0 in the shader) the same to two digits, so the exit adds nothing
#: measurable: what is left is Cycles landing within about 0.05 pixel of the pixel centre that the
#: reference's ray starts from, and float32 in the shader. With 5 refine steps the 99th percentile is
#: 4.0e-4 (a bisection can take the other half on a near tie).
UV_MEDIAN = 1e-4
UV_P99 = 3e-4
UV_MAX = 5e-3
UV_P99_REFINED = 2e-3
#: The shading normal (one slope read at the shader's own hit) against raymarch.surface_normal there.
ANGLE_MAX = 5e-5


def _walls(rows, cols):
    """One-texel walls both ways over a gentle slope: the rays a large step would tunnel through."""
    y, x = np.mgrid[0:rows, 0:cols]
    h = 0.2 + 0.3 * x / cols
    h[:, 5::9] = 1.0
    h[3::11, :] = 0.85
    return h


CASES = {"noise-repeat": (noise_steps(40, 48, 11), "REPEAT", (1.5, 1.25), 40.0),
         "walls-clamp": (_walls(36, 44), "CLAMP", (1.0, 1.0), 30.0),
         "rgb-repeat": (noise_steps(30, 36, 5), "REPEAT", (1.0, 1.5), 50.0)}


def _rgb_file(lum, folder):
    """A 16-bit RGB PNG whose Rec.709 luminance is ``lum`` and whose red channel is not."""
    rng = np.random.default_rng(2)
    tint = rng.uniform(-0.08, 0.08, lum.shape + (3,))
    tint -= (tint @ np.asarray(REC709))[..., None]
    codes = np.round(np.clip(lum[..., None] + tint, 0.0, 1.0) * 65535.0).astype(np.uint16)
    path = os.path.join(os.fspath(folder), "height_rgb.png")
    write_image(path, codes, bits=16)
    height = (codes.astype(np.float64) / 65535.0) @ np.asarray(REC709)
    assert np.abs(height - codes[..., 0] / 65535.0).max() > 0.02  # channel 0 alone would differ
    return load_image(path, non_color=True, check_existing=False), height


def _build(case, tmp_path):
    height, wrap, repeat, elevation = CASES[case]
    sc = ph.build_plane_scene(elevation, azimuth_deg=25.0, resolution=RES, uv_repeat=repeat)
    if case.startswith("rgb"):
        img, height = _rgb_file(height, tmp_path)
    else:
        img, _ = ph.height_image(height, tmp_path)
    mat = materials.build_material(sc.plane, spec("CONE", img, height_scale=H, midlevel=1.0, steps=STEPS, wrap=wrap,
                                                  tangent_source="ATTRIBUTE", use_osl=True))
    cone_img, layout = ensure_cone_map(img, wrap=wrap.lower())  # the material's, reused
    assert cone_img.name == mat["bumpkit_cone_map"]
    tiles = dist.unpack_atlas(image_to_array(cone_img)[:, :, 0], layout)
    np.testing.assert_allclose(tiles[0], height, rtol=0, atol=1e-6)  # the cone map's height is the file's
    return sc, mat, tiles, wrap.lower(), img


def _reference(sc, tiles, wrap, refine_steps=0, steps=STEPS):
    uv0, view_ts, hit, _ = sc.rays()

    def march(idx):
        return cone_step(tiles[0], tiles[1], H, 1.0, uv0.reshape(-1, 2)[idx], view_ts.reshape(-1, 3)[idx],
                         steps=steps, wrap=wrap, refine_steps=refine_steps, slices=DISTANCE_SLICES)

    return ph.reference_from_hits(uv0, hit, march)


def _stats(st):
    return {k: v for k, v in st.items() if k != "error"}


@pytest.mark.parametrize("case", list(CASES))
def test_cone_osl_uv_matches_cone_step(clean_blender, tmp_path, case):
    sc, mat, tiles, wrap, img = _build(case, tmp_path)
    node = materials.parallax_node(mat, "CYCLES")
    assert node.bl_idname == "ShaderNodeScript"
    # The min-corner cone image lives in BumpKit's own folder, is named by its contents and reused.
    cone_file = node.inputs["Cone File"].default_value
    assert os.path.isfile(cone_file) and os.path.dirname(cone_file) != os.fspath(tmp_path)
    stamp = os.stat(cone_file).st_mtime_ns
    assert osl.cone_file_for_osl(*ensure_cone_map(img, wrap=wrap))[0] == cone_file
    assert os.stat(cone_file).st_mtime_ns == stamp
    out = ph.render_emission(sc, mat, node.outputs["UV"], "CYCLES", tmp_path / "uv.exr", shading_system=True)
    ref = _reference(sc, tiles, wrap)
    ref.valid &= out[..., 3] > 0.999
    st = ph.compare_uv(out, ref, use_mask=(wrap == "clamp"))
    print(case, _stats(st))
    assert st["valid"] > 0.6 * np.count_nonzero(out[..., 3] > 0.999), _stats(st)
    assert st["median"] < UV_MEDIAN and st["p99"] < UV_P99 and st["max"] < UV_MAX, _stats(st)
    # The rays are shifted by many texels: a march that did nothing would fail by far.
    shift = np.max(np.abs(ref.uv - ref.uv0), axis=-1)[ref.valid] * max(tiles[0].shape)
    assert np.median(shift) > 1.0, np.median(shift)
    if wrap == "repeat":
        assert np.max(ref.uv[ref.valid]) > 1.0  # the hits cross the tile border


def test_cone_osl_exits_early_and_refines(clean_blender, tmp_path):
    """The loop stops before its Steps on most rays; with Refine Steps the bisection matches the
    reference's ``refine_steps``; the normal is raymarch.surface_normal's at the shader's hit."""
    sc, mat, tiles, wrap, _ = _build("noise-repeat", tmp_path)
    node = materials.parallax_node(mat, "CYCLES")
    iters = ph.render_emission(sc, mat, node.outputs["Iterations"], "CYCLES", tmp_path / "it.exr",
                               shading_system=True)
    covered = iters[..., 3] > 0.999
    n = iters[..., 0][covered]
    print("iterations: mean", n.mean(), "max", n.max(), "at Steps", np.mean(n >= STEPS))
    assert n.max() <= STEPS and n.min() >= 1
    # Measured: 13.1 steps of 24 on average, 9 % of the rays use all 24 (all of them with the exit off).
    assert n.mean() < 0.75 * STEPS and np.mean(n >= STEPS) < 0.3
    node.inputs["Refine Steps"].default_value = 5
    out = ph.render_emission(sc, mat, node.outputs["UV"], "CYCLES", tmp_path / "uv_r.exr", shading_system=True)
    ref = _reference(sc, tiles, wrap, refine_steps=5)
    ref.valid &= out[..., 3] > 0.999
    st = ph.compare_uv(out, ref)
    print("refined", _stats(st))
    assert st["median"] < UV_MEDIAN and st["p99"] < UV_P99_REFINED and st["max"] < UV_MAX, _stats(st)
    normal = ph.render_emission(sc, mat, node.outputs["Normal"], "CYCLES", tmp_path / "n.exr", shading_system=True)
    uv = ph.render_emission(sc, mat, node.outputs["UV"], "CYCLES", tmp_path / "uv_n.exr", shading_system=True)
    ok = (uv[..., 3] > 0.999) & (normal[..., 3] > 0.999)
    want = rm.surface_normal(tiles[0], H, uv[ok][:, :2], sc.S, sc.T, sc.N, wrap=wrap)
    got = normal[ok][:, :3].astype(np.float64)
    got /= np.linalg.norm(got, axis=1, keepdims=True)
    angle = np.arccos(np.clip(np.sum(got * want, axis=1), -1.0, 1.0))
    print("normal angle max", angle.max(), "median", np.median(angle))
    assert np.percentile(np.degrees(np.arccos(want[:, 2])), 90) > 10.0  # steep normals, not a flat map
    assert angle.max() < ANGLE_MAX, angle.max()


@pytest.mark.parametrize("case", ["noise-repeat", "walls-clamp"])
def test_one_step_reads_the_footprints_smallest_cone(clean_blender, tmp_path, case):
    """With Steps 1 the depth is ``c (1 - h) H / (g + c)`` at the start UV: the shader's cone read,
    pixel by pixel, is ``min_corners`` there (a read without the half-texel shift fails this)."""
    sc, mat, tiles, wrap, _ = _build(case, tmp_path)
    node = materials.parallax_node(mat, "CYCLES")
    node.inputs["Steps"].default_value = 1
    out = ph.render_emission(sc, mat, node.outputs["Depth"], "CYCLES", tmp_path / "d1.exr", shading_system=True)
    ref = _reference(sc, tiles, wrap, steps=1)
    ok = ref.hit & (out[..., 3] > 0.999)
    rel = np.abs(out[..., 0][ok] - ref.depth[ok]) / np.maximum(ref.depth[ok], 1e-9)
    p90, p99 = np.percentile(rel, [90, 99])
    # Measured (relative depth error): 90th percentile 4.2e-4 / 8.6e-4, 99th 1.0e-3 / 2.5e-3 (noise /
    # walls; Cycles' 0.05 pixel of jitter moves the bilinear height, and near a texel centre the
    # footprint); the Closest read without the half-texel shift gives 0.27 / 0.15 and 0.61 / 0.55.
    print(case, "relative depth error p90 p99", p90, p99)
    assert np.ptp(ref.depth[ok]) > 0.05 * H  # the cones differ across the map
    assert p90 < 5e-3 and p99 < 2e-2, (p90, p99)
