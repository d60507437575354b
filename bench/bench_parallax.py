# SPDX-License-Identifier: GPL-3.0-or-later
"""Parallax family: build and render cost against BUMP, node counts, error vs steps.

Usage: ``.venv/bin/python bench/bench_parallax.py [--quick]``

* Per technique and engine: material build time (Python node creation) and
  render time (first render of the material: includes the shader compile;
  warm: best of the next renders), each as a ratio to BUMP measured in the
  same run on the same scene (a 2 x 2 plane seen at 45 degrees, a sun; Cycles 96 x 96 px,
  16 samples; Eevee 64 x 64 px, 1 sample, no shadow maps).
* Node count of each group (nested step groups counted per instance) for the
  repeat-zone and the unrolled variants.
* Error against the numpy reference as the step count grows (Cycles, UV
  emission, 48 px, 20 degrees): median / p99 UV error of the steps-N render
  against a 256-step reference (what more steps buy), and against the
  reference at the same N (exactness), up to 128 steps (the render time
  includes Cycles' compile, which grows with the square of the steps).
"""

import os
import sys
import tempfile
import time

from common import best_of, save  # noqa: F401  (sets paths)

import bpy
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests", "support"))
import parallax_harness as ph  # noqa: E402

import addon  # noqa: E402
from addon import techniques  # noqa: E402
from addon.blender import materials  # noqa: E402
from addon.blender.nodes import parallax as px  # noqa: E402
import specs  # noqa: E402
from specs import group_spec, spec  # noqa: E402

QUICK = "--quick" in sys.argv
#: Every shading and parallax technique but the flat baseline.
TECHS = tuple(t.id for t in techniques.TABLE if t.family in (techniques.SHADING, techniques.PARALLAX)
              and t.id != "FLAT")
#: The parallax techniques that search (their step count matters).
SEARCHING = tuple(t.id for t in techniques.select(family=techniques.PARALLAX) if t.uses("steps"))
H, M = 0.15, 1.0


def _height():
    yy, xx = np.mgrid[0:64, 0:64] / 64.0
    h = 0.5 + 0.5 * np.sin(2 * np.pi * xx * 3) * np.cos(2 * np.pi * yy * 3)
    h[16:32, 16:32] = 0.0
    return h.astype(np.float32)


def _scene(folder, resolution=(64, 64), elevation=45.0):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    for g in list(bpy.data.node_groups):
        bpy.data.node_groups.remove(g)
    sc = ph.build_plane_scene(elevation_deg=elevation, resolution=resolution)
    img, _ = ph.height_image(_height(), folder)
    bpy.ops.object.light_add(type="SUN", rotation=(0.6, 0.2, 0.4))
    return sc, img


def _render(scene, path):
    scene.render.filepath = path
    scene.render.image_settings.file_format = "PNG"
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    return time.perf_counter() - t0


def cost(folder, engine, repeat):
    sc, img = _scene(folder, resolution=(96, 96) if engine == "CYCLES" else (64, 64))
    scene = sc.scene
    ph.configure_engine(scene, engine)
    if engine == "CYCLES":
        scene.cycles.samples = 16
        scene.cycles.max_bounces = 1
    else:
        # Software GL: shadow maps would dominate the frame time.
        bpy.data.objects["Sun"].data.use_shadow = False
    rows = {}
    for tech in TECHS + ("POM_LINEAR",):
        sc.plane.data.materials.clear()
        t0 = time.perf_counter()
        # Materials read the height EXACT by default; POM_LINEAR shows one Linear read instead.
        materials.build_material(sc.plane, spec(tech.replace("_LINEAR", ""), img, height_scale=H, midlevel=M, steps=32,
                                 min_steps=8, refine_steps=6,
                                 sampling="LINEAR" if tech.endswith("_LINEAR") else "EXACT"))
        build = time.perf_counter() - t0
        first = _render(scene, os.path.join(folder, f"{tech}_{engine}_first.png"))
        warm = min(_render(scene, os.path.join(folder, f"{tech}_{engine}.png")) for _ in range(repeat))
        rows[tech] = {"build_s": build, "first_render_s": first, "warm_render_s": warm}
        print(f"{engine:14s} {tech:17s} build {build * 1e3:7.1f} ms  first {first:6.2f} s  warm {warm:6.3f} s",
              flush=True)
    base = rows["BUMP"]
    for tech, r in rows.items():
        r["build_ratio"] = r["build_s"] / base["build_s"]
        r["first_ratio"] = r["first_render_s"] / base["first_render_s"]
        r["warm_ratio"] = r["warm_render_s"] / base["warm_render_s"]
    return rows


def node_counts(folder):
    _, img = _scene(folder)
    out = {}
    for tech in px.TECHNIQUES:
        rep = px.ensure_parallax_group(group_spec(tech, img, loop="REPEAT", steps=32, refine_steps=6))
        unr = px.ensure_parallax_group(group_spec(tech, img, loop="UNROLLED", steps=32, refine_steps=6))
        t0 = time.perf_counter()
        px.ensure_parallax_group(group_spec(tech, img, loop="UNROLLED", steps=64, refine_steps=6, shadow="HARD",
                                 shadow_steps=16))
        unr_time = time.perf_counter() - t0
        out[tech] = {"repeat": px.count_nodes(rep), "unrolled32": px.count_nodes(unr),
                     "unrolled64_shadow16_build_s": unr_time}
        print(f"nodes {tech:17s} repeat {out[tech]['repeat']:5d}  unrolled(32) {out[tech]['unrolled32']:5d}"
              f"  build unrolled(64)+shadow {unr_time * 1e3:.0f} ms", flush=True)
    return out


def steps_sweep(folder):
    sc, img = _scene(folder, resolution=(48, 48), elevation=20.0)
    hgt = _height()
    out = {}
    fine = {t: ph.reference(sc, t, hgt, H, M, steps=256, min_steps=256, refine_steps=8) for t in SEARCHING}
    for tech in SEARCHING:
        g = px.ensure_parallax_group(group_spec(tech, img, tangent_source="ATTRIBUTE"))
        for n in (4, 8, 16, 32, 64, 128):
            mat, node = specs.group_material(g, {"Height Scale": H, "Midlevel": M, "Steps": n}, "sweep")
            if tech == "POM":
                node.inputs["Min Steps"].default_value = max(1, n // 4)
            t0 = time.perf_counter()
            rendered = ph.render_emission(sc, mat, node.outputs["UV"], "CYCLES", os.path.join(folder, "sweep.exr"))
            dt = time.perf_counter() - t0
            cover = rendered[..., 3] > 0.999
            same = ph.reference(sc, tech, hgt, H, M, steps=n, min_steps=max(1, n // 4), refine_steps=6)
            same.valid &= cover
            st_same = ph.compare_uv(rendered, same)
            ref = fine[tech]
            ref.valid = ref.hit & cover
            st_fine = ph.compare_uv(rendered, ref)
            out[f"{tech}_{n}"] = {"vs_fine_median": st_fine["median"], "vs_fine_p99": st_fine["p99"],
                                  "vs_same_median": st_same["median"], "vs_same_max": st_same["max"],
                                  "render_s": dt}
            print(f"steps {tech:6s} {n:3d}: vs 256-step ref median {st_fine['median']:.2e} p99 {st_fine['p99']:.2e}"
                  f" | vs same-N ref median {st_same['median']:.1e} max {st_same['max']:.1e} | {dt:.2f} s",
                  flush=True)
            bpy.data.materials.remove(mat)
    return out


def main():
    addon.register()
    results = {"blender": ".".join(map(str, bpy.app.version))}
    with tempfile.TemporaryDirectory() as folder:
        results["nodes"] = node_counts(folder)
        results["steps"] = steps_sweep(folder)
        results["cycles"] = cost(folder, "CYCLES", 1 if QUICK else 3)
        results["eevee"] = cost(folder, ph.eevee_engine(), 1 if QUICK else 2)
    for engine in ("cycles", "eevee"):
        print(f"\n{engine}: ratios to BUMP (build / first render / warm render)")
        for tech, r in results[engine].items():
            print(f"  {tech:17s} {r['build_ratio']:6.2f} {r['first_ratio']:6.2f} {r['warm_ratio']:6.2f}")
    save("parallax", results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
