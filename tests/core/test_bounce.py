# SPDX-License-Identifier: GPL-3.0-or-later
"""core/bounce: the relief's own light, against a brute-force ray march, analytic wells and the AO."""

import math

import numpy as np
import pytest

from addon.core import ao, bounce
from addon.core.errors import BumpKitError

from ao_reference import brute_force_ao
from bake_relief import scanned, sharp_steps, smooth_noise
from bounce_reference import brute_force_gather


def psnr(a, b):
    peak = float(np.max(np.abs(b)))
    return 10.0 * math.log10(peak * peak / float(np.mean((np.asarray(a) - b) ** 2)))


def _radiance(h, seed):
    """A radiance that varies over the relief and in colour, unrelated to the height's own pattern."""
    rng = np.random.default_rng(seed)
    n = h.shape[0]
    y, x = np.mgrid[0:n, 0:n] / n
    fx, fy = rng.uniform(1, 3, 2)
    return np.stack([0.5 + 0.5 * np.cos(2 * np.pi * fx * x), h, 0.5 + 0.5 * np.sin(2 * np.pi * fy * y)], -1)


def test_uniform_light_gathers_the_occluded_share():
    """Radiance 1 everywhere: the gather is the share of the hemisphere the relief hides at the
    texel's vertex, 1 - AO (brute force, from the vertex; core/ao's own AO is a footprint mean)."""
    h = smooth_noise(40, seed=11)
    z = (h * 10.0).astype(np.float32)
    got = bounce.gather(z, np.ones(h.shape + (1,), np.float32), 12.0, directions=16)[..., 0]
    occ = 1.0 - brute_force_ao(h, 10.0, 1.0, 12.0, normals=ao.relief_normals(z, "repeat"), footprint=[(0.0, 0.0)],
                               rings=10, sectors=40)
    assert occ.mean() > 0.05
    assert abs(float(got.mean() - occ.mean())) < 0.01
    assert np.percentile(np.abs(got - occ), 95) < 0.05


def test_well_bottom_sees_its_walls():
    """The bottom of a round well of depth d: the walls fill all but a cone of half angle
    atan(r / d) (cosine-weighted share 1 - sin^2); light on one half of the walls gives half of it."""
    n, d = 65, 12.0
    y, x = np.mgrid[0:n, 0:n] - n // 2
    h = np.where(x ** 2 + y ** 2 <= 36, 0.0, 1.0)
    z = (h * d).astype(np.float32)
    hidden = 1.0 - math.sin(math.atan(7.0 / d)) ** 2
    light = np.ones((n, n, 2), np.float32)
    light[..., 1] = (x > 0).astype(np.float32)
    got = bounce.gather(z, light, 40.0, directions=16)[n // 2, n // 2]
    assert abs(got[0] - hidden) < 0.02
    assert abs(got[1] - 0.5 * hidden) < 0.03


@pytest.mark.parametrize("maker,scale,goal", [(smooth_noise, 6.0, 36.0), (sharp_steps, 6.0, 33.0),
                                              (scanned, 8.0, 36.0)])
def test_gather_matches_brute_force(maker, scale, goal):
    """Against rays marched through the triangle relief (tests/support/bounce_reference.py);
    measured 38.1 dB on smooth noise, 34.9 on sharp steps, 38.3 on scanned-like relief (40 x 40,
    radius 12 texels, 16 directions; 8 directions, the materials' choice, 1.5 to 2.2 dB less)."""
    h = maker(40, seed=5)
    z = h * scale
    light = _radiance(h, 2)
    got = bounce.gather(z.astype(np.float32), light.astype(np.float32), 12.0, directions=16)
    normals = ao.relief_normals(z.astype(np.float32), "repeat")
    ref = brute_force_gather(z, light, normals, 12.0, rings=10, sectors=40)
    assert ref.mean() > 0.02
    assert psnr(got, ref) >= goal
    assert abs(float(got.mean() - ref.mean())) < 0.1 * ref.mean()
    # The same gather read from the relief flipped is clearly worse (orientation).
    assert psnr(got[::-1], ref) < psnr(got, ref) - 3.0


def _wall(n=48, column=None, row=None):
    h = np.zeros((n, n))
    if column is not None:
        h[:, column - 2:column + 3] = 1.0
    if row is not None:
        h[row - 2:row + 3, :] = 1.0
    return h


@pytest.mark.parametrize("axis", ["s", "t"])
def test_the_sunlit_side_of_a_wall_lights_the_floor_before_it(axis):
    """A wall across the map, the sun low toward +s (or +t): the floor on the sun's side faces the
    wall's lit flank, the floor behind it the flank in shadow."""
    n = 48
    texel = 1.0 / n   # a unit plane: one UV unit = 1 object unit
    light = np.array([0.6, 0.0, 0.5]) if axis == "s" else np.array([0.0, 0.6, 0.5])
    light /= np.linalg.norm(light)
    h = _wall(n, column=24) if axis == "s" else _wall(n, row=24)
    sun, world = bounce.bounce_light(h, 10 * texel, texel, np.full(3, 0.6), light, radius=12 * texel, wrap="clamp",
                                     midlevel=1.0, bounces=1)
    # +s is toward higher columns; +t toward lower rows (row 0 is the top of the image).
    if axis == "s":
        before, behind = sun[:, 29, 0], sun[:, 19, 0]
    else:
        before, behind = sun[19, :, 0], sun[29, :, 0]
    assert before.mean() > 0.02
    assert before.mean() > 4.0 * behind.mean()
    # The world's part does not depend on the sun; the two sides see the wall alike.
    w_before, w_behind = (world[:, 29, 0], world[:, 19, 0]) if axis == "s" else (world[19, :, 0], world[29, :, 0])
    assert abs(float(w_before.mean() - w_behind.mean())) < 0.1 * w_before.mean()


def test_flat_relief_and_a_sun_below_the_horizon():
    flat = np.zeros((16, 16))
    sun, world = bounce.bounce_light(flat, 0.1, 0.01, np.full(3, 0.8), (0.0, 0.0, 1.0), radius=0.1)
    assert np.all(sun == 0.0) and np.all(world == 0.0)
    h = smooth_noise(32, seed=4)
    sun, world = bounce.bounce_light(h, 0.2, 1.0 / 32, np.full(3, 0.5), (0.3, 0.2, -0.5), radius=0.2)
    assert np.all(sun == 0.0) and world.max() > 0.01


def test_one_bounce_is_linear_in_the_albedo_and_colour_stays_apart():
    h = smooth_noise(32, seed=8)
    args = (0.25, 1.0 / 32)
    lt = (0.2, -0.1, 0.9)
    a1 = bounce.bounce_light(h, *args, np.array([0.2, 0.4, 0.0]), lt, radius=0.25, bounces=1)
    a2 = bounce.bounce_light(h, *args, np.array([0.4, 0.8, 0.0]), lt, radius=0.25, bounces=1)
    for p1, p2 in zip(a1, a2):
        assert np.allclose(p2, 2.0 * p1, rtol=1e-4, atol=1e-7)
        assert np.all(p1[..., 2] == 0.0) and np.allclose(p1[..., 1], 2.0 * p1[..., 0], rtol=1e-4, atol=1e-7)
    # A second bounce adds light, never removes it.
    b2 = bounce.bounce_light(h, *args, np.array([0.2, 0.4, 0.0]), lt, radius=0.25, bounces=2)
    assert np.all(b2[0] >= a1[0] - 1e-7) and b2[0].sum() > a1[0].sum()


def test_coarse_averages_blocks_within_limits():
    h = np.arange(64.0).reshape(8, 8)
    c, f = bounce.coarse(h, 2)
    assert f == 4 and c.shape == (2, 2) and c[0, 0] == np.mean(h[:4, :4])
    assert bounce.coarse(h, 2, max_factor=2)[1] == 2
    assert bounce.coarse(h, 8)[1] == 1
    # Sides that do not halve: box filtered and resampled to the size asked, the mean kept.
    rng = np.random.default_rng(2)
    odd = rng.random((1023, 771)).astype(np.float32)
    c, f = bounce.coarse(odd, 512)
    assert max(c.shape) <= 512 and c.shape == (512, 386) and 1.99 < f < 2.01
    assert abs(float(c.mean() - odd.mean())) < 2e-3 and c.std() < odd.std()
    ramp = np.tile(np.linspace(0.0, 1.0, 999), (999, 1))
    c, f = bounce.coarse(ramp, 100, wrap="clamp")
    assert c.shape == (100, 100) and np.allclose(c[0, 5:-5], np.linspace(0, 1, 100)[5:-5], atol=0.02)
    assert bounce.coarse(odd, 512, max_factor=1.5)[0].shape == (682, 514)


def test_bad_options_are_named():
    h = smooth_noise(16, seed=1)
    with pytest.raises(BumpKitError, match="bounces"):
        bounce.bounce_light(h, 0.1, 0.1, np.ones(3), (0, 0, 1), bounces=0)
    with pytest.raises(BumpKitError, match="albedo"):
        bounce.bounce_light(h, 0.1, 0.1, np.array([np.nan, 0, 0]), (0, 0, 1))
    with pytest.raises(BumpKitError, match="radius"):
        bounce.bounce_light(h, 0.1, 0.1, np.ones(3), (0, 0, 1), radius=0.05)
    with pytest.raises(BumpKitError, match="direction"):
        bounce.bounce_light(h, 0.1, 0.1, np.ones(3), (0, 0, 0))
    with pytest.raises(BumpKitError, match="occlusion"):
        bounce.bounce_light(h, 0.1, 0.1, np.ones(3), (0, 0, 1), occlusion=np.ones((4, 4)))


@pytest.mark.parametrize("row,tolerance", [(50, 0.1), (54, 0.15)])
def test_a_tall_wall_seen_from_the_floor_brings_its_face_light(row, tolerance):
    """A wall 40 texels high and eight thick: lit only on its top, it sends the floor before it
    nothing; lit along its face as the texels' bilinear radiance is (rising from 0 at the floor to 1
    at the top), it sends the face's view factor weighted by the height fraction,
    F(h) - (1 / h) * integral_0^h F(z) dz with F(z) = (1 - d / sqrt(d^2 + z^2)) / 2 (measured 6 and
    9 % under it at 9.5 and 5.5 texels; reading each band at the sample past its crossing gave 39 %
    under at 9.5 and 0.018 from the top)."""
    cells, radius = 40.0, 64.0
    h = np.zeros((128, 64))
    h[60:68, :] = 1.0
    z = (h * cells).astype(np.float32)
    d = 59.5 - row
    for lit, goal in ((slice(62, 66), 0.0), (slice(60, 61), None)):
        radiance = np.zeros(h.shape + (1,), np.float32)
        radiance[lit] = 1.0
        got = float(bounce.gather(z, radiance, radius, 16)[row, :, 0].mean())
        if goal == 0.0:
            assert got < 0.002, got
        else:
            full = 0.5 * (1.0 - d / math.hypot(d, cells))
            mean_fraction = full - 0.5 * (cells - d * math.asinh(cells / d)) / cells
            assert got == pytest.approx(mean_fraction, rel=tolerance), (got, mean_fraction)
            former = float(bounce.gather(z, radiance, radius, 16, at_crossing=False)[row, :, 0].mean())
            assert abs(former - mean_fraction) > abs(got - mean_fraction) or row != 50


def test_the_tail_of_bounces_is_geometric_and_needs_two_gathers():
    first = np.array([[0.2, 0.0, 0.1]], np.float32)
    second = np.array([[0.25, 0.0, 0.3]], np.float32)
    got = bounce.bounce_tail(first, second, 4, 2)
    # q = 0.25 and 2 (clipped to 0.9): 0.05 (q + q^2) added; no light stays none.
    assert got[0, 0] == pytest.approx(0.25 + 0.05 * (0.25 + 0.0625))
    assert got[0, 1] == 0.0
    assert got[0, 2] == pytest.approx(0.3 + 0.2 * (0.9 + 0.81))
    # The gain (albedo times the hidden sky) caps q: 0.1 on the first texel, none on the last.
    capped = bounce.bounce_tail(first, second, 4, 2, np.array([[0.1, 0.5, 1.0]], np.float32))
    assert capped[0, 0] == pytest.approx(0.25 + 0.05 * (0.1 + 0.01))
    assert capped[0, 2] == pytest.approx(got[0, 2])
    assert bounce.bounce_tail(first, second, 2, 2) is second
    with pytest.raises(BumpKitError, match="two gathers"):
        bounce.bounce_tail(first, second, 4, 3)
