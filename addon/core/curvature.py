# SPDX-License-Identifier: GPL-3.0-or-later
"""Signed mean curvature of a relief, and the cavity image made from it.

The relief is ``z(x, y) = H h`` over texels of ``texel_size`` object units.
Its mean curvature (the mean of the two principal curvatures, object units^-1)
is, with the sign chosen so that a bump is positive,

    kappa = -((1 + z_x^2) z_yy - 2 z_x z_y z_xy + (1 + z_y^2) z_xx) / (2 (1 + z_x^2 + z_y^2)^(3/2))

(a sphere cap of radius R: kappa = 1/R; a dent: -1/R; a cylinder ridge of
radius R: 1/(2R)). Derivatives are central differences, optionally after a
Gaussian pre-blur of ``sigma`` texels (the scale of the features that count).

The image is ``0.5 + 0.5 * clip(kappa / K, -1, 1)``: convex bright, concave
dark, flat 0.5, where ``K`` (object units^-1) is the curvature that reaches
white. ``K`` is given, or, by default, the 99th percentile of ``|kappa|`` of
the map (written in the file's metadata). With several scales the image holds
the mean of ``kappa_i / K_i`` over the scales.
"""

import math

import numpy as np

from .errors import BumpKitError, InvalidImageError

WRAPS = ("repeat", "clamp")
AUTO_PERCENTILE = 99.0


def gaussian_blur(a, sigma, wrap="repeat"):
    """Separable Gaussian blur of ``a`` (H, W) with ``sigma`` texels (0: a copy).

    The kernel is cut at 3 sigma and normalised; edges wrap (repeat) or mirror
    the edge texels (clamp: the half-sample symmetric extension).
    """
    a = np.asarray(a, np.float64)
    if sigma <= 0:
        return a.copy()
    radius = max(1, int(math.ceil(3.0 * sigma)))
    taps = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    taps /= taps.sum()
    mode = "wrap" if wrap == "repeat" else "symmetric"
    for axis in (0, 1):
        n = a.shape[axis]
        pad = [(0, 0), (0, 0)]
        pad[axis] = (radius, radius)
        p = np.pad(a, pad, mode=mode)
        out = np.zeros_like(a)
        for i, t in enumerate(taps):
            out += t * (p[i:i + n] if axis == 0 else p[:, i:i + n])
        a = out
    return a


def mean_curvature(height, height_scale, texel_size, sigma=0.0, wrap="repeat"):
    """Signed mean curvature ``(H, W)`` float64 in object units^-1 (bumps positive)."""
    check_options(height_scale, texel_size, [sigma], wrap)
    height = np.asarray(height)
    if height.ndim != 2 or 0 in height.shape:
        raise InvalidImageError(f"height must be a non-empty (H, W) array, got shape {height.shape}")
    if not np.all(np.isfinite(height)):
        raise InvalidImageError(f"height has {int(np.count_nonzero(~np.isfinite(height)))} texel(s) "
                                "that are not finite")
    z = gaussian_blur(height, sigma, wrap) * float(height_scale)
    t = float(texel_size)
    p = np.pad(z, 1, mode="wrap" if wrap == "repeat" else "edge")
    c = p[1:-1, 1:-1]
    zx = (p[1:-1, 2:] - p[1:-1, :-2]) / (2.0 * t)
    zy = (p[2:, 1:-1] - p[:-2, 1:-1]) / (2.0 * t)
    zxx = (p[1:-1, 2:] - 2.0 * c + p[1:-1, :-2]) / (t * t)
    zyy = (p[2:, 1:-1] - 2.0 * c + p[:-2, 1:-1]) / (t * t)
    zxy = (p[2:, 2:] - p[2:, :-2] - p[:-2, 2:] + p[:-2, :-2]) / (4.0 * t * t)
    num = (1.0 + zx * zx) * zyy - 2.0 * zx * zy * zxy + (1.0 + zy * zy) * zxx
    den = 2.0 * (1.0 + zx * zx + zy * zy) ** 1.5
    return -num / den


def check_options(height_scale, texel_size, sigmas, wrap, ranges=None):
    """Raise BumpKitError naming the first bad option."""
    for name, value in (("height scale", height_scale), ("texel size", texel_size)):
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise BumpKitError(f"{name} must be a finite number (got {value})")
    if texel_size <= 0:
        raise BumpKitError(f"texel size must be positive (got {texel_size})")
    if not sigmas:
        raise BumpKitError("give at least one scale (blur radius in texels, 0 for none)")
    for s in sigmas:
        if not math.isfinite(s) or s < 0:
            raise BumpKitError(f"blur radius must be a non-negative finite number of texels (got {s})")
    if ranges is not None and (not math.isfinite(ranges) or ranges <= 0):
        raise BumpKitError(f"curvature range must be a positive finite number (got {ranges})")
    if wrap not in WRAPS:
        raise BumpKitError(f"unknown wrap {wrap!r}; use one of {', '.join(WRAPS)}")


def auto_range(kappa):
    """The default K: the 99th percentile of |kappa| (1 for a flat map)."""
    k = float(np.percentile(np.abs(kappa), AUTO_PERCENTILE))
    return k if k > 0 else 1.0


def curvature_map(height, height_scale, texel_size, sigmas=(0.0,), curvature_range=None, wrap="repeat"):
    """Cavity image ``(H, W)`` float32 in [0, 1] and the ranges ``K_i`` used.

    Parameters
    ----------
    height : ndarray (H, W), h in [0, 1], file row order.
    height_scale, texel_size : object units (as bake-normal's physical sizes).
    sigmas : Gaussian pre-blur radii in texels, one per scale.
    curvature_range : K in object units^-1 (default: per scale, :func:`auto_range`).
    wrap : "repeat" | "clamp".

    Returns
    -------
    (image, ranges): image float32 (H, W); ranges a list of K per scale.
    """
    sigmas = [float(s) for s in sigmas]
    check_options(height_scale, texel_size, sigmas, wrap, curvature_range)
    acc = None
    ranges = []
    for sigma in sigmas:
        kappa = mean_curvature(height, height_scale, texel_size, sigma, wrap)
        k = float(curvature_range) if curvature_range is not None else auto_range(kappa)
        ranges.append(k)
        kappa /= k
        acc = kappa if acc is None else acc + kappa
    acc /= len(sigmas)
    image = 0.5 + 0.5 * np.clip(acc, -1.0, 1.0)
    return image.astype(np.float32), ranges
