# SPDX-License-Identifier: GPL-3.0-or-later
"""Cost as the surface grows: the Displace-modifier plane against every marching technique.

Cycles CPU, a 2 x 2 plane with UV tiling 1, 2, 4, 8, brick-like height maps of
512, 1024, 2048 texels generated here (not the samples), camera at 45 degrees,
256 px, 16 samples, H = 0.02, m = 1. The Displace plane has one quad per texel
of the tiled map (4 x the vertices per doubling of tiling or map size); the
techniques keep the 4-vertex plane.

Every render runs in its own fresh process (bench/scale_driver.py), which
builds only that one object and renders once after a warm-up render, so that
its peak memory (the process's ru_maxrss) is its own. Ratios are against the
Displace plane of the same map size and tiling, measured in the same run.
Texture memory: bytes of the data images each material holds (height,
distance atlas, cone map; the colour image, common to all, left out).

Combinations whose Displace plane would need more than ``--max-displace-gb``
(estimate: scale_common.displace_gb) are not rendered; the table says "n/a"
with the estimate, and the techniques there are still rendered (absolute
seconds, no ratio) unless ``--skip-unmatched``.

Default (``make bench``): a 512 map at tiling 1, 2, 4, every technique (about
10 to 15 minutes on 2 cores). Full matrix::

    .venv/bin/python bench/bench_scale.py --sizes 512,1024,2048 --tiling 1,2,4,8

``--quick``: a 512 map at tiling 1 and 4, POM and CONE only (a smoke run).
"""

import argparse
import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import scale_common as sc  # noqa: E402

DEFAULT_OUT = os.path.join(sc.ROOT, "bench", "results", "scale")


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tiling", default="1,2,4", help="UV tilings, comma-separated (default 1,2,4)")
    p.add_argument("--sizes", default="512", help="height map sizes in texels (default 512)")
    p.add_argument("--techniques", default="all", help="marching techniques (default all: "
                   + ",".join(sc.marching_ids()) + ")")
    p.add_argument("--quick", action="store_true", help="512 map, tiling 1 and 4, POM and CONE")
    p.add_argument("--out", default=DEFAULT_OUT, help="output prefix: PREFIX.json and PREFIX.md")
    p.add_argument("--keep", action="store_true", help="keep the temporary folder (maps, .blend, renders)")
    p.add_argument("--resolution", type=int, default=256)
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--height-scale", type=float, default=0.02)
    p.add_argument("--steps", type=int, default=32)
    p.add_argument("--min-steps", type=int, default=8)
    p.add_argument("--refine-steps", type=int, default=6)
    p.add_argument("--repeat", type=int, default=1, help="timed renders after the warm-up (best of)")
    p.add_argument("--max-displace-gb", type=float, default=12.0,
                   help="skip Displace planes estimated above this (default 12 of a 24 GB machine)")
    p.add_argument("--skip-unmatched", action="store_true",
                   help="do not render techniques where the Displace plane is skipped")
    p.add_argument("--timeout", type=int, default=3600, help="seconds per render process")
    p.add_argument("--engine", default="NODES", choices=("NODES", "AUTO", "OSL"),
                   help="the techniques' March engine (default NODES)")
    p.add_argument("--osl-scene", action="store_true",
                   help="render the techniques with Cycles' OSL shading system (the Displace plane stays SVM)")
    args = p.parse_args(argv)
    if args.quick:
        args.tiling, args.sizes, args.techniques = "1,4", "512", "POM,CONE"
    args.tiling = [int(v) for v in args.tiling.split(",")]
    args.sizes = [int(v) for v in args.sizes.split(",")]
    args.techniques = sc.parse_techniques(args.techniques, sc.marching_ids())
    return args


def _cfg(args, folder, blend, size, tiling, technique):
    return dict(sc.render_cfg(args, folder, blend, size, tiling, technique, "CYCLES"),
                march_engine=args.engine, scene_osl=args.osl_scene and technique != sc.GEOMETRY)


def run(args):
    folder = tempfile.mkdtemp(prefix="bumpkit-bench-scale-")
    rows, bakes = [], {}
    for size in args.sizes:
        blend = os.path.join(folder, f"maps_{size}.blend")
        prep = sc.run_driver("prep", {"size": size, "folder": folder, "blend": blend,
                                      "techniques": list(args.techniques)}, args.timeout)
        bakes[size] = prep["bake_seconds"]
        print(f"size {size}: maps baked in {prep['bake_seconds']:.1f} s", flush=True)
        for tiling in args.tiling:
            need = sc.displace_gb(size, tiling)
            skip = need > args.max_displace_gb
            order = ([] if skip else [sc.GEOMETRY]) + ([] if skip and args.skip_unmatched else
                                                       list(args.techniques))
            if skip:
                rows.append({"technique": sc.GEOMETRY, "size": size, "tiling": tiling, "skipped": True,
                             "estimated_gb": round(need, 1), "vertices": sc.displace_vertices(size, tiling)})
            for tech in order:
                load = sc.load_average()
                res = sc.run_driver("render", _cfg(args, folder, blend, size, tiling, tech), args.timeout)
                res.update(technique=tech, size=size, tiling=tiling, load_before=load)
                rows.append(res)
                print(f"  {size} x{tiling} {tech:18s} {res['render_seconds']:7.2f} s  "
                      f"{res['process_peak_mb']:7.0f} MB  ({res['vertices']} vertices, load {load})", flush=True)
    add_ratios(rows)
    return rows, bakes, folder


def add_ratios(rows):
    """time_ratio and memory_ratio against the Displace plane of the same size and tiling."""
    base = {(r["size"], r["tiling"]): r for r in rows if r["technique"] == sc.GEOMETRY and not r.get("skipped")}
    for r in rows:
        b = base.get((r["size"], r["tiling"]))
        if b is not None and not r.get("skipped"):
            r["time_ratio"] = r["render_seconds"] / b["render_seconds"]
            r["cpu_ratio"] = r["render_cpu_seconds"] / b["render_cpu_seconds"]
            r["memory_ratio"] = r["process_peak_mb"] / b["process_peak_mb"]


def _cell(rows, size, tiling, tech, key):
    r = next((r for r in rows if (r["size"], r["tiling"], r["technique"]) == (size, tiling, tech)), None)
    if r is None:
        return "-"
    if r.get("skipped"):
        return f"n/a: Displace plane needs ~{r['estimated_gb']} GB"
    if key == "time_ratio" and "time_ratio" not in r:
        return f"{r['render_seconds']:.2f} s"
    if key == "memory_ratio" and "memory_ratio" not in r:
        return f"{r['process_peak_mb']:.0f} MB"
    if key == "time_ratio":
        return f"{r[key]:.2f}x ({r['cpu_ratio']:.2f}x)"
    return f"{r[key]:.2f}x"


def markdown(args, rows, bakes, info):
    techs = list(args.techniques)
    sizes, tilings = args.sizes, args.tiling
    head = "| map | tiling | Displace plane | " + " | ".join(techs) + " |\n"
    rule = "|---" * (3 + len(techs)) + "|\n"
    lines = [f"Measured {info['date_utc']} on {info['cores']} x {info['cpu']}, {info['memory_gb']} GB "
             f"(load average {info['load_start']} at the start, {info['load_end']} at the end). Cycles CPU, "
             f"{args.resolution} px, {args.samples} samples, H = {args.height_scale}, steps {args.steps} "
             f"(POM {args.min_steps}..{args.steps}, refine {args.refine_steps}); engine {args.engine}"
             f"{', techniques in an OSL scene' if args.osl_scene else ''}; one process per render.\n\n",
             "Render time (best of the timed renders after a warm-up) as a multiple of the Displace plane's; "
             "the Displace column gives its vertices, seconds and process peak; in brackets the same ratio "
             "of CPU seconds (all render threads), less sensitive to other jobs on the machine.\n\n", head, rule]
    for size in sizes:
        for tiling in tilings:
            g = next(r for r in rows if (r["size"], r["tiling"], r["technique"]) == (size, tiling, sc.GEOMETRY))
            if g.get("skipped"):
                gcell = f"n/a: Displace plane needs ~{g['estimated_gb']} GB ({g['vertices'] / 1e6:.1f} M vertices)"
            else:
                gcell = (f"{g['vertices'] / 1e6:.2f} M vertices, {g['render_seconds']:.2f} s "
                         f"({g['render_cpu_seconds']:.1f} s CPU), {g['process_peak_mb']:.0f} MB")
            lines.append(f"| {size} | {tiling} | {gcell} | "
                         + " | ".join(_cell(rows, size, tiling, t, "time_ratio") for t in techs) + " |\n")
    lines += ["\nPeak memory of the render process (ru_maxrss) as a multiple of the Displace plane's process:\n\n",
              head, rule]
    for size in sizes:
        for tiling in tilings:
            g = next(r for r in rows if (r["size"], r["tiling"], r["technique"]) == (size, tiling, sc.GEOMETRY))
            lines.append(f"| {size} | {tiling} | {'n/a' if g.get('skipped') else '1.00'} | "
                         + " | ".join(_cell(rows, size, tiling, t, "memory_ratio") for t in techs) + " |\n")
    lines += ["\nTexture memory per technique (data images the material holds, MB = 2^20 bytes):\n\n",
              "| technique | " + " | ".join(f"{s} map" for s in sizes) + " |\n", "|---" * (1 + len(sizes)) + "|\n"]
    for tech in [sc.GEOMETRY] + techs:
        cells = []
        for size in sizes:
            r = next((r for r in rows if r["size"] == size and r["technique"] == tech and "texture_bytes" in r), None)
            cells.append("-" if r is None else f"{sum(r['texture_bytes'].values()) / 2 ** 20:.1f}")
        lines.append(f"| {tech} | " + " | ".join(cells) + " |\n")
    lines.append("\nBakes before the renders (distance atlas and cone map, not timed in the renders): "
                 + ", ".join(f"{s} map {b:.1f} s" for s, b in bakes.items()) + ".\n")
    return "".join(lines)


def main(argv):
    args = parse_args(argv)
    return sc.run_and_report(args, run, lambda rows, bakes, info: markdown(args, rows, bakes, info))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
