# SPDX-License-Identifier: GPL-3.0-or-later
"""Shared by bench_scale.py and bench_eevee.py: fresh-process runs of scale_driver.py.

No bpy here: the parent only starts drivers and reads their JSON, so that
every measured process holds exactly one object.
"""

import json
import math
import os
import platform
import shutil
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
DRIVER = os.path.join(HERE, "scale_driver.py")
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from addon import techniques  # noqa: E402  (bpy-free table)

GEOMETRY = "DISPLACE_MODIFIER"
#: Estimate of a Cycles render process holding a Displace plane: Blender itself plus
#: bytes per vertex of the evaluated, subdivided mesh and its BVH. Fitted on runs of
#: this benchmark (0.26 M to 4.2 M vertices: 0.7 to 0.8 KB per vertex above a 0.4 GB process).
BASE_GB = 0.4
GB_PER_VERTEX = 0.72e-6


def marching_ids():
    """Every technique measured against the Displace plane: the marching ones, and the other
    geometry (Cycles' adaptive subdivision with material displacement)."""
    return tuple(t.id for t in techniques.TABLE if t.marches or (t.family == techniques.GEOMETRY and t.id != GEOMETRY))


def displace_vertices(size, tiling):
    """Vertices of the Displace plane: one quad per texel of the tiled map, rounded up to a power of two."""
    quads = 2 ** max(0, math.ceil(math.log2(size * tiling) - 1e-9))
    return (quads + 1) ** 2


def displace_gb(size, tiling):
    return BASE_GB + GB_PER_VERTEX * displace_vertices(size, tiling)


#: Environment of a render process without the GL drivers' on-disk shader caches (Mesa's,
#: NVIDIA's), so that a fresh process compiles every shader as a first-time user's does.
NO_DISK_SHADER_CACHE = {"MESA_SHADER_CACHE_DISABLE": "true", "__GL_SHADER_DISK_CACHE": "0"}


def run_driver(mode, cfg, timeout, env=None):
    """Run scale_driver.py MODE in a fresh interpreter; its RESULT dict (raises with its output on failure).

    ``env``: variables added to this process's environment for the child.
    """
    cmd = [sys.executable, DRIVER, mode, json.dumps(cfg)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                          env=None if env is None else {**os.environ, **env})
    wall = time.perf_counter() - t0
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stdout + proc.stderr)[-3000:]
        raise RuntimeError(f"{mode} {cfg.get('technique', '')} size {cfg.get('size')} tiling "
                           f"{cfg.get('tiling', '-')} failed (exit {proc.returncode}):\n{tail}")
    result = json.loads(lines[-1][len("RESULT "):])
    result["process_wall_seconds"] = wall
    return result


def machine():
    """What the numbers were measured on, and how loaded it was."""
    mem = None
    with open("/proc/meminfo") as fh:
        for line in fh:
            if line.startswith("MemTotal:"):
                mem = round(int(line.split()[1]) / 1024 ** 2, 1)
    cpu = platform.processor() or platform.machine()
    with open("/proc/cpuinfo") as fh:
        for line in fh:
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gb": mem, "date_utc": time.strftime("%Y-%m-%d %H:%M UTC",
                                                                                                time.gmtime())}


def load_average():
    return round(os.getloadavg()[0], 2)


def write_outputs(out, data, markdown):
    """``out``.json and ``out``.md (folders made as needed)."""
    folder = os.path.dirname(os.path.abspath(out))
    os.makedirs(folder, exist_ok=True)
    with open(out + ".json", "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=2)
    with open(out + ".md", "w", encoding="utf-8") as fh:
        fh.write(markdown)
    print("results:", out + ".json", out + ".md")


def parse_techniques(text, allowed):
    """Comma-separated technique ids (any case) -> tuple in table order; 'all' -> ``allowed``."""
    if text in (None, "", "all"):
        return tuple(allowed)
    asked = {techniques.get(t).id for t in text.split(",")}
    bad = asked - set(allowed)
    if bad:
        raise SystemExit(f"not offered here: {', '.join(sorted(bad))}; use {', '.join(allowed)}")
    return tuple(t for t in allowed if t in asked)


def render_cfg(args, folder, blend, size, tiling, technique, engine):
    """The scale_driver.py ``render`` configuration of one technique (or the Displace plane)."""
    return {"technique": technique, "size": size, "tiling": tiling, "folder": folder, "blend": blend,
            "engine": engine, "resolution": args.resolution, "samples": args.samples,
            "height_scale": args.height_scale, "midlevel": 1.0, "steps": args.steps,
            "min_steps": args.min_steps, "refine_steps": args.refine_steps, "repeat": args.repeat}


def run_and_report(args, run, markdown):
    """Run ``run(args) -> (rows, bakes, folder)`` between two load readings, print and write
    ``markdown(rows, bakes, info)`` and the JSON, and remove the folder unless ``--keep``."""
    info = machine()
    info["load_start"] = load_average()
    rows, bakes, folder = run(args)
    info["load_end"] = load_average()
    text = markdown(rows, bakes, info)
    print(text)
    write_outputs(args.out, {"machine": info, "options": vars(args), "bake_seconds": bakes,
                             "renders_in": folder if args.keep else None, "rows": rows}, text)
    if args.keep:
        print("maps and renders kept in", folder)
    else:
        shutil.rmtree(folder)
    return 0
