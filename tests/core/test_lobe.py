# SPDX-License-Identifier: GPL-3.0-or-later
"""The glossy lobe's sky share (core/sunlight.reflection_share, core/specular.lobe_share) against
rays into the GGX lobe over the Displace grid's triangles, on generated maps (tests/support)."""

import math

import numpy as np
import pytest

from addon.core import exact, raymarch, specular, sunlight

from lobe_reference import lobe_share as rays_share
from relief_maps import noise, scanned, terraces, walls

SIZE = 96
H, M = 0.2, 1.0   # about 10 cells of rise per unit height, as the comparison's 256 px maps at H = 0.08
S, T, N = np.array([2.0, 0.0, 0.0]), np.array([0.0, 2.0, 0.0]), np.array([0.0, 0.0, 1.0])


def _hits(maker, elevation, count=800, seed=3):
    """Exact hits of eye rays from ``elevation`` degrees (azimuth -y) on the Displace grid, their
    face normals, the eye and the mirror direction in texture space."""
    height = maker(SIZE, 5)
    grid = exact.displace_grid(height)
    uv0 = np.random.default_rng(seed).random((count, 2))
    e = math.radians(elevation)
    eye = np.array([0.0, -math.cos(e), math.sin(e)])
    v_ts = np.repeat(raymarch.view_to_texture(eye, S, T, N), count, 0)
    uv, _depth, _mask = exact.exact(height, H, M, uv0, v_ts, grid=grid)
    gs, gt = exact.facet_slopes(grid, uv[:, 0], uv[:, 1])
    n = np.cross(S + H * gs[:, None] * N, T + H * gt[:, None] * N)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    eyes = np.repeat(eye[None], count, 0)
    mirror = 2.0 * np.sum(n * eyes, axis=1, keepdims=True) * n - eyes
    return height, grid, uv, n, eyes, raymarch.view_to_texture(mirror, S, T, N)


def _rms(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


@pytest.mark.parametrize("maker", [walls, terraces, noise, scanned])
@pytest.mark.parametrize("elevation", [25, 45, 70])
def test_reflection_share_against_rays_into_the_lobe(maker, elevation):
    """Measured RMS (walls, terraces, white noise; 25 / 45 / 70 degrees): 0.16 - 0.29, against 0.26 -
    0.44 for the former disc of 1 rad over the horizon along its lowest ray (here even with the
    cell walk, which the node groups' former march did not have); scanned-like 0.02 - 0.04 against
    0.02 - 0.16."""
    height, grid, uv, n, eyes, r_ts = _hits(maker, elevation)
    truth, ok = rays_share(grid, H, M, uv, n, eyes, 0.5)
    got = sunlight.reflection_share(height, H, M, uv[ok], r_ts[ok], roughness=0.5, steps=16, grid=grid)
    old = sunlight.sun_shadow(height, H, M, uv[ok], r_ts[ok], sun_angle=1.0, steps=16, grid=grid)
    new_err, old_err = _rms(got, truth[ok]), _rms(old, truth[ok])
    assert abs(got.mean() - truth[ok].mean()) < 0.1, (got.mean(), truth[ok].mean())
    if maker is scanned:
        assert new_err < 0.05, new_err
    else:
        assert new_err < 0.3 and new_err < 0.8 * old_err, (new_err, old_err)


@pytest.mark.parametrize("roughness", [0.2, 0.5, 0.8])
def test_lobe_width_with_an_exact_horizon(roughness):
    """The lobe model alone: with the horizon along the mirror's azimuth marched finely, the share
    of a normal spread of specular.lobe_width(roughness) cut at the polygon follows the rays (RMS
    measured 0.10 - 0.12 on thin walls at 25 degrees), within 0.015 of the best width from 0.4 to 2.5
    times it."""
    height, grid, uv, n, eyes, r_ts = _hits(walls, 25)
    truth, ok = rays_share(grid, H, M, uv, n, eyes, roughness)
    uv, r_ts, truth = uv[ok], r_ts[ok], truth[ok]
    theta = np.arcsin(np.clip(r_ts[:, 2], -1.0, 1.0))
    per = r_ts[:, :2] / np.sqrt(np.maximum(1.0 - r_ts[:, 2] ** 2, 1e-8))[:, None]
    z0 = (grid.height(uv[:, 0], uv[:, 1]) - M) * H
    best = np.full(len(uv), -np.inf)
    for d in np.linspace(3.0 / 600, 3.0, 600):
        p = uv + d * per
        best = np.maximum(best, ((grid.height(p[:, 0], p[:, 1]) - M) * H - z0) / d)
    horizon = np.arctan(best)
    w = specular.lobe_width(roughness)
    err = _rms(specular.lobe_share(theta, horizon, w), truth)
    best_err = min(_rms(specular.lobe_share(theta, horizon, w * f), truth) for f in np.geomspace(0.4, 2.5, 15))
    assert err < 0.16 and err < best_err + 0.015, (err, best_err)


def test_lobe_share_limits():
    assert specular.lobe_share(0.3, -0.5, 0.35) == pytest.approx(1.0)   # nothing above the polygon hides it
    assert specular.lobe_share(0.3, 0.0, 0.35) == pytest.approx(1.0)
    assert specular.lobe_share(0.3, 1.5, 0.35) < 0.01   # the logistic's tail
    # Monotonic in the horizon, finite for a mirror far under the polygon, no overflow warning.
    with np.errstate(all="raise"):
        h = np.linspace(0.0, 1.5, 50)
        s = specular.lobe_share(-1.4, h, 0.05)
        assert np.all(np.isfinite(s)) and np.all(np.diff(s) <= 0) and np.all((s >= 0) & (s <= 1))
    assert specular.lobe_width(0.5) == pytest.approx(0.35, abs=0.005)


def test_reflection_share_of_odd_directions_and_settings():
    """Every numpy warning an error: a mirror straight up, straight down, grazing, under the
    polygon; roughness 0 and 1; H = 0; clamp; one step: finite, in [0, 1]; H = 0 sees the sky."""
    height = walls(32, 1)
    grid = exact.displace_grid(height)
    uv = np.random.default_rng(0).random((200, 2)) * 3.0 - 1.0
    with np.errstate(all="raise"):
        for d in ((0, 0, 1.0), (0, 0, -1.0), (1.0, 0, 1e-6), (0.7, 0.1, -0.3), (0.5, 0.5, 0.2)):
            ts = np.repeat(raymarch.view_to_texture(np.array(d, float), S, T, N), len(uv), 0)
            for roughness in (0.0, 0.5, 1.0):
                for g in (None, grid):
                    for wrap in ("repeat", "clamp"):
                        for h in (0.0, 0.1):
                            got = sunlight.reflection_share(height, h, M, uv, ts, roughness=roughness, steps=16,
                                                            wrap=wrap, grid=g)
                            assert np.all(np.isfinite(got)) and got.min() >= 0.0 and got.max() <= 1.0
                            if h == 0.0:
                                assert np.all(got == pytest.approx(1.0))
        assert np.all(np.isfinite(sunlight.reflection_share(height, 0.1, M, uv, ts, steps=1)))
    with pytest.raises(ValueError, match="finite"):
        sunlight.reflection_share(height, float("nan"), M, uv, ts)
