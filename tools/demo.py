# SPDX-License-Identifier: GPL-3.0-or-later
"""The main job (``make demo``): bakes and the comparison renders on a sample.

1. Normal map and hybrid map (height in alpha) of samples/bricks.png into out/.
2. Distance-map atlas of the same height map.
3. The comparison of every technique against Blender's Displace modifier,
   at a small size, into out/compare/.

Reruns replace the outputs in out/ (the demo owns that folder) and print
where the contact sheet and the metrics table are.
"""

import os
import shutil
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from addon.cli import main as cli  # noqa: E402

SAMPLE = os.path.join(ROOT, "samples", "bricks.png")
OUT = os.path.join(ROOT, "out")
HEIGHT_SCALE = "0.08"
PLANE_SIZE = 2.0


def step(title, argv):
    print(f"\n== {title}\n$ python -m addon {' '.join(argv)}", flush=True)
    t0 = time.perf_counter()
    code = cli(argv)
    print(f"-> exit {code} in {time.perf_counter() - t0:.1f} s", flush=True)
    if code != 0:
        raise SystemExit(f"demo step failed: {title}")


def main():
    if not os.path.isfile(SAMPLE):
        raise SystemExit(f"{SAMPLE}: missing (run tools/make_samples.py)")
    os.makedirs(OUT, exist_ok=True)
    compare_dir = os.path.join(OUT, "compare")
    if os.path.isdir(compare_dir):
        shutil.rmtree(compare_dir)
    from addon.io.imageio import read_image

    # The comparison plane is 2 x 2 object units: one texel spans 2 / width units, so
    # k = H / texel_size makes the normal map match the Displace modifier.
    texel = str(PLANE_SIZE / read_image(SAMPLE).width)
    step("normal map", ["bake-normal", SAMPLE, "--out-dir", OUT, "--bits", "16",
                        "--height-scale", HEIGHT_SCALE, "--texel-size", texel, "--overwrite"])
    step("hybrid map (height in alpha)", ["bake-normal", SAMPLE, "--out-dir", OUT, "--bits", "16",
                                          "--hybrid", "alpha", "--height-scale", HEIGHT_SCALE,
                                          "--texel-size", texel, "--overwrite"])
    step("distance map", ["bake-distance", SAMPLE, "-o", os.path.join(OUT, "bricks_distance.png"),
                          "--slices", "16", "--overwrite"])
    step("comparison against the Displace modifier",
         ["compare", SAMPLE, "--out", compare_dir, "--engine", "both", "--angles", "60,30",
          "--height-scale", HEIGHT_SCALE, "--resolution", "160", "--samples", "4"])
    print("\nDone.")
    print("  maps:          ", OUT)
    print("  contact sheet: ", os.path.join(compare_dir, "contact_sheet.png"))
    print("  error sheet:   ", os.path.join(compare_dir, "error_sheet.png"))
    print("  metrics table: ", os.path.join(compare_dir, "metrics.md"))


if __name__ == "__main__":
    main()
