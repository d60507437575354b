# SPDX-License-Identifier: GPL-3.0-or-later
"""Sheet labels: text drawn with Blender's own font (``blf``) into a float mask.

``text_image`` is the ``label`` callable that ``core.sheets`` takes.
"""

import os
import tempfile

import numpy as np

from ..io import imageio

_cache = {}


def text_image(text, height=14, size=11):
    """White text on black, float ``(height, width)`` in file row order."""
    key = (text, height, size)
    if key in _cache:
        return _cache[key]
    import blf
    import imbuf

    width = max(8, int(len(text) * size * 0.62) + 6)
    ib = imbuf.new((width, height))
    fd, tmp = tempfile.mkstemp(suffix=".png", prefix="bumpkit-label-")
    os.close(fd)
    try:
        with blf.bind_imbuf(0, ib):
            blf.size(0, size)
            blf.color(0, 1.0, 1.0, 1.0, 1.0)
            blf.position(0, 2, max(2, (height - size) // 2 + 1), 0)
            blf.draw_buffer(0, text)
        ib.filepath = tmp
        imbuf.write(ib)
        px = imageio.read_image(tmp).pixels.astype(np.float64) / 255.0
    finally:
        ib.free()
        os.unlink(tmp)
    img = px[:, :, :3].max(axis=2)
    _cache[key] = img
    return img
