# SPDX-License-Identifier: GPL-3.0-or-later
"""Light from a sun disc and a world, over a height field: the numpy reference.

Shadow mode ``DISC`` (:func:`sun_shadow`) is the fraction of the sun's disc
that a point of the relief sees over the relief, the quantity a ray tracer
averages when it shoots shadow rays into the disc (Cycles samples a sun of
angular diameter ``angle`` uniformly over its disc):

1. The relief surface is ``z(s, t) = (h - m) H`` (docs/conventions.md); the
   march starts ON it at the hit UV, ``z_0 = z(uv_hit)``.
2. The sun's centre stands at elevation ``theta = asin(L.z)`` over the polygon
   (``L`` the unit object-space vector toward the sun in the corner frame, so
   ``L.z = L . N``), its disc has the angular radius ``r = angle / 2``.
3. The horizon toward the sun is ``alpha = atan(max_j (z(uv_j) - z_0) / d_j)``
   over samples at horizontal distances ``d_j = j D`` (j = 1..steps) along the
   light's azimuth. Samples run along the disc's lowest ray (elevation
   ``theta - r``) from ``z_0`` up to the polygon's top ``z_top = (1 - m) H``:
   a relief point beyond that ray's exit is lower than ``z_top`` and farther,
   so it stands below the whole disc and cannot block.
4. The visible fraction of a uniform disc whose centre is ``x = theta - alpha``
   above a straight horizon, ``u = clip(x / r, -1, 1)``:
   ``f = 1/2 + (u sqrt(1 - u^2) + asin(u)) / pi`` (the area of a circular
   segment over the disc's area). The horizon is taken straight across the
   disc (the disc is small: 0.53 degrees for Blender's default sun).

A sun whose whole disc is under the polygon's horizon (``theta + r <= 0``)
gives 0.

:func:`light_weight` is the factor on a BSDF closure that gives a diffuse
surface the sun's light times the shadow and the world's light times the
ambient occlusion, when a renderer can only scale the closure as a whole (a
shader cannot tell which light a sample came from):

    k = (S E cos_l / pi + A W + (1 - A) rho (E cos_g / pi + W)) / (E cos_l / pi + W (1 + cos_b) / 2)

with E the sun's irradiance (Blender's sun Strength), ``cos_l = max(0, n . l)``
for the shading normal, W the world's radiance (a uniform world: its
Background colour times strength, luminance) and A the occlusion of the world.
The numerator is the light the relief gets; the third term is one bounce
(the sky the relief hides shows relief of albedo rho, lit by the sun on open
ground, ``cos_g = max(0, N_polygon . l)``, and by the world). The denominator
is the light the flat polygon's closure gets: a reflection closure takes no
light from under the polygon's own plane, so a shading normal tilted by
``b`` sees ``(1 + cos b) / 2`` of a uniform sky. It is exact for a Lambertian
surface under one sun and a uniform world up to the bounce estimate; the
specular gets a factor of its own (core/specular.py, docs/comparison.md).

The bump terminator (:func:`terminator_term`): Cycles fades the light on a
diffuse closure whose normal ``n`` is tilted by ``d`` from the smooth normal
``N`` (the interpolated normal, here the polygon's), so that bumps do not
light up past the terminator. Measured against renders of a flat plane with a
constant tilted normal (tests/blender/test_terminator.py), from Blender 4.5 it
is the GGX shadowing of Conty Estevez, Lecocq and Stein, "A Microfacet-Based
Shadowing Function to Solve the Bump Terminator Problem" (Ray Tracing Gems,
2019, ch. 12): ``G = 2 / (1 + sqrt(1 + a^2 tan^2 t))`` with ``cos t = N . l``
and ``a^2 = min(1, tan^2 d / 8)``; in 4.2 the cubic of Chiang, Li and Burley,
"Taming the Shadow Terminator" (SIGGRAPH 2019 talk): ``g = (N . l) / ((n . l)
(N . n))``, ``G = g + g^2 - g^3`` for ``0 <= g < 1``. Either way the closure's
light is ``E cos_l G / pi`` from the sun and ``W F(d)`` from a uniform world,
``F`` (:func:`terminator_world_factor`) the integral of ``max(0, n . w) G``
over the sky above the polygon, over pi (``(1 + cos d) / 2`` without the
term). The reference (the Displace modifier's real relief) has no tilted
normal and no term, so the weight divides it out.
"""

import math

import numpy as np

from .constants import CELL_NUDGE_F32, MIN_VZ
from .height_grid import cell_planes, on_first
from .raymarch import as_rays, check_relief, surface_z
from .specular import lobe_share, lobe_width

#: Blender's default sun angle (angular diameter, radians): ``bpy.types.SunLight.angle``.
DEFAULT_SUN_ANGLE = 0.009180432185530663
#: Smallest disc radius (radians): 0 would divide; this is a hard shadow to 1e-6 rad.
MIN_RADIUS = 1e-6
#: Smallest tangent of the lowest ray's elevation (a sun on the horizon marches far, not forever).
MIN_TAN = 1e-3


def disc_fraction(x, radius):
    """Visible fraction of a uniform disc of angular ``radius`` whose centre is ``x`` (radians)
    above a straight horizon: 0 at ``x <= -radius``, 1/2 at 0, 1 at ``x >= radius``."""
    u = np.clip(np.asarray(x, np.float64) / max(float(radius), MIN_RADIUS), -1.0, 1.0)
    return 0.5 + (u * np.sqrt(1.0 - u * u) + np.arcsin(u)) / math.pi


def sun_geometry(light_z, sun_angle):
    """``(theta, r, tan_low)``: the sun's elevation over the polygon, the disc's radius and
    the tangent of its lowest ray's elevation (at least MIN_TAN)."""
    theta = np.arcsin(np.clip(np.asarray(light_z, np.float64), -1.0, 1.0))
    r = max(0.5 * float(sun_angle), MIN_RADIUS)
    return theta, r, np.maximum(np.tan(np.minimum(theta - r, 0.5 * math.pi - 1e-6)), MIN_TAN)


def _relief_reader(height, height_scale, midlevel, wrap, grid):
    """``relief_z(uv)``: the relief's height ``(h - m) H`` at ``(n, 2)`` UVs, on ``grid``'s
    triangles where given (a :class:`core.exact.Grid`), else the bilinear height."""
    if grid is None:
        return lambda uv: surface_z(height, uv, height_scale, midlevel, wrap)
    return lambda uv: (grid.height(uv[:, 0], uv[:, 1]) - midlevel) * height_scale


def _uniform_horizon(relief_z, uv_hit, z0, per_unit, dist, steps):
    """The largest ``(z - z0) / d`` over ``steps`` samples at ``d = j dist`` (j = 1..steps) along
    ``per_unit`` (UV per horizontal unit) from ``uv_hit``: ``(n,)``, -inf where none rises."""
    best = np.full(uv_hit.shape[0], -np.inf)
    for j in range(1, steps + 1):
        d = j * dist
        rise = relief_z(uv_hit + d[:, None] * per_unit) - z0
        best = np.maximum(best, rise / np.maximum(d, 1e-12))
    return best


def sun_shadow(height, height_scale, midlevel, uv_hit, light_ts, sun_angle=DEFAULT_SUN_ANGLE, steps=16,
               wrap="repeat", grid=None):
    """Visible fraction of the sun's disc at the relief over ``uv_hit`` (see the module docstring).

    ``grid``: a :class:`core.exact.Grid`: the relief is then its triangles (the Displace plane's,
    where EXACT's hits lie), read at the start and at every sample, instead of the bilinear height.

    Parameters
    ----------
    height : (H, W) file order; uv_hit (n, 2)
    light_ts : (n, 3) toward the sun in texture space, from a unit object-space vector
        (``raymarch.view_to_texture``): ``(L.xy, L.z)``, ``L.z`` the sine of its elevation
    sun_angle : the sun's angular diameter, radians (Blender's ``SunLight.angle``)
    steps : int >= 1

    Returns
    -------
    (n,) float64 in [0, 1], 1 = the whole disc visible.
    """
    height = check_relief(height, height_scale, midlevel, wrap)
    uv_hit, light_ts = as_rays(uv_hit, light_ts)
    if int(steps) < 1:
        raise ValueError("the sun shadow needs steps >= 1")
    steps = int(steps)
    theta, r, tan_low = sun_geometry(light_ts[:, 2], sun_angle)
    relief_z = _relief_reader(height, height_scale, midlevel, wrap, grid)
    z0 = relief_z(uv_hit)
    z_top = (1.0 - midlevel) * height_scale
    # Horizontal object units per step; UV per horizontal unit along the sun's azimuth.
    dist = np.maximum(z_top - z0, 0.0) / steps / tan_low
    lz = np.maximum(light_ts[:, 2], MIN_VZ)
    per_unit = light_ts[:, :2] * (np.tan(np.clip(theta, MIN_VZ, 0.5 * math.pi - 1e-6)) / lz)[:, None]
    if grid is not None:
        tan_top = np.tan(np.minimum(theta + r, 0.5 * math.pi - 1e-6))
        best = grid_horizon(grid, uv_hit, z0, per_unit, dist, steps, height_scale, midlevel, tan_top)
    else:
        best = _uniform_horizon(relief_z, uv_hit, z0, per_unit, dist, steps)
    alpha = np.arctan(np.maximum(best, -1e12))
    # Nothing above the start (a flat top, or no room to march): the polygon's own plane.
    alpha = np.where(dist > 0.0, alpha, 0.0)
    lit = disc_fraction(theta - alpha, r)
    return np.where(theta + r > 0.0, lit, 0.0)


#: The lowest elevation (radians) whose horizon :func:`reflection_share` marches to: the glossy
#: lobe's light from lower down is reached from so far off that 16 samples would pass every wall
#: (measured on walls, terraces, white noise, bricks and rivets: 0.2 beats 0.1 and 0.3 overall).
LOBE_MIN_ELEVATION = 0.2


def reflection_share(height, height_scale, midlevel, uv_hit, mirror_ts, roughness=0.5, steps=16,
                     wrap="repeat", grid=None):
    """The share of a glossy lobe's light above the polygon that sees the sky over the relief: the
    "Reflection" output of the marching groups (nodes/shadow.reflection_visibility).

    The horizon ``alpha`` along the mirror direction's azimuth from the surface at ``uv_hit``:
    ``steps`` evenly spaced height samples out to where the ray at elevation
    ``max(theta - 2 w, LOBE_MIN_ELEVATION)`` leaves the polygon's top (``theta`` the mirror's
    elevation, ``w`` = specular.lobe_width(roughness)); then specular.lobe_share(theta, alpha, w).
    ``grid``: the relief is its triangles (EXACT), start and samples alike, else the bilinear
    height. ``mirror_ts``: ``(n, 3)`` the mirror direction in texture space
    (``raymarch.view_to_texture`` of a unit object-space vector). Returns ``(n,)`` in [0, 1].

    It replaced a uniform disc of 1 rad about the mirror direction over a horizon marched along
    that disc's lowest ray, which for a mirror below 29 degrees marched to 1000 times the relief's
    depth and so passed every wall, and which as a uniform disc described the lobe's light above
    the polygon poorly (with exact horizons, thin walls at 25 degrees: 0.32 RMS off, the normal
    spread 0.10). Against rays into the lobe (GGX, roughness 0.5, 3000 hits of 256 px maps at
    H = 0.08 on the 2 x 2 plane, 16 samples) the RMS error fell from 0.29 - 0.45 to 0.17 - 0.22 on
    thin walls, terraces and white noise and from 0.16 - 0.28 to 0.06 - 0.12 on bricks and rivets,
    at 25, 45 and 70 degrees; tests/core/test_lobe.py checks it on 96 px maps."""
    height = check_relief(height, height_scale, midlevel, wrap)
    uv_hit, mirror_ts = as_rays(uv_hit, mirror_ts)
    steps = max(int(steps), 1)
    relief_z = _relief_reader(height, height_scale, midlevel, wrap, grid)
    w = lobe_width(roughness)
    sin_t = np.clip(mirror_ts[:, 2], -1.0, 1.0)
    theta = np.arcsin(sin_t)
    z0 = relief_z(uv_hit)
    z_top = (1.0 - midlevel) * height_scale
    low = np.clip(theta - 2.0 * w, LOBE_MIN_ELEVATION, 0.5 * math.pi - 1e-3)
    dist = np.maximum(z_top - z0, 0.0) / steps / np.tan(low)
    # UV per horizontal object unit along the mirror's azimuth (its texture-space xy over cos theta).
    per_unit = mirror_ts[:, :2] / np.maximum(np.sqrt(1.0 - sin_t * sin_t), MIN_VZ)[:, None]
    best = _uniform_horizon(relief_z, uv_hit, z0, per_unit, dist, steps)
    alpha = np.where(dist > 0.0, np.arctan(np.maximum(best, -1e12)), 0.0)
    return lobe_share(theta, alpha, w)


#: Cells a step of :func:`grid_horizon` moves past a boundary to pick the cell beyond (the node
#: group's float32-safe nudge, so that both pick the same cells).
HORIZON_NUDGE = CELL_NUDGE_F32


def grid_horizon(grid, uv_hit, z0, per_unit, dist, steps, height_scale, midlevel, tan_top=np.inf):
    """The largest ``(z - z0) / d`` along the sun's azimuth over the triangles of ``grid``
    (a :class:`core.exact.Grid`), walking cell by cell: ``(n,)``.

    Along a straight line the triangulated surface is linear within each triangle, so the
    tangent ``(z - z0) / d`` (a ratio of two linear functions, monotonic) is largest at a
    cell's exit or its diagonal. Each step reads the cell ahead of distance ``d`` (start 0, the
    hit) and takes the tangent at the crossing of the cell's diagonal ahead of ``d`` and just
    before the cell's exit (its start is the last step's exit), up to the uniform samples' reach
    ``steps * dist`` (nothing beyond it can block). Where the line crosses fewer cells than
    ``steps`` up to the reach, each step moves on to the exit: the horizon is exact. Elsewhere it
    moves to ``max(exit, d + dist)``, so that the steps still get there, searching every cell it
    lands in and skipping cells as the uniform samples do. The walk stops at the reach, or once
    the tangent reaches ``tan_top`` (the disc is hidden). ``per_unit``: ``(n, 2)`` UV per
    horizontal object unit; ``dist``: ``(n,)`` the least step."""
    cx, cy = grid.per_uv
    gx, gy = per_unit[:, 0] * cx, -per_unit[:, 1] * cy  # grid units per horizontal unit
    x0, y0 = grid.to_grid(uv_hit[:, 0], uv_hit[:, 1])
    nudge = HORIZON_NUDGE / np.maximum(np.maximum(np.abs(gx), np.abs(gy)), 1e-12)
    d = np.zeros(len(x0))
    reach = steps * np.asarray(dist, np.float64)
    # Cell by cell where the steps suffice for every cell up to the reach (one spare for a start on
    # a boundary); else no step shorter than dist, so that the steps still get there.
    walk = (np.abs(np.floor(x0 + reach * gx) - np.floor(x0)) + np.abs(np.floor(y0 + reach * gy) - np.floor(y0))
            + 2 <= steps)
    best = np.full(len(x0), -np.inf)

    def tangent(rise, at):
        return rise / np.maximum(at, 1e-12)

    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(steps):
            go = (best < tan_top) & (d < reach)
            x, y = x0 + d * gx, y0 + d * gy
            i = np.floor(x + nudge * gx).astype(np.int64)
            j = np.floor(y + nudge * gy).astype(np.int64)
            fx, fy = x - i, y - j
            corners = grid.corners(i, j)
            flip = grid.flips(i, j, corners)
            planes = cell_planes(*corners, flip)

            def z_at(px, py):
                (a1, p1, q1), (a2, p2, q2) = planes
                g = np.where(on_first(px, py, flip), a1 + px * p1 + py * q1, a2 + px * p2 + py * q2)
                return (g - midlevel) * height_scale - z0

            tx = np.where(gx == 0, np.inf, np.where(gx > 0, 1.0 - fx, -fx) / gx)
            ty = np.where(gy == 0, np.inf, np.where(gy > 0, 1.0 - fy, -fy) / gy)
            # Nothing beyond the uniform samples' reach can block (module docstring, 3).
            t_exit = np.clip(np.minimum(tx, ty), 0.0, reach - d)
            # The diagonal: fx + fy = 1, or fx = fy where the cell folds.
            s_mid = np.where(flip, (fy - fx) / (gx - gy), (1.0 - fx - fy) / (gx + gy))
            on = np.isfinite(s_mid) & (s_mid > 0) & (s_mid < t_exit)
            s_mid = np.where(on, s_mid, 0.0)
            mid = np.where(on, tangent(z_at(fx + s_mid * gx, fy + s_mid * gy), d + s_mid), -np.inf)
            s_end = np.maximum(t_exit - nudge, 0.0)
            end = tangent(z_at(fx + s_end * gx, fy + s_end * gy), d + s_end)
            best = np.where(go, np.maximum.reduce([best, mid, end]), best)
            d = np.where(go, d + np.where(walk, t_exit, np.maximum(t_exit, dist)), d)
    return best


#: Cycles' bump terminator terms (module docstring): NONE, GGX (Blender 4.5 on), CUBIC (4.2).
TERMINATOR_MODELS = ("NONE", "GGX", "CUBIC")
#: Entries of the world-factor table over cos d in [0, 1]: linear between them it is within 1.3e-3
#: of the integral (the largest gaps: GGX's kink at tan^2 d = 8, the cubic's near cos d = 1).
WORLD_TABLE_SIZE = 257
#: Quadrature of the table: polar x azimuth cells over the sky above the polygon.
_TABLE_GRID = (256, 256)


def _check_terminator(model):
    if model not in TERMINATOR_MODELS:
        raise ValueError(f"unknown terminator model {model!r}; one of {', '.join(TERMINATOR_MODELS)}")


def terminator_term(cos_smooth_light, cos_shading_light, cos_tilt, model="GGX"):
    """Cycles' fade ``G`` of the light on a diffuse closure with a tilted normal (module docstring).

    ``cos_smooth_light`` = N . l (the smooth normal), ``cos_shading_light`` = n . l (the closure's),
    ``cos_tilt`` = N . n. 0 where the light is under the smooth surface or behind ``n``; 1 for
    ``model="NONE"`` on the lit side. Arrays broadcast."""
    _check_terminator(model)
    cs = np.asarray(cos_smooth_light, np.float64)
    cn = np.asarray(cos_shading_light, np.float64)
    cd = np.clip(np.asarray(cos_tilt, np.float64), 1e-6, 1.0)
    valid = (cs > 0.0) & (cn > 0.0)
    if model == "NONE":
        g = np.ones(np.broadcast(cs, cn, cd).shape)
    elif model == "GGX":
        a2 = np.minimum(0.125 * (1.0 - cd * cd) / (cd * cd), 1.0)
        c2 = np.maximum(cs * cs, 1e-12)
        g = 2.0 / (1.0 + np.sqrt(1.0 + a2 * (1.0 - c2) / c2))
    else:
        x = np.clip(cs / np.maximum(cn * cd, 1e-12), 0.0, 1.0)
        g = np.where(x >= 1.0, 1.0, x + x * x - x * x * x)
    return np.where(valid, g, 0.0)


_WORLD_TABLES = {}


def world_factor_table(model="GGX"):
    """``F`` of :func:`terminator_world_factor` at ``cos d = i / (WORLD_TABLE_SIZE - 1)``: the
    midpoint quadrature of ``max(0, n . w) G(w) / pi`` over the sky above the polygon (a 256 x 256
    grid of polar and azimuth cells, the azimuth over half the circle: the integrand is symmetric
    about the plane of N and n; within 6e-4 of a 512 x 512 grid). Computed once per model (about 0.15 s)."""
    _check_terminator(model)
    table = _WORLD_TABLES.get(model)
    if table is None:
        nt, nphi = _TABLE_GRID
        t = (np.arange(nt) + 0.5) * (0.5 * math.pi / nt)
        phi = (np.arange(nphi) + 0.5) * (math.pi / nphi)
        sin_t, cos_t = np.sin(t)[:, None], np.cos(t)[:, None]
        weight = 2.0 * sin_t * (0.5 * math.pi / nt) * (math.pi / nphi) / math.pi
        table = np.empty(WORLD_TABLE_SIZE)
        for i, cd in enumerate(np.linspace(0.0, 1.0, WORLD_TABLE_SIZE)):
            sd = math.sqrt(max(0.0, 1.0 - cd * cd))
            cn = cd * cos_t + sd * sin_t * np.cos(phi)[None, :]
            g = terminator_term(cos_t, cn, cd, model)
            table[i] = float((np.maximum(cn, 0.0) * g * weight).sum())
        table[-1] = 1.0  # no tilt: the whole sky, no fade (the quadrature's 1 to 1e-5)
        _WORLD_TABLES[model] = table
    return table


def terminator_world_factor(cos_tilt, model="GGX"):
    """What a uniform world of radiance 1 gives the closure of a normal tilted by ``d`` from the
    polygon's (``cos_tilt`` = cos d), as radiance over albedo: ``(1 + cos d) / 2`` for NONE, less
    with the terminator's fade (module docstring); from :func:`world_factor_table`, linear between
    its entries."""
    c = np.clip(np.asarray(cos_tilt, np.float64), 0.0, 1.0)
    if model == "NONE":
        return (1.0 + c) / 2.0
    table = world_factor_table(model)
    return np.interp(c, np.linspace(0.0, 1.0, table.size), table)


def light_weight(shadow, occlusion, cos_light, sun_strength, world_radiance, albedo=0.0, cos_ground=0.0,
                 cos_tilt=1.0, terminator="NONE", cos_smooth=None):
    """The closure factor k of the module docstring (arrays broadcast); 1 where nothing lights.

    ``albedo`` > 0 adds one bounce: the part of the sky the relief hides (1 - A) shows relief
    of that albedo lit by the sun on open ground (``cos_ground``: the sun's elevation sine over the
    polygon) and the world, ``L_r = albedo (E cos_ground / pi + W)``, instead of the world W.
    ``cos_tilt``: the cosine between the shading normal and the polygon's; the flat polygon's
    closure takes no light from under its own plane (Cycles), so it gets ``W (1 + cos_tilt) / 2``
    from the world (the sky view factor of a plane tilted by that angle), and k divides by that.
    ``terminator``: Cycles' bump terminator model (:data:`TERMINATOR_MODELS`); the closure then
    gets ``E cos_l G / pi`` from the sun (``cos_smooth`` = N . l, default ``cos_ground``) and
    ``W F(d)`` from the world (:func:`terminator_term`, :func:`terminator_world_factor`).
    """
    cos_l = np.maximum(np.asarray(cos_light, np.float64), 0.0)
    sun = np.asarray(sun_strength, np.float64) * cos_l / math.pi
    world = np.asarray(world_radiance, np.float64)
    ground = np.asarray(sun_strength, np.float64) * np.maximum(np.asarray(cos_ground, np.float64), 0.0) / math.pi
    occ = np.asarray(occlusion, np.float64)
    bounce = (1.0 - occ) * np.asarray(albedo, np.float64) * (ground + world)
    if terminator == "NONE":
        received = sun + world * (1.0 + np.asarray(cos_tilt, np.float64)) / 2.0
    else:
        smooth = cos_ground if cos_smooth is None else cos_smooth
        fade = terminator_term(smooth, cos_l, cos_tilt, terminator)
        received = sun * fade + world * terminator_world_factor(cos_tilt, terminator)
    k = (np.asarray(shadow) * sun + occ * world + bounce) / np.where(received > 0.0, received, 1.0)
    return np.where(received > 0.0, k, 1.0)
