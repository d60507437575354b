# SPDX-License-Identifier: GPL-3.0-or-later
"""Texture coordinates and sampling of images held in file row order.

Convention (docs/conventions.md): arrays are ``(rows, cols[, channels])``
with row 0 the *top* of the image, i.e. ``t = 1``. Blender's texture
coordinates have ``s`` growing to the right and ``t`` growing upward, and a
texel's centre sits at ``((col + 0.5) / W, 1 - (row + 0.5) / H)``, the same
place Blender's Image Texture node samples it.

This module is the one place where ``t`` is turned into a row index
(:func:`uv_to_texel`) and where file order is turned into Blender's bottom-up
pixel order (:func:`to_blender_rows` / :func:`from_blender_rows`).
"""

import numpy as np

WRAP_MODES = ("repeat", "clamp")


def uv_to_texel(s, t, width, height):
    """Continuous texel coordinates of texture coordinates.

    Parameters
    ----------
    s, t : array_like float
        Blender texture coordinates.
    width, height : int
        Image size in texels.

    Returns
    -------
    x, y : ndarray float64
        Column and row coordinates where integer values are texel centres
        and ``y`` counts rows from the top of the stored image.
    """
    s = np.asarray(s, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    return s * width - 0.5, (1.0 - t) * height - 0.5


def texel_to_uv(x, y, width, height):
    """Inverse of :func:`uv_to_texel`."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    return (x + 0.5) / width, 1.0 - (y + 0.5) / height


def texel_centres_uv(width, height):
    """``(s, t)`` of every texel centre, each ``(height, width)`` in file order."""
    cols = np.arange(width, dtype=np.float64)
    rows = np.arange(height, dtype=np.float64)
    x, y = np.meshgrid(cols, rows)
    return texel_to_uv(x, y, width, height)


def to_blender_rows(array):
    """File order (row 0 = top) to Blender's pixel order (row 0 = bottom)."""
    return np.asarray(array)[::-1]


def from_blender_rows(array):
    """Blender's pixel order (row 0 = bottom) to file order (row 0 = top)."""
    return np.asarray(array)[::-1]


def wrap_index(i, n, wrap):
    if wrap == "repeat":
        return np.mod(i, n)
    if wrap == "clamp":
        return np.clip(i, 0, n - 1)
    raise ValueError(f"unknown wrap mode {wrap!r}; expected one of {WRAP_MODES}")


def sample_bilinear(image, s, t, wrap="repeat"):
    """Bilinear sample of ``image`` at texture coordinates, as Blender's Linear.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        File row order.
    s, t : array_like float, any matching shape
    wrap : {"repeat", "clamp"}
        Repeat tiles the image (Blender's REPEAT extension); clamp repeats the
        edge texel (Blender's EXTEND).

    Returns
    -------
    ndarray float64, shape ``s.shape`` (+ ``(C,)`` for a multi-channel image)
    """
    image = np.asarray(image)
    h, w = image.shape[:2]
    x, y = uv_to_texel(s, t, w, h)
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = x - x0
    fy = y - y0
    x0 = x0.astype(np.int64)
    y0 = y0.astype(np.int64)
    xa = wrap_index(x0, w, wrap)
    xb = wrap_index(x0 + 1, w, wrap)
    ya = wrap_index(y0, h, wrap)
    yb = wrap_index(y0 + 1, h, wrap)
    img = image.astype(np.float64, copy=False)
    if img.ndim == 3:
        fx = fx[..., None]
        fy = fy[..., None]
    top = img[ya, xa] * (1.0 - fx) + img[ya, xb] * fx
    bottom = img[yb, xa] * (1.0 - fx) + img[yb, xb] * fx
    return top * (1.0 - fy) + bottom * fy


def sample_nearest(image, s, t, wrap="repeat"):
    """Nearest-texel sample (Blender's Closest interpolation)."""
    image = np.asarray(image)
    h, w = image.shape[:2]
    x, y = uv_to_texel(s, t, w, h)
    xi = wrap_index(np.floor(x + 0.5).astype(np.int64), w, wrap)
    yi = wrap_index(np.floor(y + 0.5).astype(np.int64), h, wrap)
    return image[yi, xi].astype(np.float64)
