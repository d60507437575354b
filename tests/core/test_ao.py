# SPDX-License-Identifier: GPL-3.0-or-later
"""core/ao against a brute-force ray march of the same cosine-weighted hemisphere."""

import math

import numpy as np
import pytest

from addon.core import ao
from addon.core.errors import BumpKitError, InvalidImageError

from ao_reference import brute_force_ao
from bake_relief import sharp_steps, smooth_noise


def psnr(a, b):
    return -20.0 * math.log10(float(np.sqrt(np.mean((np.asarray(a) - b) ** 2))))


def test_flat_and_tilted_planes_are_open():
    assert np.all(ao.ambient_occlusion(np.zeros((16, 16)), 1.0, 1.0, 4.0) == 1.0)
    # A tilted plane (clamped edges extend it): its own tangent plane bounds the hemisphere.
    ramp = np.tile(np.linspace(0, 1, 32), (32, 1))
    a = ao.ambient_occlusion(ramp, 20.0, 1.0, 6.0, wrap="clamp")
    assert np.abs(a[:, 8:-8] - 1.0).max() < 2e-3


def test_pit_bottom_matches_analytic_cone():
    # The bottom of a deep round well of depth d sees the sky through a cone of
    # half angle a = atan(r / d): cosine-weighted, sin(a)^2. Texels inside 6
    # are 0, outside 1; the bilinear relief reaches the rim's full height at r = 7.
    n, d = 65, 12.0
    y, x = np.mgrid[0:n, 0:n] - n // 2
    h = np.where(x ** 2 + y ** 2 <= 36, 0.0, 1.0)
    a = ao.ambient_occlusion(h, d, 1.0, radius=40.0, directions=32)
    expect = math.sin(math.atan(7.0 / d)) ** 2
    assert abs(a[n // 2, n // 2] - expect) < 0.01
    # Nothing within reach: a radius shorter than the wall is open to the zenith half.
    short = ao.ambient_occlusion(h, d, 1.0, radius=3.0, directions=32)
    assert short[n // 2, n // 2] == 1.0


@pytest.mark.parametrize("wrap", ao.WRAPS)
@pytest.mark.parametrize("maker,scale", [(smooth_noise, 0.2), (sharp_steps, 0.15)])
def test_matches_brute_force(wrap, maker, scale):
    n = 40
    h = maker(n, seed=7)
    got = ao.ambient_occlusion(h, scale, 1.0 / n, radius=6.0 / n, directions=16, wrap=wrap)
    normals = ao.relief_normals(h * (scale * n), wrap)
    ref = brute_force_ao(h, scale, 1.0 / n, 6.0 / n, wrap, rings=8, sectors=32, step=0.3, normals=normals,
                         footprint=ao.FOOTPRINT)
    assert ref.mean() < 0.97  # the relief does occlude
    assert psnr(got, ref) > 30.0


def test_mesh_normals_are_the_grid_mesh_vertex_normals():
    # The average of the four quads' normals around a vertex, each from its diagonals.
    rng = np.random.default_rng(3)
    z = rng.random((6, 7)) * 2.0
    nx, ny, nz = ao.relief_normals(z, "repeat")
    r, c = 3, 4
    acc = np.zeros(3)
    for dr in (-1, 0):
        for dc in (-1, 0):
            a, b = z[r + dr, c + dc], z[r + dr, c + dc + 1]
            cc, d = z[r + dr + 1, c + dc], z[r + dr + 1, c + dc + 1]
            d1 = np.array([1.0, 1.0, d - a])
            d2 = np.array([-1.0, 1.0, cc - b])
            f = np.cross(d1, d2)
            acc += f / np.linalg.norm(f) * np.sign(f[2])
    acc /= np.linalg.norm(acc)
    assert np.allclose([nx[r, c], ny[r, c], nz[r, c]], acc, atol=1e-6)


def test_large_radius_stays_cheap_and_consistent():
    dist, levels = ao.sample_distances(512.0)
    assert len(dist) < 30 and max(levels) >= 5 and dist[-1] == 512.0
    h = smooth_noise(64, seed=1)
    a1 = ao.ambient_occlusion(h, 0.2, 1 / 64, radius=60 / 64)
    a2 = ao.ambient_occlusion(h, 0.2, 1 / 64, radius=20 / 64)
    assert np.all(a1 <= a2 + 0.02)  # a longer reach only adds occluders
    assert a1.mean() < a2.mean()


def test_refusals():
    h = np.zeros((8, 8))
    with pytest.raises(BumpKitError, match="texel size"):
        ao.ambient_occlusion(h, 1.0, 0.0)
    with pytest.raises(BumpKitError, match="directions"):
        ao.ambient_occlusion(h, 1.0, 1.0, directions=3)
    with pytest.raises(BumpKitError, match="radius"):
        ao.ambient_occlusion(h, 1.0, 1.0, radius=-1)
    h[2, 2] = np.inf
    with pytest.raises(InvalidImageError, match="not finite"):
        ao.ambient_occlusion(h, 1.0, 1.0)
