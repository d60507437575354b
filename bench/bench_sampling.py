# SPDX-License-Identifier: GPL-3.0-or-later
"""Cost of exact bilinear sampling (addon/blender/nodes/sampling.py): EXACT against LINEAR.

Usage: ``.venv/bin/python bench/bench_sampling.py [--quick]``

A 2 x 2 plane seen at 45 degrees whose emission is the mean of ``READS``
height reads along a UV line, one "BumpKit Bilinear" group node per read
inside a shader repeat zone (the way the ray marchers read heights). Per
engine: render time of the EXACT material as a ratio to the LINEAR one
measured in the same run on the same scene (first render, which includes the
shader compile, at 1 sample; and warm: best of the next renders), plus a
baseline without reads. The largest read count per mode that Cycles' SVM compiles in this
loop (a shader that overflows the SVM stack renders black). Cycles 96 x 96 px, warm renders 16 samples; Eevee
64 x 64 px, 1 sample. Node counts of the two group kinds.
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

from addon.blender.nodes import sampling  # noqa: E402
from addon.blender.nodes.common import TreeBuilder  # noqa: E402

QUICK = "--quick" in sys.argv
# 16: the most EXACT reads Cycles compiles in this loop (see svm_limits).
READS = 8 if QUICK else 16
PROBE = (8, 12, 16, 20, 24, 32, 48, 64, 96, 128)
REPEAT = 1 if QUICK else 3


def _material(image, mode):
    mat = bpy.data.materials.new(f"bench {mode}")
    tree = mat.node_tree
    for node in list(tree.nodes):
        tree.nodes.remove(node)
    b = TreeBuilder(tree)
    uv = b.node("ShaderNodeUVMap").outputs["UV"]
    if mode == "NONE":
        return mat, uv
    rin, rout = b.repeat_zone((("Acc", "FLOAT"), ("UV", "VECTOR")), READS)
    b.link(uv, rin.inputs["UV"])
    h = sampling.add_bilinear_node(b, image, rin.outputs["UV"], mode=mode)
    b.link(b.add(rin.outputs["Acc"], h), rout.inputs["Acc"])
    b.link(b.vadd(rin.outputs["UV"], (0.011, 0.007, 0.0)), rout.inputs["UV"])
    mean = b.div(rout.outputs["Acc"], float(READS))
    return mat, b.combine(mean, mean, mean)


def _render(scene, path):
    scene.render.filepath = path
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    return time.perf_counter() - t0


def cost(folder, engine):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    for g in list(bpy.data.node_groups):
        bpy.data.node_groups.remove(g)
    res = (96, 96) if engine == "CYCLES" else (64, 64)
    sc = ph.build_plane_scene(elevation_deg=45.0, resolution=res, uv_repeat=(2.0, 2.0))
    heights = np.random.default_rng(3).random((64, 64)).astype(np.float32)
    image, _ = ph.height_image(heights, folder)
    rows = {}
    for mode in ("NONE", "LINEAR", "EXACT"):
        mat, socket = _material(image, mode)
        path = os.path.join(folder, f"{engine}_{mode}.exr")
        # render_emission sets the engine and adds the emission; its first render is the cold one.
        t0 = time.perf_counter()
        ph.render_emission(sc, mat, socket, engine, path)
        first = time.perf_counter() - t0
        if engine == "CYCLES":
            sc.scene.cycles.samples = 16
        warm, _ = best_of(lambda: _render(sc.scene, path), REPEAT)
        rows[mode] = {"first_s": first, "warm_s": warm}
    for mode in ("NONE", "EXACT"):
        rows[mode]["first_vs_linear"] = rows[mode]["first_s"] / rows["LINEAR"]["first_s"]
        rows[mode]["warm_vs_linear"] = rows[mode]["warm_s"] / rows["LINEAR"]["warm_s"]
    return rows


def svm_limits(folder):
    """Largest read count per mode that Cycles' SVM compiles here (a failed shader renders 0)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = ph.build_plane_scene(elevation_deg=45.0, resolution=(16, 16), uv_repeat=(2.0, 2.0))
    image, _ = ph.height_image(np.full((64, 64), 0.5, np.float32), folder)
    global READS
    keep, limits = READS, {}
    for mode in sampling.MODES:
        limits[mode] = 0
        for n in PROBE:
            READS = n
            mat, socket = _material(image, mode)
            px = ph.render_emission(sc, mat, socket, "CYCLES", os.path.join(folder, "probe.exr"))
            if abs(float(np.median(px[..., 0][px[..., 3] > 0.999])) - 0.5) > 1e-3:
                break
            limits[mode] = n
    READS = keep
    return limits


def node_counts(folder):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    image, _ = ph.height_image(np.zeros((8, 8), np.float32), folder)
    return {mode: len(sampling.ensure_bilinear_group(image, mode=mode).nodes) for mode in sampling.MODES}


def main():
    out = {"reads": READS, "repeat": REPEAT}
    with tempfile.TemporaryDirectory() as folder:
        out["nodes_per_group"] = node_counts(folder)
        if not QUICK:
            out["cycles_svm_max_reads"] = svm_limits(folder)
            print("Cycles SVM: most reads that compile:", out["cycles_svm_max_reads"], flush=True)
        for engine in ("CYCLES", ph.eevee_engine()):
            out[engine] = cost(folder, engine)
            print(engine, {k: {kk: round(vv, 3) for kk, vv in v.items()} for k, v in out[engine].items()},
                  flush=True)
    print("nodes per group:", out["nodes_per_group"])
    save("sampling", out)


if __name__ == "__main__":
    main()
