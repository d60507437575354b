# SPDX-License-Identifier: GPL-3.0-or-later
"""Distance maps: Danielsson's transform, the baker, and the PPDM shader's cost.

Ratios, each against a baseline measured in the same run (goals from issue 5):

- transform: ``core.distance.danielsson`` on the 256 x 256 x 16 solid volume
  of a procedural brick-and-noise height map vs
  ``scipy.ndimage.distance_transform_edt`` (exact, C) on the same mask:
  time ratio (goal <= 3x), largest error (goal < 0.3 voxel), mean error
  (goal < 0.01 voxel).
- baker end to end: ``distance_maps.bake_distance_file`` (16-bit PNG in, 16-bit
  PNG atlas + sidecar out) vs the transform alone.
- convergence (numpy references, no timing): hit-UV error against a
  brute-force relief march, per step count, for PPDM with and without the
  6 refinement steps, CONE (cone step mapping, cone radius 32), RELIEF and POM.
- shader: render time of a 96 x 96 plane with the PPDM group (16 steps + 6
  refinement) and the CONE group (16 steps) vs the RELIEF group with 16 linear + 6 bisection steps, Cycles
  (first render 1 sample for the compile, then 4 samples) and Eevee (1
  sample), same scene, interleaved, shaders compiled before timing, same run.

Usage: ``.venv/bin/python bench/bench_distance.py [--repeat R] [--no-render]``
"""

import argparse
import os
import sys
import tempfile
import time

import numpy as np

from common import best_of, save  # noqa: E402  (sets up paths)

from addon.io import distance_maps, imageio  # noqa: E402
from addon.core import distance as dist  # noqa: E402


def brick_height(size=256):
    """Bricks (rows of 32 x 16 texel bricks, staggered) with mortar grooves and noise."""
    y, x = np.mgrid[0:size, 0:size]
    row = y // 16
    off = np.where(row % 2 == 0, 0, 16)
    h = np.full((size, size), 0.85)
    mortar = ((y % 16) < 2) | (((x + off) % 32) < 2)
    h[mortar] = 0.15
    rng = np.random.default_rng(1)
    # Per-brick tilt and surface noise, so the volume is not a stack of planes.
    tilt = rng.uniform(-0.1, 0.1, (size // 16 + 1, size // 32 + 2))
    h += np.where(mortar, 0.0, tilt[row, (x + off) // 32] * ((x + off) % 32) / 32.0)
    h += rng.normal(0.0, 0.03, h.shape)
    return np.clip(h, 0.0, 1.0)


def bench_transform(repeat):
    from scipy import ndimage

    h = brick_height(256)
    solid = dist.height_to_solid(h, 16)
    # Interleaved (the machine is shared and its load drifts): best of each.
    t_ours = t_edt = float("inf")
    for _ in range(repeat):
        t, ours = best_of(lambda: dist.danielsson(solid), 1)
        t_ours = min(t_ours, t)
        t, exact = best_of(lambda: ndimage.distance_transform_edt(~solid), 1)
        t_edt = min(t_edt, t)
    err = ours - exact
    # A smooth field too: there vector propagation does make small errors.
    y, x = np.mgrid[0:256, 0:256]
    waves = np.clip(0.5 + 0.25 * np.sin(x / 9.0) * np.cos(y / 13.0) + 0.2 * ((x // 32 + y // 16) % 2), 0, 1)
    wsolid = dist.height_to_solid(waves, 16)
    werr = dist.danielsson(wsolid) - ndimage.distance_transform_edt(~wsolid)
    return {
        "waves_max_error_voxels": float(werr.max()),
        "waves_mean_error_voxels": float(werr.mean()),
        "shape": list(solid.shape),
        "danielsson_s": t_ours,
        "scipy_edt_s": t_edt,
        "time_ratio": t_ours / t_edt,
        "max_error_voxels": float(err.max()),
        "mean_error_voxels": float(err.mean()),
        "min_error_voxels": float(err.min()),
        "voxels_wrong": int(np.count_nonzero(err > 1e-9)),
    }, h, t_ours


def bench_baker(h, t_transform, repeat):
    with tempfile.TemporaryDirectory() as tmp:
        src = os.path.join(tmp, "bricks.png")
        imageio.write_image(src, h.astype(np.float32), bits=16)
        out = os.path.join(tmp, "atlas.png")

        def run():
            distance_maps.bake_distance_file(src, out, slices=16, bits=16, overwrite=True)

        t_bake, _ = best_of(run, repeat)
    # The baker adds wrap padding (D texels per side) to the transform.
    return {"bake_s": t_bake, "bake_vs_transform": t_bake / t_transform}


def bench_convergence():
    """Numpy references only: hit-UV error vs a brute-force relief march, by steps.

    Bricks (128 x 128, H = 0.1 on a 2 x 2 plane), 2000 rays per elevation;
    PPDM (16 slices) with 4..32 sphere-tracing steps, and RELIEF / POM with
    the same numbers of linear steps (RELIEF + 6 bisection steps) for scale.
    Errors in texels of the height map (median, 99th percentile).
    """
    from addon.core import raymarch as rm
    from addon.core.sphere_trace import cone_step, sphere_trace

    h = brick_height(128)
    H = 0.1
    atlas, layout = dist.pack_atlas(dist.distance_volume(h, 16))
    cones = dist.cone_ratios(h, 32)
    rng = np.random.default_rng(2)
    out = {}
    for elevation in (45, 20):
        n = 2000
        el = np.radians(elevation)
        az = rng.uniform(0, 2 * np.pi, n)
        e = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.full(n, np.sin(el))], 1)
        v = rm.view_to_texture(e, (2.0, 0, 0), (0, 2.0, 0), (0, 0, 1))
        uv0 = rng.random((n, 2))
        ref, _, _ = rm.relief(h, H, 1.0, uv0, v, steps=1024, refine_steps=12)

        def texels(uv):
            err = np.abs(uv - ref).max(axis=1) * 128
            return [round(float(np.median(err)), 4), round(float(np.percentile(err, 99)), 3)]

        for steps in (4, 8, 16, 32):
            out[f"{elevation}deg_PPDM_{steps}"] = texels(sphere_trace(atlas, layout, H, 1.0, uv0, v, steps)[0])
            out[f"{elevation}deg_PPDM_{steps}+6"] = texels(
                sphere_trace(atlas, layout, H, 1.0, uv0, v, steps, height=h, refine_steps=6)[0])
            out[f"{elevation}deg_CONE_{steps}"] = texels(cone_step(h, cones, H, 1.0, uv0, v, steps)[0])
            out[f"{elevation}deg_RELIEF_{steps}+6"] = texels(rm.relief(h, H, 1.0, uv0, v, steps, 6)[0])
            out[f"{elevation}deg_POM_{steps}"] = texels(rm.pom(h, H, 1.0, uv0, v, max(1, steps // 4), steps)[0])
        for slices in (32, 64):
            a, lay = dist.pack_atlas(dist.distance_volume(h, slices))
            out[f"{elevation}deg_PPDM_D{slices}_{slices}"] = texels(sphere_trace(a, lay, H, 1.0, uv0, v, slices)[0])
    return out


def bench_render(repeat):
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests", "support"))
    from specs import group_spec
    import bpy

    import parallax_harness as ph
    from addon.blender.nodes import parallax as px
    from addon.blender.nodes.cone import ensure_cone_group
    from addon.blender.nodes.ppdm import ensure_ppdm_group

    bpy.ops.wm.read_factory_settings(use_empty=True)
    results = {}
    h = brick_height(128).astype(np.float32)
    with tempfile.TemporaryDirectory() as tmp:
        sc = ph.build_plane_scene(elevation_deg=35, resolution=(96, 96))
        img, _ = ph.height_image(h, tmp)
        atlas, layout = distance_maps.ensure_distance_atlas(img, slices=16)
        t0 = time.perf_counter()
        cone_img, cone_layout = distance_maps.ensure_cone_map(img, radius=32)
        results["cone_map_bake_s"] = time.perf_counter() - t0
        # 16 steps each; RELIEF (the parallax family's searching technique) as the baseline.
        groups = {}
        groups["CONE"] = ensure_cone_group(group_spec("CONE", img, steps=16, tangent_source="ATTRIBUTE"),
                                           cone_img, cone_layout)
        groups["PPDM"] = ensure_ppdm_group(group_spec("PPDM", img, steps=16, tangent_source="ATTRIBUTE"),
                                           atlas, layout)
        groups["RELIEF"] = px.ensure_parallax_group(group_spec("RELIEF", img, steps=16, refine_steps=6,
                                                               tangent_source="ATTRIBUTE"))
        results["nodes"] = {k: px.count_nodes(g) for k, g in groups.items()}
        for engine in ("CYCLES", ph.eevee_engine()):
            mats = {}
            for name, group in groups.items():
                mat = bpy.data.materials.new(f"bench {name}")
                nt = mat.node_tree
                uvn = nt.nodes.new("ShaderNodeUVMap")
                gn = nt.nodes.new("ShaderNodeGroup")
                gn.node_tree = group
                gn.inputs["Height Scale"].default_value = 0.1
                nt.links.new(uvn.outputs["UV"], gn.inputs["UV"])
                mats[name] = (mat, gn)
            times = {name: float("inf") for name in groups}
            # The first render of each builds its emission set-up and compiles
            # its shader (not timed); then interleaved renders of the unchanged
            # materials, best of ``repeat``.
            for name, (mat, gn) in mats.items():
                ph.render_emission(sc, mat, gn.outputs["UV"], engine, os.path.join(tmp, f"{engine}_{name}.exr"))
            if engine == "CYCLES":
                sc.scene.cycles.samples = 4
            for name, (mat, gn) in mats.items():  # compile again with 4 samples / warm the caches
                ph.assign_material(sc, mat)
                bpy.ops.render.render(write_still=False)
            for _ in range(repeat):
                for name, (mat, gn) in mats.items():
                    ph.assign_material(sc, mat)
                    t0 = time.perf_counter()
                    bpy.ops.render.render(write_still=False)
                    times[name] = min(times[name], time.perf_counter() - t0)
            for name, t in times.items():
                results[f"{engine}_{name}_s"] = t
            results[f"{engine}_PPDM_vs_RELIEF"] = results[f"{engine}_PPDM_s"] / results[f"{engine}_RELIEF_s"]
            results[f"{engine}_CONE_vs_RELIEF"] = results[f"{engine}_CONE_s"] / results[f"{engine}_RELIEF_s"]
    return results


def main(argv):
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--no-render", action="store_true")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    transform, h, t_ours = bench_transform(args.repeat)
    print("transform:", transform)
    baker = bench_baker(h, t_ours, args.repeat)
    print("baker:", baker)
    data = {"transform": transform, "baker": baker}
    data["convergence_texels_median_p99"] = bench_convergence()
    print("convergence (texels, median / p99):", data["convergence_texels_median_p99"])
    if not args.no_render:
        data["render"] = bench_render(args.repeat)
        print("render:", data["render"])
    data["wall_s"] = time.perf_counter() - t0
    save("distance", data)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
