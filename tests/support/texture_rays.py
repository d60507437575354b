# SPDX-License-Identifier: GPL-3.0-or-later
"""Texture-space view rays over the middle of a tile, for the marcher tests and benchmarks (numpy only)."""

import numpy as np

from addon.core import raymarch as rm


def texture_rays(angle, tiling, n, azimuths, phase):
    """``(uv0 (azimuths * n * n, 2), view_ts (same, 3))``: an n x n grid over the middle half of
    a 2 x 2 plane's tile (UVs times ``tiling``), seen at elevation ``angle`` degrees from
    ``azimuths`` directions evenly spaced from ``phase`` radians."""
    g = (np.arange(n) + 0.5) / n * 0.5 + 0.25
    uu, vv = np.meshgrid(g, g)
    uv0 = np.tile(np.c_[uu.ravel(), vv.ravel()], (azimuths, 1)) * tiling
    az = np.repeat(np.arange(azimuths) * 2 * np.pi / azimuths + phase, n * n)
    el = np.radians(angle)
    E = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.full(az.shape, np.sin(el))], 1)
    return uv0, rm.view_to_texture(E, [2.0 / tiling, 0, 0], [0, 2.0 / tiling, 0], [0, 0, 1])
