# SPDX-License-Identifier: GPL-3.0-or-later
"""The user guide's pictures of the maps made from one sample (docs/images/bakes_*.png).

From ``samples/cobblestones.png`` (512 px on the 2 x 2 plane: texel 2/512,
height scale 0.06): the height, its normal map (bake-normal), the height
integrated back from that normal map (bake-height), ambient occlusion
(bake-ao, radius 24 texels) and curvature (bake-curvature, blur 0 and 3),
each shrunk to 256 px, plus one strip of all five.

Usage: ``.venv/bin/python tools/make_bake_images.py``
"""

import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests", "blender"))
import conftest  # noqa: E402,F401  (the bundled OpenImageIO on the path)

from addon.core import ao, curvature, heightmap, integrate  # noqa: E402
from addon.io import imageio  # noqa: E402

SAMPLE = os.path.join(ROOT, "samples", "cobblestones.png")
OUT = os.path.join(ROOT, "docs", "images")
H = 0.06


def shrink(img, size=256):
    f = img.shape[0] // size
    return img.reshape(size, f, size, f, *img.shape[2:]).mean(axis=(1, 3))


def main():
    height = imageio.read_height(SAMPLE)
    n = height.shape[0]
    texel = 2.0 / n
    k = H / texel
    normal = heightmap.bake_normal_map(height, strength=k, bits=16)
    back = integrate.height_from_normals(normal, strength=k)
    occlusion = ao.ambient_occlusion(height, H, texel, radius=24 * texel)
    cavity, _ = curvature.curvature_map(height, H, texel, sigmas=(0.0, 3.0))
    rgb = lambda g: np.repeat(np.clip(g, 0, 1)[..., None], 3, axis=2)  # noqa: E731
    tiles = {"height": rgb(height), "normal": normal / 65535.0, "height_back": rgb(back["height"]),
             "ao": rgb(occlusion), "curvature": rgb(cavity)}
    os.makedirs(OUT, exist_ok=True)
    small = {name: shrink(img.astype(np.float32)) for name, img in tiles.items()}
    for name, img in small.items():
        imageio.write_image(os.path.join(OUT, f"bakes_{name}.png"), img, bits=8, overwrite=True)
    gap = np.ones((256, 8, 3), np.float32)
    strip = np.concatenate(sum(([small[k], gap] for k in small), [])[:-1], axis=1)
    imageio.write_image(os.path.join(OUT, "bakes_strip.png"), strip, bits=8, overwrite=True)
    d = back["height"] * back["scale"]
    err = np.sqrt(np.mean(((d - d.mean()) - (height - height.mean())) ** 2))
    print(f"wrote docs/images/bakes_*.png; round-trip RMSE {err:.5f} of the height range")


if __name__ == "__main__":
    main()
