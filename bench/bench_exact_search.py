# SPDX-License-Identifier: GPL-3.0-or-later
"""EXACT's search on a large map: render time and PSNR inside, searched against every cell.

A generated 1024 x 1024 smooth relief (``tests/support/relief_maps.scanned``, seed 21), the
comparison's set-up (2 x 2 plane, H = 0.08, 160 px, 16 samples, both lights, the default
shadows and occlusion), 25 degrees, technique EXACT with ``--exact-search auto`` (the default:
here a 3-cell step, the probe keeps it) and ``--exact-search off`` (every cell walked). Each
comparison runs in a fresh process and renders the Displace plane too (the reference of PSNR
inside); the modes alternate, ``--repeat`` times each. Prints EXACT's render seconds per mode,
the ratio auto / off of the medians, and PSNR inside of each (the search should cost nothing
in accuracy on relief that has no feature thinner than its step).

Usage: ``.venv/bin/python bench/bench_exact_search.py [--repeat R] [--size N]``
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

import numpy as np

from common import ROOT, save  # noqa: E402  (sets up paths)

sys.path.insert(0, os.path.join(ROOT, "tests", "support"))
from relief_maps import scanned  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--size", type=int, default=1024)
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="bumpkit-bench-search-")
    height = os.path.join(tmp, f"smooth{args.size}.png")
    from addon.io import imageio

    imageio.write_image(height, scanned(args.size, 21).astype(np.float32), bits=16, overwrite=True)
    runs = {"auto": [], "off": []}
    for i in range(args.repeat):
        for mode in ("auto", "off"):
            out = os.path.join(tmp, f"{mode}{i}")
            cmd = [sys.executable, "-m", "addon", "compare", height, "--out", out, "--angles", "25",
                   "--techniques", "exact", "--height-scale", "0.08", "--resolution", "160", "--samples", "16",
                   "--no-cycles-displacement", "--exact-search", mode]
            subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True)
            with open(os.path.join(out, "metrics.json"), encoding="utf-8") as fh:
                rows = {r["technique"]: r for r in json.load(fh)["results"]}
            with open(os.path.join(out, "metrics.md"), encoding="utf-8") as fh:
                note = [ln for ln in fh if "searched its descent" in ln]
            runs[mode].append({"seconds": rows["exact"]["render_seconds"],
                               "psnr_inside": float(rows["exact"]["psnr_inside"]),
                               "displace_seconds": rows["displace"]["render_seconds"], "note": note})
    med = {m: statistics.median(r["seconds"] for r in rs) for m, rs in runs.items()}
    print(f"EXACT, {args.size} px smooth relief, 25 deg, 160 px, 16 samples ({args.repeat} interleaved runs each)")
    print("| search | render s (each run) | median | PSNR inside dB | Displace plane s (median) |")
    print("|---|---|---|---|---|")
    for m, rs in runs.items():
        each = " / ".join("%.2f" % r["seconds"] for r in rs)
        print(f"| {m} | {each} | {med[m]:.2f} | "
              f"{rs[0]['psnr_inside']:.2f} | {statistics.median(r['displace_seconds'] for r in rs):.2f} |")
    print(f"ratio auto / off (medians): {med['auto'] / med['off']:.2f}x")
    print("auto's note:", (runs["auto"][0]["note"] or ["(no search)"])[0].strip())
    save("exact_search", {"size": args.size, "runs": runs, "ratio": med["auto"] / med["off"]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
