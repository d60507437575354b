# SPDX-License-Identifier: GPL-3.0-or-later
"""Pixel arrays to heights, as docs/conventions.md defines them.

Arrays stay in file row order (row 0 = top). Nothing here flips rows.
"""

import numpy as np

from .errors import InvalidImageError
from .constants import REC709 as _REC709

# Rec.709 luma weights, applied to the stored (non-colour-managed) values.
REC709 = np.array(_REC709)
CHANNELS = ("R", "G", "B", "A")


def normalize_pixels(pixels):
    """Integer codes to [0, 1] floats; float data is returned as float32 as is.

    Parameters
    ----------
    pixels : ndarray (H, W) or (H, W, C), uint8, uint16 or float

    Returns
    -------
    ndarray float32 (uint8 / 255, uint16 / 65535)
    """
    pixels = np.asarray(pixels)
    if pixels.dtype in (np.uint8, np.uint16):
        # In place: one float32 copy, not two (large height maps).
        values = pixels.astype(np.float32)
        values /= np.float32(255.0 if pixels.dtype == np.uint8 else 65535.0)
        return values
    if np.issubdtype(pixels.dtype, np.floating):
        return pixels.astype(np.float32, copy=False)
    raise InvalidImageError(f"unsupported pixel type {pixels.dtype}")


def check_finite(values, name="image"):
    """Raise InvalidImageError naming how many texels are NaN or infinite."""
    values = np.asarray(values)
    if values.size == 0:
        raise InvalidImageError(f"{name}: the image is empty (0 texels)")
    if np.issubdtype(values.dtype, np.floating):
        bad = ~np.isfinite(values)
        if bad.any():
            texels = bad.reshape(values.shape[0], values.shape[1], -1).any(axis=2)
            n_nan = int(np.isnan(values).reshape(texels.shape + (-1,)).any(axis=2).sum())
            n_bad = int(texels.sum())
            raise InvalidImageError(
                f"{name}: {n_bad} texel(s) are not finite "
                f"({n_nan} NaN, {n_bad - n_nan} infinite); refusing to use it"
            )


def height_from_pixels(pixels, channel=None, name="image"):
    """Height in [0, 1] (float32, (H, W)) from a pixel array.

    A single-channel image is used as is. For RGB(A) the default is the
    Rec.709 luminance of RGB; ``channel`` ("R", "G", "B" or "A") picks one
    channel instead. Grey+alpha (2 channels) uses the grey channel unless
    ``channel="A"``.
    """
    pixels = np.asarray(pixels)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    if pixels.ndim != 3 or pixels.shape[0] == 0 or pixels.shape[1] == 0:
        raise InvalidImageError(f"{name}: the image is empty (shape {pixels.shape})")
    values = normalize_pixels(pixels)
    check_finite(values, name)
    nch = values.shape[2]
    if channel is not None:
        channel = channel.upper()
        if channel not in CHANNELS:
            raise InvalidImageError(f"{name}: unknown channel {channel!r}; use R, G, B or A")
        if nch == 1:
            if channel != "R":
                raise InvalidImageError(f"{name}: single-channel image has no channel {channel}")
            return np.ascontiguousarray(values[:, :, 0])
        if nch == 2:
            index = {"R": 0, "G": 0, "B": 0, "A": 1}[channel]
            if channel in ("G", "B"):
                raise InvalidImageError(f"{name}: grey+alpha image has no channel {channel}")
            return np.ascontiguousarray(values[:, :, index])
        index = CHANNELS.index(channel)
        if index >= nch:
            raise InvalidImageError(f"{name}: image has {nch} channels, no channel {channel}")
        return np.ascontiguousarray(values[:, :, index])
    if nch <= 2:
        return np.ascontiguousarray(values[:, :, 0])
    # Contiguous first: the product of a strided RGBA view is summed in another
    # order, so an RGBA file would differ from its RGB twin by an ulp.
    rgb = np.ascontiguousarray(values[:, :, :3])
    return (rgb @ REC709.astype(np.float32)).astype(np.float32)
