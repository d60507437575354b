# SPDX-License-Identifier: GPL-3.0-or-later
"""Height to normal: a 4096 x 4096 16-bit PNG height map baked to a 16-bit PNG normal map.

Ratios, each against a baseline measured in the same run (goals from issue 2):

- compute: ``heightmap.bake_normal_map`` (float32 height in memory to uint16
  codes; float64 blocks by default for exact rounding, and float32 blocks with
  ``exact=False``) vs a plain numpy copy of the output array (the memory
  floor: ``output.copy()``, which allocates and fills 96 MiB just as the bake
  allocates and fills its output); goal <= 3x. Each is timed with the bake's
  thread stripes (one per core, the default) and on one thread, so that the
  CPU-time ratio of one thread shows the work itself.
- whole bake: ``bake.bake_normal_file`` (read, compute, write) vs an
  OpenImageIO read of the input plus a write of the same output with the same
  writer settings; goal <= 1.2x.
- peak memory of the whole bake, measured in a fresh process (numpy blocks
  through tracemalloc, and the growth of the process's resident high-water
  mark), vs the output image's size; goal <= 3x.

Usage: ``.venv/bin/python bench/bench_normal.py [--size N] [--repeat R]``
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from common import save  # noqa: E402  (sets up paths)

from addon.io import imageio  # noqa: E402
from addon.io.bake import bake_normal_file  # noqa: E402
from addon.core import heightmap  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))


def make_height(path, size):
    """A smooth, map-like 16-bit height field (sines plus a little noise)."""
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / np.float32(size)
    h = 0.5 + 0.2 * np.sin(2 * np.pi * 7 * x) * np.cos(2 * np.pi * 5 * y)
    h += 0.1 * np.sin(2 * np.pi * 31 * (x + 0.3 * y))
    h += np.random.default_rng(0).normal(0.0, 0.01, h.shape).astype(np.float32)
    codes = np.rint(np.clip(h, 0, 1) * 65535).astype(np.uint16)
    imageio.write_image(path, codes, bits=16, overwrite=True)


def oiio_read_write(src, dst, output):
    """Baseline: OpenImageIO read of ``src`` and a write of ``output`` to ``dst``."""
    io = imageio.oiio()
    inp = io.ImageInput.open(src)
    spec = inp.spec()
    pixels = inp.read_image(0, 0, 0, spec.nchannels, "uint16")
    inp.close()
    assert pixels is not None
    h, w, c = output.shape
    out = io.ImageOutput.create(dst)
    out.open(dst, io.ImageSpec(w, h, c, "uint16"))
    out.write_image(output)
    out.close()


def _status_kib(field):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise KeyError(field)


def reset_high_water():
    """Current resident size in bytes, after resetting the high-water mark.

    ru_maxrss is no use here: Linux carries the parent's high-water mark
    into a child started by fork/exec. /proc/self/status VmHWM belongs to
    this process's memory map and "5" in clear_refs resets it.
    """
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
    except OSError:  # pragma: no cover - not Linux, or not allowed
        pass
    return _status_kib("VmRSS") * 1024


def high_water():
    return _status_kib("VmHWM") * 1024


def memory_child(mode, src, dst):
    """Run in a fresh process: peak memory of one whole bake (``mode`` bake) or
    of the baseline OpenImageIO read + write (``mode`` baseline); prints the
    tracemalloc peak and the growth of the resident high-water mark."""
    import tracemalloc

    io = imageio.oiio()  # import cost is not the bake's
    if mode == "baseline":
        inp = io.ImageInput.open(dst)  # the output to write again, read before measuring
        output = inp.read_image(0, 0, 0, 3, "uint16")
        inp.close()
        os.unlink(dst)
    base = reset_high_water()
    tracemalloc.start()
    if mode == "bake":
        bake_normal_file(src, dst, bits=16, overwrite=True)
    else:
        oiio_read_write(src, dst, output)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(peak, max(0, high_water() - base))


def interleaved(fns, repeat):
    """Best wall and best CPU time of each function, calls alternating so that
    the load of a shared machine drifts over all of them alike."""
    wall = [float("inf")] * len(fns)
    cpu = [float("inf")] * len(fns)
    results = [None] * len(fns)
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            t0, c0 = time.perf_counter(), time.process_time()
            results[i] = fn()
            wall[i] = min(wall[i], time.perf_counter() - t0)
            cpu[i] = min(cpu[i], time.process_time() - c0)
    return wall, cpu, results


def main(argv):
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--memory-child", nargs=3, metavar=("MODE", "SRC", "DST"))
    args = ap.parse_args(argv)
    if args.memory_child:
        memory_child(*args.memory_child)
        return 0
    n = args.size
    with tempfile.TemporaryDirectory() as tmp:
        src = os.path.join(tmp, "height.png")
        dst = os.path.join(tmp, "normal.png")
        base_dst = os.path.join(tmp, "baseline.png")
        make_height(src, n)
        height = imageio.read_height(src)
        output = heightmap.bake_normal_map(height, bits=16)
        def one_thread(**kw):
            saved = heightmap._MAX_THREADS
            heightmap._MAX_THREADS = 1
            try:
                return heightmap.bake_normal_map(height, bits=16, **kw)
            finally:
                heightmap._MAX_THREADS = saved

        stripes = len(heightmap._stripes(n, max(1, heightmap._BLOCK_TEXELS // n), n))
        (w_compute, w_fast, w_copy, w_one, w_fast_one), (c_compute, c_fast, c_copy, c_one, c_fast_one), res = \
            interleaved([lambda: heightmap.bake_normal_map(height, bits=16),
                         lambda: heightmap.bake_normal_map(height, bits=16, exact=False),
                         lambda: output.copy(),
                         lambda: one_thread(),
                         lambda: one_thread(exact=False)], args.repeat * 2)
        assert np.array_equal(res[0], output) and np.array_equal(res[3], output)
        assert np.array_equal(res[1], res[4])
        del res
        del height

        def baseline():
            if os.path.exists(base_dst):
                os.unlink(base_dst)
            oiio_read_write(src, base_dst, output)

        (w_bake, w_base), (c_bake, c_base), _ = interleaved(
            [lambda: bake_normal_file(src, dst, bits=16, overwrite=True), baseline], args.repeat)
        same = np.array_equal(imageio.read_image(dst).pixels, output)
        size_ratio = os.path.getsize(dst) / os.path.getsize(base_dst)
        mem = {}
        for mode, target in (("bake", dst), ("baseline", base_dst)):
            child = subprocess.run([sys.executable, os.path.abspath(__file__), "--memory-child", mode, src, target],
                                   capture_output=True, text=True, check=True)
            mem[mode] = [int(v) for v in child.stdout.split()[-2:]]
    out_bytes = output.nbytes
    result = {
        "size": n, "repeat": args.repeat,
        "compute_wall_s": w_compute, "copy_wall_s": w_copy, "compute_ratio_wall": w_compute / w_copy,
        "compute_cpu_s": c_compute, "copy_cpu_s": c_copy, "compute_ratio_cpu": c_compute / c_copy,
        "compute_float32_wall_s": w_fast, "compute_float32_cpu_s": c_fast,
        "compute_float32_ratio_wall": w_fast / w_copy, "compute_float32_ratio_cpu": c_fast / c_copy,
        "threads": stripes, "cpu_count": os.cpu_count(),
        "compute_one_thread_wall_s": w_one, "compute_one_thread_cpu_s": c_one,
        "compute_one_thread_ratio_wall": w_one / w_copy, "compute_one_thread_ratio_cpu": c_one / c_copy,
        "compute_float32_one_thread_ratio_wall": w_fast_one / w_copy,
        "compute_float32_one_thread_ratio_cpu": c_fast_one / c_copy,
        "bake_wall_s": w_bake, "oiio_read_write_wall_s": w_base, "bake_ratio_wall": w_bake / w_base,
        "bake_cpu_s": c_bake, "oiio_read_write_cpu_s": c_base, "bake_ratio_cpu": c_bake / c_base,
        "output_bytes": out_bytes,
        "bake_peak_traced_bytes": mem["bake"][0], "bake_peak_rss_growth_bytes": mem["bake"][1],
        "baseline_peak_traced_bytes": mem["baseline"][0], "baseline_peak_rss_growth_bytes": mem["baseline"][1],
        "peak_rss_ratio": mem["bake"][1] / out_bytes, "peak_traced_ratio": mem["bake"][0] / out_bytes,
        "output_identical_to_compute": bool(same), "file_size_ratio": size_ratio,
    }
    mib = 2.0 ** 20
    print(f"{n}x{n} 16-bit PNG -> 16-bit PNG normal map (central, repeat); best of {args.repeat}, "
          f"wall / CPU time of this process")
    print(f"compute   {w_compute:.3f} / {c_compute:.3f} s vs numpy copy of the output "
          f"{w_copy:.3f} / {c_copy:.3f} s: {w_compute / w_copy:.2f}x / {c_compute / c_copy:.2f}x (goal <= 3)")
    print(f"  float32 blocks (exact=False; 16-bit codes within 1 of the nearest) {w_fast:.3f} / {c_fast:.3f} s: "
          f"{w_fast / w_copy:.2f}x / {c_fast / c_copy:.2f}x")
    print(f"  the above used {stripes} thread stripe(s) ({os.cpu_count()} cores); on one thread: exact "
          f"{w_one:.3f} / {c_one:.3f} s: {w_one / w_copy:.2f}x / {c_one / c_copy:.2f}x, float32 "
          f"{w_fast_one:.3f} / {c_fast_one:.3f} s: {w_fast_one / w_copy:.2f}x / {c_fast_one / c_copy:.2f}x")
    print(f"bake      {w_bake:.2f} / {c_bake:.2f} s vs OIIO read + write {w_base:.2f} / {c_base:.2f} s: "
          f"{w_bake / w_base:.3f}x / {c_bake / c_base:.3f}x (goal <= 1.2)")
    print(f"memory    bake: RSS growth {mem['bake'][1] / mib:.0f} MiB = {result['peak_rss_ratio']:.2f}x, "
          f"numpy (tracemalloc) {mem['bake'][0] / mib:.0f} MiB = {result['peak_traced_ratio']:.2f}x of the "
          f"output ({out_bytes / mib:.0f} MiB) (goal <= 3); baseline RSS growth "
          f"{mem['baseline'][1] / mib:.0f} MiB")
    print(f"output identical to the compute step: {same}; file size vs baseline {size_ratio:.3f}")
    save("normal", result)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, HERE)
    sys.exit(main(sys.argv[1:]))
