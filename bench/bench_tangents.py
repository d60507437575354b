# SPDX-License-Identifier: GPL-3.0-or-later
"""Tangent frames: speed of the LENGYEL operator against Mesh.calc_tangents, and angle errors.

    .venv/bin/python bench/bench_tangents.py [--size 500] [--repeat 3]

Speed: a grid of size x size quads (500: 1,000,000 corners) with bumps and
smooth normals. Timed in N interleaved rounds (best of each), in the same run:
  * baseline: ``Mesh.calc_tangents()`` (Blender's C++ MikkTSpace, result left in Blender);
  * ``bumpkit.compute_tangents(method='LENGYEL')``: mesh reading, numpy core and
    attribute writing, through the operator;
  * ``bumpkit.compute_tangents(method='MIKKTSPACE')``: calc_tangents plus reading
    its result and writing the same attributes (what a user of MikkTSpace frames pays).
Ratios are against the baseline of the same run. Also reported: the LENGYEL
stages (read, numpy core, write; CPU s), and two checks that the fast paths give
the plain paths' results on this mesh (all-quad solve vs general fan solve;
representative grouping vs a full sort over all grouping keys).

Angles (degrees, mean / 95th percentile / max of the angle between unit tangents t'):
against the analytic frame of a UV sphere zone, a cylinder and a sheared plane, and
against Blender's MikkTSpace on Suzanne (quads) and Suzanne subdivided twice.
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402  (sets up paths)

sys.path.insert(0, os.path.join(common.ROOT, "tests", "support"))

import bpy  # noqa: E402
import numpy as np  # noqa: E402

import addon  # noqa: E402
from addon.blender import mesh as mesh_glue  # noqa: E402
from blender_scenes import bumpy_grid  # noqa: E402
from tangent_meshes import angle_deg, cylinder, plane, sphere_zone, tangent_space_reference  # noqa: E402

METHODS = ("LENGYEL", "APPROXIMATE", "CHEAT", "MIKKTSPACE")


def _grid_object(size):
    obj = bumpy_grid(size, 0.1, 7, 5)
    me = obj.data
    me.update()
    me.shade_smooth()
    return obj


def speed(size, repeat):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    obj = _grid_object(size)
    me = obj.data

    def baseline():
        me.calc_tangents()

    def ours(method):
        def run():
            assert bpy.ops.bumpkit.compute_tangents(method=method, space="TANGENT") == {"FINISHED"}
        return run

    # Interleaved rounds, best of each: the machine's load changes within seconds,
    # so every round times all three back to back. CPU time (this process) is
    # reported too: it is far less disturbed by the other processes on the machine.
    wall = {"base": float("inf"), "ours": float("inf"), "mikk": float("inf")}
    cpu = dict(wall)
    for _ in range(repeat):
        for key, fn in (("base", baseline), ("ours", ours("LENGYEL")), ("mikk", ours("MIKKTSPACE"))):
            w0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[key] = min(wall[key], time.perf_counter() - w0)
            cpu[key] = min(cpu[key], time.process_time() - c0)
        me.free_tangents()
    # Where the operator's time goes (best of the same number of rounds, CPU s).
    from addon.core import tangents as core_tangents

    stages = {"read": float("inf"), "core": float("inf"), "write": float("inf")}
    for _ in range(repeat):
        c0 = time.process_time()
        arrays = mesh_glue.read_arrays(me)
        arrays.pop("uv_map")
        c1 = time.process_time()
        frames = core_tangents.compute_tangents(method="LENGYEL", space="TANGENT", **arrays)
        c2 = time.process_time()
        mesh_glue.write_frames(me, frames.tangent, frames.bitangent)
        c3 = time.process_time()
        for key, dt in (("read", c1 - c0), ("core", c2 - c1), ("write", c3 - c2)):
            stages[key] = min(stages[key], dt)
    # The fast paths against the plain ones on this mesh: the all-quad solve
    # against the general fan path, and the representative grouping against a
    # full sort over all keys (both must give the same numbers / partition).
    posT = np.ascontiguousarray(np.asarray(arrays["positions"], np.float64).T)
    cv = np.asarray(arrays["corner_verts"], np.int64)
    uvT = np.ascontiguousarray(np.asarray(arrays["uvs"], np.float64).T)
    fast = core_tangents._lengyel_quads(posT, cv, uvT)
    plain = core_tangents._lengyel_corners(np.take(posT, cv, axis=1), uvT, arrays["poly_sizes"], cv.size)
    dev = max(float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)) for a, b in zip(fast, plain))
    n = core_tangents._unit_normals_from_rows(arrays["normals"])
    handed = core_tangents._handedness(n, fast[0], fast[1], fast[2] > 0)
    gid, _, _ = core_tangents._corner_groups(cv, uvT, n, handed)
    full = core_tangents._group_ids([cv] + core_tangents._quantized_keys(uvT, n, handed))
    _, a_first = np.unique(gid, return_inverse=True)
    pairs = np.unique(np.stack([a_first, full]), axis=1).shape[1]
    same_partition = pairs == np.unique(full).size == np.unique(gid).size
    return {
        "corners": len(me.loops),
        "wall_s": wall,
        "cpu_s": cpu,
        "lengyel_stages_cpu_s": stages,
        "quad_path_vs_fan_path_max_rel_dev": dev,
        "grouping_equals_full_sort": bool(same_partition),
        "ratio_lengyel_vs_calc_tangents_wall": wall["ours"] / wall["base"],
        "ratio_lengyel_vs_calc_tangents_cpu": cpu["ours"] / cpu["base"],
        "ratio_lengyel_vs_mikktspace_operator_wall": wall["ours"] / wall["mikk"],
        "ratio_lengyel_vs_mikktspace_operator_cpu": cpu["ours"] / cpu["mikk"],
    }


def _stats(err):
    return [float(err.mean()), float(np.percentile(err, 95)), float(err.max())]


def analytic_errors():
    rows = {m: {} for m in METHODS}
    for label, m in (("sphere", sphere_zone(96, 48)), ("cylinder", cylinder(64, 8)),
                     ("sheared plane", plane([[2.0, 0.5], [-0.3, 1.5]], n=(8, 6)))):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        me = mesh_glue.new_mesh(label, m["positions"], m["corner_verts"], m["poly_sizes"], m["uvs"])
        t_ref, _, _ = tangent_space_reference(m["S"], m["T"], m["normals"])
        for method in METHODS:
            frames, _ = mesh_glue.compute_frames(me, method, "TANGENT")
            rows[method][label] = _stats(angle_deg(frames.tangent, t_ref))
    return rows


def mikktspace_errors():
    rows = {m: {} for m in METHODS if m != "MIKKTSPACE"}
    for label, levels in (("Suzanne", 0), ("Suzanne subdiv 2", 2)):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.ops.mesh.primitive_monkey_add()
        obj = bpy.context.object
        bpy.ops.object.shade_smooth()
        if levels:
            mod = obj.modifiers.new("sub", "SUBSURF")
            mod.levels = levels
            bpy.ops.object.modifier_apply(modifier="sub")
        t_m, b_m, _ = mesh_glue.mikktspace_frames(obj.data)
        valid = (np.linalg.norm(t_m, axis=1) > 0.5) & (np.linalg.norm(b_m, axis=1) > 0.5)
        for method in rows:
            frames, _ = mesh_glue.compute_frames(obj.data, method, "TANGENT")
            rows[method][label] = _stats(angle_deg(frames.tangent[valid], t_m[valid]))
    return rows


def _table(rows):
    cols = list(next(iter(rows.values())).keys())
    lines = ["| method | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for method, vals in rows.items():
        cells = [" / ".join(f"{v:.2f}" for v in vals[c]) for c in cols]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=500, help="grid quads per side (500: 1M corners)")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    addon.register()
    result = {"speed": speed(args.size, args.repeat), "analytic": analytic_errors(), "mikktspace": mikktspace_errors()}
    s = result["speed"]
    print(f"{s['corners']} corners, best of {args.repeat} (wall / cpu seconds):")
    for key, label in (("base", "Mesh.calc_tangents()"), ("ours", "LENGYEL operator"), ("mikk", "MIKKTSPACE operator")):
        print(f"  {label:22s} {s['wall_s'][key]:.3f} / {s['cpu_s'][key]:.3f}")
    print(f"  check: quad fast path vs general fan path, max rel. deviation "
          f"{s['quad_path_vs_fan_path_max_rel_dev']:.1e}; representative grouping == full sort: "
          f"{s['grouping_equals_full_sort']}")
    st = s["lengyel_stages_cpu_s"]
    print(f"  LENGYEL stages (cpu s): read {st['read']:.3f}, numpy core {st['core']:.3f}, write {st['write']:.3f}")
    print(f"  ratio LENGYEL / calc_tangents: wall {s['ratio_lengyel_vs_calc_tangents_wall']:.2f}, "
          f"cpu {s['ratio_lengyel_vs_calc_tangents_cpu']:.2f}; LENGYEL / MIKKTSPACE operator: wall "
          f"{s['ratio_lengyel_vs_mikktspace_operator_wall']:.2f}, cpu {s['ratio_lengyel_vs_mikktspace_operator_cpu']:.2f}")
    print("\nangle to the analytic t' (deg, mean / 95th / max)\n" + _table(result["analytic"]))
    print("\nangle to Blender's MikkTSpace t' (deg, mean / 95th / max)\n" + _table(result["mikktspace"]))
    common.save("tangents", result)


if __name__ == "__main__":
    main()
