# SPDX-License-Identifier: GPL-3.0-or-later
"""OSL script nodes against the node groups in Cycles (CPU), per parallax technique.

Baseline: the same scene with BUMP (Blender's Bump node), rendered in the same
run with the same shading system (OSL renders the whole scene through OSL, so
BUMP is measured both ways). A 64 px brick height map on a 2 x 2 plane at 30
degrees, 128 x 96 px, 4 samples, best of 3. Ratios only; nothing asserted.
"""

import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests", "support"))
import common  # noqa: E402,F401  (paths)

import bpy  # noqa: E402
import numpy as np  # noqa: E402

import parallax_harness as ph  # noqa: E402
from addon.blender import materials  # noqa: E402
from addon import techniques  # noqa: E402
from specs import spec  # noqa: E402


def _bricks(n=64):
    yy, xx = np.mgrid[0:n, 0:n]
    h = np.ones((n, n), np.float32)
    h[(yy % 16) < 3] = 0.0
    h[((xx + ((yy // 16) % 2) * 16) % 32) < 3] = 0.0
    return h


def main():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    folder = tempfile.mkdtemp(prefix="bumpkit-bench-osl-")
    image, _ = ph.height_image(_bricks(), folder, name="bricks.exr")
    scene = ph.build_plane_scene(30.0, resolution=(128, 96))
    sun = bpy.data.lights.new("sun", "SUN")
    scene.scene.collection.objects.link(bpy.data.objects.new("sun", sun))
    times = {}
    # Blender's Bump node as the baseline, then every technique of the parallax shader.
    for tech in ("BUMP",) + techniques.osl_ids("bumpkit_parallax"):
        for use_osl in (False, True):
            mat = materials.build_material(scene.plane, spec(tech, image, height_scale=0.08, steps=32, min_steps=8,
                                           refine_steps=6, use_osl=use_osl and tech != "BUMP",
                                           tangent_source="ATTRIBUTE"))
            ph.assign_material(scene, mat)
            ph.configure_engine(scene.scene, "CYCLES", shading_system=use_osl)
            scene.scene.cycles.samples = 4
            scene.scene.cycles.max_bounces = 2
            best = float("inf")
            for _ in range(3):
                t0 = time.perf_counter()
                bpy.ops.render.render(write_still=False)
                best = min(best, time.perf_counter() - t0)
            times[f"{tech} {'osl' if use_osl else 'svm'}"] = best
    rows = {}
    for key, value in times.items():
        tech, system = key.split()
        rows[key] = {"seconds": value, "vs_bump_same_system": value / times[f"BUMP {system}"],
                     "vs_bump_svm": value / times["BUMP svm"]}
        if system == "osl" and tech != "BUMP":
            rows[key]["vs_node_group"] = value / times[f"{tech} svm"]
        print(key, {k: round(v, 3) for k, v in rows[key].items()})
    common.save("osl", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
