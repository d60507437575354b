# SPDX-License-Identifier: GPL-3.0-or-later
"""core/sunlight.py against brute force: rays shot into the sun's disc and traced over the relief."""

import math

import numpy as np
import pytest

from addon.core import raymarch, sunlight


def test_disc_fraction_is_the_segment_area():
    r = 0.1
    # Brute force: a fine grid over the disc, the share above the line y = -x.
    g = np.linspace(-r, r, 1201)
    yy, xx = np.meshgrid(g, g, indexing="ij")
    inside = xx ** 2 + yy ** 2 <= r * r
    for x in (-0.15, -0.1, -0.07, -0.02, 0.0, 0.03, 0.09, 0.2):
        above = inside & (yy > -x)
        assert sunlight.disc_fraction(x, r) == pytest.approx(above.sum() / inside.sum(), abs=2e-3)


def _wall_field(n=64, wall=40, floor=0.0, top=1.0, width=3):
    h = np.full((n, n), floor)
    h[:, wall:wall + width] = top  # columns = s; a wall across t at s = wall/n
    return h


def _trace_disc(height, H, m, uv, light_dir, sun_angle, S, T, N, rays=200, seed=1):
    """Fraction of rays into the disc that leave the relief unblocked (fine march, 1000 samples)."""
    rng = np.random.default_rng(seed)
    light_dir = np.asarray(light_dir, float) / np.linalg.norm(light_dir)
    a = np.cross(light_dir, [0.0, 1.0, 0.0] if abs(light_dir[1]) < 0.9 else [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(light_dir, a)
    r = 0.5 * sun_angle
    rad = r * np.sqrt(rng.random(rays))
    phi = 2 * math.pi * rng.random(rays)
    dirs = (light_dir[None] + np.tan(rad)[:, None] * (np.cos(phi)[:, None] * a + np.sin(phi)[:, None] * b))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    z0 = raymarch.surface_z(height, np.asarray(uv)[None], H, m, "repeat")[0]
    ts = raymarch.view_to_texture(dirs, S, T, N)
    z_top = (1 - m) * H
    t = np.linspace(0.0, 1.0, 1001)[1:]
    blocked = np.zeros(rays, bool)
    for k in range(rays):
        z = z0 + t * (z_top - z0)
        uvs = np.asarray(uv)[None] + ((z - z0) / ts[k, 2])[:, None] * ts[k, :2][None]
        zs = raymarch.surface_z(height, uvs, H, m, "repeat")
        blocked[k] = np.any(zs > z + 1e-9)
    return 1.0 - blocked.mean()


@pytest.mark.parametrize("sun_angle", [0.05, 0.3])
def test_sun_shadow_matches_rays_into_the_disc(sun_angle):
    H, m = 0.1, 1.0
    S, T, N = np.array([2.0, 0, 0]), np.array([0, 2.0, 0]), np.array([0, 0, 1.0])
    hgt = _wall_field()
    # The sun low over +s: the wall at s = 40/64 shadows the floor before it, with a penumbra.
    elev = math.radians(20.0)
    light = np.array([math.cos(elev), 0.0, math.sin(elev)])
    l_ts = raymarch.view_to_texture(light[None], S, T, N)
    # Floor points before the wall, across the penumbra (the wall top is H above the floor).
    s = np.linspace(0.3, 0.6, 12)
    uv = np.stack([s, np.full_like(s, 0.5)], axis=1)
    got = sunlight.sun_shadow(hgt, H, m, uv, np.repeat(l_ts, len(s), 0), sun_angle=sun_angle, steps=256)
    want = np.array([_trace_disc(hgt, H, m, p, light, sun_angle, S, T, N) for p in uv])
    assert np.max(np.abs(got - want)) < 0.08, np.c_[got, want]
    assert got.min() < 0.1 and got.max() > 0.9  # the points span shadow, penumbra and light


def test_sun_shadow_of_an_open_point_and_below_the_horizon():
    hgt = np.full((8, 8), 0.5)
    l_up = raymarch.view_to_texture(np.array([[0.3, 0.1, 0.9]]), np.array([2.0, 0, 0]), np.array([0, 2.0, 0]),
                                    np.array([0, 0, 1.0]))
    assert sunlight.sun_shadow(hgt, 0.1, 1.0, [[0.3, 0.3]], l_up)[0] == pytest.approx(1.0)
    below = np.array([[0.9, 0.0, -0.1]])
    assert sunlight.sun_shadow(hgt, 0.1, 1.0, [[0.3, 0.3]], below)[0] == 0.0


def test_light_weight_is_the_split_of_a_lambertian_surface():
    # E cos / pi = 0.5, W = 0.25: k weighs the shadow 2/3 and the occlusion 1/3.
    k = sunlight.light_weight(shadow=0.0, occlusion=0.4, cos_light=0.5, sun_strength=math.pi, world_radiance=0.25)
    sun, world = 0.5, 0.25
    # The light a Lambertian surface of albedo c gets: c (0 * sun + 0.4 * world) against c (sun + world).
    assert k == pytest.approx((0.4 * world) / (sun + world))
    assert sunlight.light_weight(0.3, 0.9, 0.7, 2.0, 0.0) == pytest.approx(0.3)
    assert sunlight.light_weight(0.3, 0.9, -0.2, 2.0, 0.5) == pytest.approx(0.9)  # sun behind: world only
    assert sunlight.light_weight(0.3, 0.9, 0.0, 0.0, 0.0) == 1.0


def test_shadow_on_the_displace_triangles_against_a_ray_march():
    """``grid=``: the relief is the Displace grid's triangles, start and samples alike. Against hard
    shadow rays marched finely over the same triangles, on thin walls (one texel wide, 0.9 high):
    the hit point's own triangle must not shadow it, as a bilinear start below it does (measured: all
    of the points agree with the rays walking the cells, 99.4 % with 64 uniform samples, 85.3 % with
    the bilinear relief)."""
    import relief_maps
    from addon.core import exact

    height = relief_maps.walls(48, 4)
    H, m = 0.06, 1.0
    grid = exact.displace_grid(height, wrap="repeat")
    rng = np.random.default_rng(2)
    uv = rng.random((3000, 2))
    l_obj = np.array([0.1, 0.8, 0.22])  # low, across the walls (rows of the map)
    S, T, N = (2.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 1.0)
    l_ts = np.repeat(raymarch.view_to_texture(l_obj, S, T, N), len(uv), 0)
    z0 = (grid.height(uv[:, 0], uv[:, 1]) - m) * H
    blocked = np.zeros(len(uv), bool)
    z_top = (1.0 - m) * H
    for u in np.linspace(1e-4, (z_top - z0.min()) / l_ts[0, 2], 4000):
        p = uv + u * l_ts[:, :2]
        z = z0 + u * l_ts[:, 2]
        blocked |= ((grid.height(p[:, 0], p[:, 1]) - m) * H > z + 1e-7) & (z < z_top)
    lit = sunlight.sun_shadow(height, H, m, uv, l_ts, sun_angle=1e-4, steps=64, grid=grid)
    bilinear = sunlight.sun_shadow(height, H, m, uv, l_ts, sun_angle=1e-4, steps=64)
    agree = np.mean((lit > 0.5) == ~blocked)
    assert 0.1 < blocked.mean() < 0.9
    assert agree > 0.999, agree
    assert np.mean((bilinear > 0.5) == ~blocked) < agree - 0.03


def _fine_horizon(grid, uv, z0, per_unit, reach, H, m, samples=8000):
    """The largest (z - z0) / d over ``samples`` points along the sun's azimuth up to ``reach``."""
    best = np.full(len(uv), -np.inf)
    for d in np.linspace(reach / samples, reach, samples):
        p = uv + d[:, None] * per_unit
        best = np.maximum(best, ((grid.height(p[:, 0], p[:, 1]) - m) * H - z0) / d)
    return best


@pytest.mark.parametrize("maker", ["noise", "terraces", "walls", "scanned"])
def test_grid_horizon_walks_every_cell(maker):
    """sunlight.grid_horizon against a fine march of the same line over the triangles (cells split as
    Blender splits them, clamp and repeat): where the walk has steps for every cell it crosses, it
    finds the largest tangent exactly (the fine march can only fall short of it, by less than its
    spacing allows); where the ray crosses more cells than steps it still agrees with hard shadow rays
    on nearly every point, better than uniform samples on the same count."""
    import relief_maps
    from addon.core import exact

    height = relief_maps.MAPS[maker](40, 11)
    H, m = 0.08, 1.0
    rng = np.random.default_rng(5)
    uv = rng.random((700, 2)) * 1.4 - 0.2
    S, T, N = (2.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 1.0)
    for wrap in ("repeat", "clamp"):
        grid = exact.blender_split(exact.displace_grid(height, wrap=wrap), H, (2.0, 2.0))
        z0 = (grid.height(uv[:, 0], uv[:, 1]) - m) * H
        below = z0 < -1e-6  # a point on the top has nothing above it to search
        for l_obj, steps in (((-0.45, -0.35, 0.82), 16), ((0.3, -0.9, 0.5), 24), ((0.8, 0.27, 0.3), 16)):
            l_obj = np.asarray(l_obj) / np.linalg.norm(l_obj)
            l_ts = np.repeat(raymarch.view_to_texture(l_obj, S, T, N), len(uv), 0)
            theta = math.asin(l_ts[0, 2])
            per_unit = l_ts[:, :2] * (math.tan(theta) / l_ts[0, 2])
            dist = -z0 / steps / math.tan(theta)
            got = sunlight.grid_horizon(grid, uv[below], z0[below], per_unit[below], dist[below], steps, H, m)
            fine = _fine_horizon(grid, uv[below], z0[below], per_unit[below], steps * dist[below], H, m)
            # cells the line crosses up to the reach, about: the walk goes cell by cell under steps - 2
            enough = (steps * dist * np.abs(per_unit * 40.0).sum(axis=1))[below] < steps - 3
            assert enough.mean() > 0.3 or theta < 0.4
            # Exact where every cell gets a step: never below the fine march (but for the exit's
            # pull-back of HORIZON_NUDGE cells), above it by little.
            assert np.all(got[enough] >= fine[enough] - 2e-3), (got - fine)[enough].min()
            assert np.quantile((got - fine)[enough], 0.99) < 0.05 * max(1.0, math.tan(theta))
            # Hard shadows against the fine march: the walk agrees nearly everywhere.
            blocked = fine > math.tan(theta)
            agree = np.mean((got > math.tan(theta)) == blocked)
            assert agree > 0.995, (maker, wrap, l_obj, agree)
