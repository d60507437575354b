# SPDX-License-Identifier: GPL-3.0-or-later
"""Eevee: shader compile (first render) and warm render time per technique, against BUMP.

Each technique runs in its own fresh process (bench/scale_driver.py): Eevee's
shader compile cache lives in the process, so a second material in the same
process would find parts of its work done; the GL drivers' on-disk shader
caches (Mesa's, NVIDIA's) are switched off in the render processes unless
``--shader-cache``, so every first render is a cold compile. In each
process: a render with the plane hidden (Eevee's own start-up: GL context, engine and world
shaders; reported, not counted), then the material is built, then the first
render (the material's shader compile plus one render) and ``--repeat``
warm renders (best of). Ratios are against BUMP (Blender's Bump node on the
same height) measured in the same run. The Displace-modifier plane (FLAT
material on one quad per texel of the tiled map) is rendered at each tiling.

Scene as bench_scale.py: 2 x 2 plane, camera at 45 degrees, sun and grey
world, a 512 brick-like height map generated here, H = 0.02.

Here Eevee runs on software GL (Mesa llvmpipe): its times are a proxy,
dominated by fixed per-frame overhead. On a real GPU::

    .venv/bin/python bench/bench_eevee.py --gpu

renders 1920 x 1080, 16 samples, 5 warm frames, the Displace plane at tiling
1, 2, 4 and 8, and names the GPU (from the GL renderer string) in its output.
"""

import argparse
import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import scale_common as sc  # noqa: E402

DEFAULT_OUT = os.path.join(sc.ROOT, "bench", "results", "eevee")
BASELINE = "BUMP"


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--techniques", default="all", help="marching techniques (default all: "
                   + ",".join(sc.marching_ids()) + "); BUMP is always measured")
    p.add_argument("--tiling", default="1,2,4", help="tilings of the Displace plane (techniques: the first)")
    p.add_argument("--size", type=int, default=512, help="height map texels")
    p.add_argument("--resolution", default="256", help="N (square) or WxH")
    p.add_argument("--samples", type=int, default=1, help="Eevee render samples")
    p.add_argument("--repeat", type=int, default=2, help="warm renders (best of)")
    p.add_argument("--quick", action="store_true", help="POM and CONE, Displace at tiling 1 and 4")
    p.add_argument("--gpu", action="store_true", help="real-GPU preset: 1920x1080, 16 samples, 5 warm "
                   "renders, Displace at tiling 1, 2, 4, 8")
    p.add_argument("--height-scale", type=float, default=0.02)
    p.add_argument("--steps", type=int, default=32)
    p.add_argument("--min-steps", type=int, default=8)
    p.add_argument("--refine-steps", type=int, default=6)
    p.add_argument("--max-displace-gb", type=float, default=12.0)
    p.add_argument("--shader-cache", action="store_true",
                   help="let the GL driver use its on-disk shader cache (default: disabled, a cold compile)")
    p.add_argument("--timeout", type=int, default=1800, help="seconds per render process")
    p.add_argument("--out", default=DEFAULT_OUT, help="output prefix: PREFIX.json and PREFIX.md")
    args = p.parse_args(argv)
    if args.quick:
        args.techniques, args.tiling = "POM,CONE", "1,4"
    if args.gpu:
        args.resolution, args.samples, args.repeat, args.tiling = "1920x1080", 16, 5, "1,2,4,8"
    args.tiling = [int(v) for v in args.tiling.split(",")]
    w, _, h = args.resolution.partition("x")
    args.resolution = [int(w), int(h or w)]
    args.techniques = sc.parse_techniques(args.techniques, sc.marching_ids())
    return args


def _cfg(args, folder, blend, tiling, technique):
    return {"technique": technique, "size": args.size, "tiling": tiling, "folder": folder, "blend": blend,
            "engine": "EEVEE", "resolution": args.resolution, "samples": args.samples,
            "height_scale": args.height_scale, "midlevel": 1.0, "steps": args.steps,
            "min_steps": args.min_steps, "refine_steps": args.refine_steps, "repeat": args.repeat}


def run(args):
    folder = tempfile.mkdtemp(prefix="bumpkit-bench-eevee-")
    blend = os.path.join(folder, f"maps_{args.size}.blend")
    prep = sc.run_driver("prep", {"size": args.size, "folder": folder, "blend": blend,
                                  "techniques": list(args.techniques)}, args.timeout)
    jobs = [(args.tiling[0], t) for t in (BASELINE,) + tuple(args.techniques)]
    rows = []
    for tiling in args.tiling:
        need = sc.displace_gb(args.size, tiling)
        if need > args.max_displace_gb:
            rows.append({"technique": sc.GEOMETRY, "tiling": tiling, "skipped": True, "estimated_gb": round(need, 1),
                         "vertices": sc.displace_vertices(args.size, tiling)})
        else:
            jobs.append((tiling, sc.GEOMETRY))
    for tiling, tech in jobs:
        load = sc.load_average()
        res = sc.run_driver("render", _cfg(args, folder, blend, tiling, tech), args.timeout,
                            env=None if args.shader_cache else sc.NO_DISK_SHADER_CACHE)
        res.update(technique=tech, tiling=tiling, load_before=load,
                   compile_seconds=res["first_render_seconds"] - res["render_seconds"])
        rows.append(res)
        print(f"  x{tiling} {tech:18s} start-up {res['startup_seconds']:6.2f} s  "
              f"first {res['first_render_seconds']:6.2f} s  warm {res['render_seconds']:6.2f} s  "
              f"(load {load}, {res.get('gpu', '')})", flush=True)
    base = next(r for r in rows if r["technique"] == BASELINE)
    for r in rows:
        if not r.get("skipped"):
            r["first_ratio"] = r["first_render_seconds"] / base["first_render_seconds"]
            r["warm_ratio"] = r["render_seconds"] / base["render_seconds"]
    return rows, prep["bake_seconds"], folder


def markdown(args, rows, info):
    gpu = next((r["gpu"] for r in rows if r.get("gpu")), "unknown")
    w, h = args.resolution
    lines = [f"Measured {info['date_utc']} on {info['cores']} x {info['cpu']}, {info['memory_gb']} GB, "
             f"GL renderer: {gpu} (load average {info['load_start']} at the start, {info['load_end']} at the end). "
             f"Eevee, {w} x {h} px, {args.samples} samples, {args.size} map, H = {args.height_scale}, steps "
             f"{args.steps}; one process per row, "
             f"{'driver shader cache on' if args.shader_cache else 'no on-disk shader cache'}. "
             "First render = the material's shader compile plus one render "
             f"(Eevee's own start-up excluded); warm = best of {args.repeat}; compile = first - warm.\n\n",
             "| technique | tiling | vertices | Eevee start-up s | first render s | warm render s | compile s "
             f"| first / {BASELINE} | warm / {BASELINE} |\n", "|---" * 9 + "|\n"]
    for r in rows:
        if r.get("skipped"):
            lines.append(f"| {r['technique']} | {r['tiling']} | {r['vertices']} | n/a: Displace plane needs "
                         f"~{r['estimated_gb']} GB | | | | | |\n")
            continue
        lines.append(f"| {r['technique']} | {r['tiling']} | {r['vertices']} | {r['startup_seconds']:.2f} | "
                     f"{r['first_render_seconds']:.2f} | {r['render_seconds']:.2f} | {r['compile_seconds']:.2f} | "
                     f"{r['first_ratio']:.2f}x | {r['warm_ratio']:.2f}x |\n")
    return "".join(lines)


def main(argv):
    args = parse_args(argv)
    info = sc.machine()
    info["load_start"] = sc.load_average()
    rows, bake, folder = run(args)
    info["load_end"] = sc.load_average()
    text = markdown(args, rows, info)
    print(text)
    sc.write_outputs(args.out, {"machine": info, "options": vars(args), "bake_seconds": bake,
                                "renders_in": folder, "rows": rows}, text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
