# SPDX-License-Identifier: GPL-3.0-or-later
"""What Cycles' emission sampling costs the comparison's ``--shading emission`` reference.

The Displace-modifier reference of a generated 512 x 512 brick map (2 x 2 plane, one tile,
263 k vertices), 45 deg, 256 px, 16 samples, H = 0.02, emission shading, rendered with the
materials' emission sampling as the comparison sets it (None) and as Blender's default (Auto).
Each render runs in a fresh process, so its ``peak_memory_mb`` is its own; modes alternate,
``--repeat`` times each. Prints render seconds and peak MB per mode, the ratio None / Auto, and
whether the two renders are identical (they should be: nothing is lit in an emission render).

Usage: ``.venv/bin/python bench/bench_compare_emission.py [--repeat R]``
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

from common import ROOT, save  # noqa: E402  (sets up paths)

_CHILD = r"""
import json, sys
sys.path.insert(0, {root!r}); sys.path.insert(0, {tests!r})
import conftest, addon
addon.register()
from addon import compare
from addon.compare import scene
if {mode!r} == "auto":
    real = scene.emission_only
    def auto(mat):
        emit = real(mat)
        mat.cycles.emission_sampling = "AUTO"
        return emit
    scene.emission_only = auto
r = compare.run_comparison(compare.CompareOptions(
    height_path={height!r}, out_dir={out!r}, angles=(45,), techniques=(), height_scale=0.02, resolution=256,
    samples=16, shading="EMISSION", cycles_displacement=False, overwrite=True))
row = r.document["results"][0]
print(json.dumps({{"seconds": row["render_seconds"], "peak_mb": row["peak_memory_mb"], "vertices": row["vertices"]}}))
"""


def brick_map(path, n=512):
    rng = np.random.default_rng(7)
    yy, xx = np.mgrid[0:n, 0:n]
    mortar = ((yy % 32) < 4) | (((xx + ((yy // 32) % 2) * 32) % 64) < 4)
    from addon.io import imageio

    imageio.write_image(path, np.where(mortar, 0.1, 0.8 + 0.2 * rng.random((n, n))), bits=16, overwrite=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="bumpkit-bench-emission-")
    height = os.path.join(tmp, "bricks512.png")
    brick_map(height)
    runs = {"none": [], "auto": []}
    for i in range(args.repeat):
        for mode in ("auto", "none"):
            out = os.path.join(tmp, f"{mode}{i}")
            code = _CHILD.format(root=ROOT, tests=os.path.join(ROOT, "tests", "blender"), mode=mode,
                                 height=height, out=out)
            done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
            runs[mode].append(json.loads(done.stdout.strip().splitlines()[-1]))
    from addon.compare import read_rgba
    from addon.core import metrics

    a = read_rgba(os.path.join(tmp, "auto0", "cycles_45_displace.png"))
    b = read_rgba(os.path.join(tmp, "none0", "cycles_45_displace.png"))
    identical = metrics.compare_images(a, b)["rmse"] == 0.0
    best = {m: (min(r["seconds"] for r in rs), max(r["peak_mb"] or 0 for r in rs)) for m, rs in runs.items()}
    print(f"emission sampling  render s (best of {args.repeat})  peak MB")
    for m in ("auto", "none"):
        print(f"{m:17s}  {best[m][0]:8.2f}  {best[m][1]:8.0f}")
    print(f"none / auto: time {best['none'][0] / best['auto'][0]:.2f}x, peak {best['none'][1] / best['auto'][1]:.2f}x; "
          f"renders identical: {identical}")
    save("compare_emission", {"runs": runs, "identical": identical})


if __name__ == "__main__":
    main()
