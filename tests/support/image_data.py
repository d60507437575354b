# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender images as test inputs and outputs, in file row order (row 0 = the top, t = 1).

Independent of the add-on's own image glue, so that tests of that glue do not
read their inputs through it.
"""

import bpy
import numpy as np


def blender_pixels(image):
    """Pixels of a Blender image in file row order, float32 (H, W, 4)."""
    w, h = image.size
    buf = np.empty(w * h * 4, np.float32)
    image.pixels.foreach_get(buf)
    return buf.reshape(h, w, 4)[::-1]


def float_image(name, values):
    """A generated Non-Color float image: ``values`` (H, W) in R, G and B, or (H, W, 3) as RGB; A = 1."""
    h, w = values.shape[:2]
    img = bpy.data.images.new(name, w, h, float_buffer=True)
    img.colorspace_settings.is_data = True
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = values if values.ndim == 3 else values[..., None]
    img.pixels.foreach_set(rgba[::-1].ravel())
    return img
