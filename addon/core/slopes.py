# SPDX-License-Identifier: GPL-3.0-or-later
"""Per-texel slopes whose bilinear sample is the shading normal's slopes.

The parallax family shades with the slopes of :func:`addon.core.raymarch.surface_normal`:
one-texel central differences of the bilinearly sampled height,
``h_s = (h(s + 1/W, t) - h(s - 1/W, t)) * W / 2`` and
``h_t = (h(s, t + 1/H) - h(s, t - 1/H)) * H / 2`` (per UV unit, ``h`` in
[0, 1]). Bilinear interpolation is linear and shift-invariant on the texel
lattice, so these equal the bilinear sample of the lattice of per-texel
central differences: one 2-channel texture read in a shader instead of four
height reads.

Row 0 of a file is ``t = 1`` (docs/conventions.md), so ``t + 1/H`` is the
row above: ``D_t[i, j] = (h[i - 1, j] - h[i + 1, j]) * H / 2``.

Edges
-----
``'repeat'``: the lattice is periodic; the slope image has the height's size
and is sampled with repeat at the same ``(s, t)``.

``'clamp'``: a clamped bilinear sample is the bilinear sample of the lattice
whose edge texels repeat without end. Its central differences are *not* those
of the image's own texels alone: one texel beyond the border ``D_s`` is 0 (both
neighbours are the edge texel) while the edge texel's own ``D_s`` is not, so
within half a texel of each border a clamped ``(H, W)`` slope image would be
wrong. The clamp slope image therefore carries that ring: it is
``(H + 2, W + 2)``, the lattice's central differences on the texels -1 .. W and
-1 .. H, beyond which the lattice's slopes are constant (clamp reproduces
them). It is sampled with clamp at :func:`slope_uv` of ``(s, t)``.
"""

import numpy as np

from .texture import WRAP_MODES


def _differences(padded, rows, cols):
    """Central differences of ``padded`` (one extra texel all round) in the shader's units."""
    d_s = (padded[1:-1, 2:] - padded[1:-1, :-2]) * (0.5 * cols)
    d_t = (padded[:-2, 1:-1] - padded[2:, 1:-1]) * (0.5 * rows)
    return d_s, d_t


def central_slopes(height, wrap="repeat"):
    """Slope images ``(D_s, D_t)`` of a height map (file row order) for ``wrap``.

    Parameters
    ----------
    height : ndarray (H, W), height in [0, 1]
    wrap : {"repeat", "clamp"}

    Returns
    -------
    D_s, D_t : ndarray float64, (H, W) for repeat, (H + 2, W + 2) for clamp
        (see the module docstring); sampled bilinearly with ``wrap`` at
        :func:`slope_uv` they give ``h_s, h_t`` of
        :func:`addon.core.raymarch.surface_normal`.
    """
    height = np.asarray(height, dtype=np.float64)
    if height.ndim != 2 or min(height.shape) < 1:
        raise ValueError(f"height must be (H, W), got shape {height.shape}")
    if wrap not in WRAP_MODES:
        raise ValueError(f"unknown wrap mode {wrap!r}; expected one of {WRAP_MODES}")
    rows, cols = height.shape
    if wrap == "repeat":
        return _differences(np.pad(height, 1, mode="wrap"), rows, cols)
    return _differences(np.pad(height, 2, mode="edge"), rows, cols)


def slope_transform(shape, wrap="repeat"):
    """``(scale_s, offset_s, scale_t, offset_t)``: the slope image's ``(s', t') = (s * scale_s +
    offset_s, t * scale_t + offset_t)`` for a height map of ``shape`` (H, W)."""
    rows, cols = shape
    if wrap == "repeat":
        return 1.0, 0.0, 1.0, 0.0
    if wrap != "clamp":
        raise ValueError(f"unknown wrap mode {wrap!r}; expected one of {WRAP_MODES}")
    # Texel x of the height is texel x + 1 of the ring-padded image (and likewise y).
    return cols / (cols + 2.0), 1.0 / (cols + 2.0), rows / (rows + 2.0), 1.0 / (rows + 2.0)


def slope_uv(s, t, shape, wrap="repeat"):
    """Where the slope image of :func:`central_slopes` is sampled for the height's ``(s, t)``."""
    a_s, b_s, a_t, b_t = slope_transform(shape, wrap)
    return np.asarray(s, dtype=np.float64) * a_s + b_s, np.asarray(t, dtype=np.float64) * a_t + b_t
