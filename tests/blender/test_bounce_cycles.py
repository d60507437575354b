# SPDX-License-Identifier: GPL-3.0-or-later
"""core/bounce against Cycles' own bake of the light the displaced relief bounces onto itself.

The Displace-modifier relief of a generated map (tests/support/cycles_bounce.py), a Diffuse BSDF
of albedo 0.6, one sun, a black world: Cycles bakes the indirect diffuse light per texel
(DIFFUSE, indirect only, no colour), which is what the materials add as the relief's own light
(per unit sun strength). Measured (48 x 48, 512 samples, three bounces; two bakes with different
seeds agree to 31.3 dB, which caps any score): smooth noise 24.3 dB, scanned-like 24.3,
terraces 21.9, sharp steps 17.2; the means within 3 to 16 %. With the sun mirrored in s the
scores fall by 0.8 to 4.3 dB: the light's direction is read the way Cycles lights it.
"""

import math

import numpy as np
import pytest

from addon.core import bounce

import bake_relief
import relief_maps
from cycles_bounce import cycles_bounce

N = 48
TEXEL = 2.0 / N
LIGHT = np.array([-0.5, 0.3, 0.6]) / np.linalg.norm([-0.5, 0.3, 0.6])


def psnr(a, b):
    return 10.0 * math.log10(float(b.max()) ** 2 / float(np.mean((a - b) ** 2)))


def _ours(h, H, mirror=1.0):
    # A 2 x 2 plane: S = (2, 0, 0), T = (0, 2, 0), so ds = L.x / 2, dt = L.y / 2.
    light_ts = np.array([mirror * LIGHT[0] / 2, LIGHT[1] / 2, LIGHT[2]])
    sun, _world = bounce.bounce_light(h, H, TEXEL, np.full(3, 0.6), light_ts, radius=24 * TEXEL, bounces=3)
    return sun[..., 0]


@pytest.mark.parametrize("name,maker,H,goal,orientation", [
    ("smooth noise", lambda n: bake_relief.smooth_noise(n, 3, beta=4.0), 0.3, 22.5, 2.0),
    ("scanned", lambda n: relief_maps.scanned(n, 3), 0.3, 22.5, 0.3),
    ("terraces", lambda n: relief_maps.terraces(n, 3), 0.15, 20.0, 2.0),
    ("sharp steps", lambda n: bake_relief.sharp_steps(n, 3), 0.2, 15.5, 2.0)])
def test_bounce_matches_cycles_bake(clean_blender, name, maker, H, goal, orientation):
    h = maker(N)
    baked = cycles_bounce(h, H, TEXEL, 0.6, LIGHT, strength=1.0, samples=512)
    ours = _ours(h, H)
    inner = (slice(1, -1), slice(1, -1))
    assert baked[inner].mean() > 0.004  # the relief does light itself
    assert psnr(ours[inner], baked[inner]) >= goal
    assert abs(float(ours[inner].mean() / baked[inner].mean()) - 1.0) < 0.2
    mirrored = _ours(h, H, mirror=-1.0)
    assert psnr(mirrored[inner], baked[inner]) < psnr(ours[inner], baked[inner]) - orientation
