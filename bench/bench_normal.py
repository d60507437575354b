# SPDX-License-Identifier: GPL-3.0-or-later
"""Height to normal: a 4096 x 4096 16-bit PNG height map baked to a 16-bit PNG normal map.

Ratios, each against a baseline measured in the same run (goals from issue 2):

- compute: ``heightmap.bake_normal_map`` (float32 height in memory to uint16
  codes) vs a plain numpy copy of the output array (the memory floor); goal <= 3x.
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
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

from common import best_of, save  # noqa: E402  (sets up paths)

from addon import imageio  # noqa: E402
from addon.bake import bake_normal_file  # noqa: E402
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


def rss_bytes():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def memory_child(src, dst):
    """Run in a fresh process: peak memory of one whole bake (printed as two numbers)."""
    import tracemalloc

    imageio.oiio()  # import cost is not the bake's
    base = rss_bytes()
    tracemalloc.start()
    bake_normal_file(src, dst, bits=16, overwrite=True)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    high = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(peak, max(0, high - base))


def main(argv):
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--memory-child", nargs=2, metavar=("SRC", "DST"))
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
        t_compute, output = best_of(lambda: heightmap.bake_normal_map(height, bits=16), args.repeat)
        t_copy, _ = best_of(lambda: output.copy(), args.repeat)
        del height
        t_bake, _ = best_of(lambda: bake_normal_file(src, dst, bits=16, overwrite=True), args.repeat)

        def baseline():
            if os.path.exists(base_dst):
                os.unlink(base_dst)
            oiio_read_write(src, base_dst, output)

        t_base, _ = best_of(baseline, args.repeat)
        same = np.array_equal(imageio.read_image(dst).pixels, output)
        size_ratio = os.path.getsize(dst) / os.path.getsize(base_dst)
        t0 = time.perf_counter()
        child = subprocess.run([sys.executable, os.path.abspath(__file__), "--memory-child", src, dst],
                               capture_output=True, text=True, check=True)
        t_child = time.perf_counter() - t0
        traced, rss_growth = (int(v) for v in child.stdout.split()[-2:])
    out_bytes = output.nbytes
    result = {
        "size": n,
        "compute_s": t_compute, "copy_s": t_copy, "compute_ratio": t_compute / t_copy,
        "bake_s": t_bake, "oiio_read_write_s": t_base, "bake_ratio": t_bake / t_base,
        "output_bytes": out_bytes,
        "peak_traced_bytes": traced, "peak_traced_ratio": traced / out_bytes,
        "peak_rss_growth_bytes": rss_growth, "peak_rss_ratio": rss_growth / out_bytes,
        "output_identical_to_compute": bool(same), "file_size_ratio": size_ratio,
        "memory_child_s": t_child,
    }
    print(f"{n}x{n} 16-bit PNG -> 16-bit PNG normal map (central, repeat)")
    print(f"compute   {t_compute:.3f} s vs numpy copy of output {t_copy:.3f} s: {result['compute_ratio']:.2f}x (goal <= 3)")
    print(f"bake      {t_bake:.3f} s vs OIIO read + write {t_base:.3f} s: {result['bake_ratio']:.2f}x (goal <= 1.2)")
    print(f"memory    traced peak {traced / 2**20:.0f} MiB = {result['peak_traced_ratio']:.2f}x, "
          f"RSS growth {rss_growth / 2**20:.0f} MiB = {result['peak_rss_ratio']:.2f}x "
          f"of the output ({out_bytes / 2**20:.0f} MiB) (goal <= 3)")
    print(f"output identical to the compute step: {same}; file size vs baseline {size_ratio:.3f}")
    save("normal", result)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, HERE)
    sys.exit(main(sys.argv[1:]))
