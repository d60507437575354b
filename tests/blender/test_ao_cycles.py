# SPDX-License-Identifier: GPL-3.0-or-later
"""core/ao against Cycles' own AO bake of the Displace-modifier relief of the same map.

The relief (one vertex per texel, Displace modifier, the map repeating
around the tile) is baked by ``bpy.ops.object.bake(type='AO')`` with the
world's AO distance = the radius; BumpKit's AO of the same map, height scale,
texel size and radius must agree with it (PSNR over the tile, the bake's
1-texel edge left out; Cycles' noise at 256 samples alone limits it to about
35 dB).
"""

import math

import numpy as np
import pytest

from addon.core import ao

from cycles_ao import cycles_ao
from bake_relief import scanned, smooth_noise
import relief_maps


def psnr(a, b):
    return -20.0 * math.log10(float(np.sqrt(np.mean((a - b) ** 2))))


SAMPLES = 1024


# Measured (48 x 48, radius 6 texels, against the 1024-sample bake, whose own noise would
# limit the PSNR to about 40 dB): smooth noise 34.5, scanned-like relief 31.4, terraces 30.9,
# thin walls 26.6, per-texel white noise 22.6 dB. The last two are
# where the horizon model and the texel mesh part: walls one texel wide and slopes of several
# texels' height per texel, whose faceted fans the four footprint points only approximate.
# The orientation check needs structure: white noise flipped is as far from the bake (4.0 dB
# less is asked of the others).
@pytest.mark.parametrize("maker,height_scale,goal,bias,flip_loss", [
    (smooth_noise, 0.25, 30.0, 0.015, 4.0), (scanned, 0.3, 30.0, 0.015, 4.0),
    (relief_maps.terraces, 0.1, 30.0, 0.015, 4.0), (relief_maps.walls, 0.1, 25.0, 0.03, 4.0),
    (relief_maps.noise, 0.1, 21.0, 0.02, 0.0)])
def test_ao_matches_cycles_bake(clean_blender, maker, height_scale, goal, bias, flip_loss):
    n = 48
    texel = 2.0 / n
    radius = 6 * texel
    h = maker(n, seed=3).astype(np.float32)
    baked, _seconds, z_error = cycles_ao(h, height_scale, texel, radius, samples=SAMPLES)
    assert z_error < 1e-5  # the Displace modifier put every vertex at z = H h
    ours = ao.ambient_occlusion(h, height_scale, texel, radius=radius, directions=16)
    inner = (slice(1, -1), slice(1, -1))
    assert baked[inner].mean() < 0.97  # the relief does occlude
    assert psnr(ours[inner], baked[inner]) >= goal
    assert abs(float((ours - baked)[inner].mean())) < bias
    # Orientation: the same map flipped upside down is clearly worse.
    assert psnr(ours[::-1][inner], baked[inner]) < psnr(ours[inner], baked[inner]) - flip_loss
    # A radius twice as long is measurably darker (white noise occludes mostly within a few texels).
    longer = ao.ambient_occlusion(h, height_scale, texel, radius=2 * radius)
    assert longer[inner].mean() < ours[inner].mean() - 0.002
