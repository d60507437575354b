# SPDX-License-Identifier: GPL-3.0-or-later
"""Batch baking on a Dask cluster: two local workers against one.

200 height maps of 1024 x 1024 (16-bit PNG) baked to 16-bit PNG normal maps by
``bake-normal --scheduler`` on a real ``dask scheduler`` with one, then two
``dask worker`` processes (one thread each) on 127.0.0.1; also by a plain local
run, and by ``--workers 2`` (a local cluster inside the command).

- throughput ratio: inputs per second with two workers / with one, measured in
  the same run (goal >= 1.6 on two cores; other work on the machine lowers it);
- the client's peak resident memory: the high-water mark (VmHWM) of the
  command's own process, read from /proc while it runs (``wait4``'s ru_maxrss
  would count the benchmark's own size from before the exec, and with
  ``--workers`` its worker processes); goal < 200 MB.

Runs alternate (1, 2, 1, 2, ...) so that a change of load hits both alike; every
run is reported with the load average before it and the CPU seconds its workers
got (CPU seconds / wall seconds = the cores they actually had: on a loaded
machine two workers cannot reach 2).

Usage: ``.venv/bin/python bench/bench_farm.py [--maps 200] [--size 1024] [--repeat 2]``
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from common import ROOT, save  # noqa: E402  (sets up paths)

sys.path.insert(0, os.path.join(ROOT, "tests", "support"))

import psutil  # noqa: E402  (comes with dask distributed)

from addon.io import imageio  # noqa: E402
from farm_cluster import Cluster, project_env  # noqa: E402

DISTINCT = 20


def make_inputs(folder, maps, size):
    """``maps`` files, ``DISTINCT`` different reliefs (sines, a step, noise) copied round."""
    os.makedirs(folder, exist_ok=True)
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / np.float32(size)
    rng = np.random.default_rng(0)
    names = []
    for i in range(maps):
        name = f"h{i:04d}.png"
        if i < DISTINCT:
            h = 0.5 + 0.2 * np.sin(2 * np.pi * (3 + i) * x) * np.cos(2 * np.pi * (2 + i % 5) * y)
            h += 0.15 * (x > 0.2 + 0.03 * i) + rng.normal(0.0, 0.01, h.shape).astype(np.float32)
            imageio.write_image(os.path.join(folder, name), np.clip(h, 0, 1).astype(np.float32), bits=16)
        else:
            shutil.copyfile(os.path.join(folder, f"h{i % DISTINCT:04d}.png"), os.path.join(folder, name))
        names.append(name)
    return names


def _hwm(pid):
    """VmHWM of a live process in bytes: its resident high-water mark since its exec."""
    with open(f"/proc/{pid}/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return 0


def run_client(args, cwd):
    """``(wall seconds, VmHWM MB, peak sampled RSS MB, stdout)`` of one command."""
    proc = subprocess.Popen([sys.executable, "-m", "addon"] + args, cwd=cwd, env=project_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    peak, hwm = [0], [0]

    def sample():
        p = psutil.Process(proc.pid)
        while proc.returncode is None:
            try:
                peak[0] = max(peak[0], p.memory_info().rss)
                hwm[0] = max(hwm[0], _hwm(proc.pid))
            except (psutil.Error, OSError):
                return
            time.sleep(0.02)

    t0 = time.perf_counter()
    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    out = proc.stdout.read()
    _pid, status, _usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    sampler.join(timeout=5)
    if proc.returncode != 0:
        raise SystemExit(f"bake-normal {' '.join(args[-2:])} failed ({proc.returncode}): {out}")
    return wall, hwm[0] / 2**20, peak[0] / 2**20, out


def one(names, work, mode, runs):
    out_dir = os.path.join(work, "out")
    shutil.rmtree(out_dir, ignore_errors=True)
    args = ["bake-normal", *names, "--out-dir", out_dir, "--bits", "16", "-q"]
    load = os.getloadavg()[0]
    cpu = None
    if mode in ("1 worker", "2 workers"):
        with Cluster(workers=1 if mode == "1 worker" else 2) as c:
            cpu0 = c.worker_cpu_seconds()
            wall, rss, sampled, out = run_client(args + ["--scheduler", c.address], work)
            cpu = c.worker_cpu_seconds() - cpu0
    elif mode == "--workers 2":
        wall, rss, sampled, out = run_client(args + ["--workers", "2"], work)
    else:
        wall, rss, sampled, out = run_client(args, work)
    assert f"{len(names)} of {len(names)} baked" in out, out
    row = dict(mode=mode, seconds=round(wall, 2), maps_per_s=round(len(names) / wall, 3),
               client_peak_rss_mb=round(rss, 1),
               client_sampled_rss_mb=round(sampled, 1), load_before=round(load, 2),
               worker_cpu_s=None if cpu is None else round(cpu, 1))
    print(f"  {mode:12s} {wall:7.1f} s  {row['maps_per_s']:6.2f} maps/s  client peak RSS "
          f"{rss:.0f} MB (sampled {sampled:.0f} MB)  "
          f"load {load:.2f}" + ("" if cpu is None else f"  worker CPU {cpu:.0f} s"
                                + f" ({cpu / wall:.2f} cores busy)"), flush=True)
    runs.append(row)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", type=int, default=200)
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--no-local", action="store_true", help="skip the plain local run")
    args = parser.parse_args(argv)
    work = tempfile.mkdtemp(prefix="bumpkit-bench-farm-")
    try:
        t0 = time.perf_counter()
        names = make_inputs(os.path.join(work, "in"), args.maps, args.size)
        names = [os.path.join("in", n) for n in names]
        print(f"{args.maps} inputs of {args.size}^2 in {time.perf_counter() - t0:.1f} s; "
              f"{os.cpu_count()} cores", flush=True)
        runs = []
        for _ in range(args.repeat):
            one(names, work, "1 worker", runs)
            one(names, work, "2 workers", runs)
        one(names, work, "--workers 2", runs)
        if not args.no_local:
            one(names, work, "local", runs)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    ratios = [b["maps_per_s"] / a["maps_per_s"] for a, b in zip(runs[0:2 * args.repeat:2],
                                                                 runs[1:2 * args.repeat:2])]
    rss = [max(r["client_peak_rss_mb"], r["client_sampled_rss_mb"]) for r in runs]
    print("throughput 2 workers / 1 worker, per pair: " + ", ".join(f"{r:.2f}x" for r in ratios)
          + f" (goal >= 1.6x); client peak RSS at most {max(rss):.0f} MB (goal < 200 MB)")
    save("farm", dict(maps=args.maps, size=args.size, cores=os.cpu_count(), runs=runs,
                      ratios=[round(r, 3) for r in ratios], client_peak_rss_mb=round(max(rss), 1)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
