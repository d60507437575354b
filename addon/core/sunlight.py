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
surface under one sun and a uniform world up to the bounce estimate, and
weighs the specular part as the diffuse one (docs/comparison.md).
"""

import math

import numpy as np

from .constants import MIN_VZ
from .raymarch import as_rays, check_relief, surface_z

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


def sun_shadow(height, height_scale, midlevel, uv_hit, light_ts, sun_angle=DEFAULT_SUN_ANGLE, steps=16,
               wrap="repeat"):
    """Visible fraction of the sun's disc at the relief over ``uv_hit`` (see the module docstring).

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
    z0 = surface_z(height, uv_hit, height_scale, midlevel, wrap)
    z_top = (1.0 - midlevel) * height_scale
    # Horizontal object units per step; UV per horizontal unit along the sun's azimuth.
    dist = np.maximum(z_top - z0, 0.0) / steps / tan_low
    lz = np.maximum(light_ts[:, 2], MIN_VZ)
    per_unit = light_ts[:, :2] * (np.tan(np.clip(theta, MIN_VZ, 0.5 * math.pi - 1e-6)) / lz)[:, None]
    best = np.full(uv_hit.shape[0], -np.inf)
    for j in range(1, steps + 1):
        d = j * dist
        uv = uv_hit + d[:, None] * per_unit
        rise = surface_z(height, uv, height_scale, midlevel, wrap) - z0
        best = np.maximum(best, rise / np.maximum(d, 1e-12))
    alpha = np.arctan(np.maximum(best, -1e12))
    # Nothing above the start (a flat top, or no room to march): the polygon's own plane.
    alpha = np.where(dist > 0.0, alpha, 0.0)
    lit = disc_fraction(theta - alpha, r)
    return np.where(theta + r > 0.0, lit, 0.0)


def light_weight(shadow, occlusion, cos_light, sun_strength, world_radiance, albedo=0.0, cos_ground=0.0,
                 cos_tilt=1.0):
    """The closure factor k of the module docstring (arrays broadcast); 1 where nothing lights.

    ``albedo`` > 0 adds one bounce: the part of the sky the relief hides (1 - A) shows relief
    of that albedo lit by the sun on open ground (``cos_ground``: the sun's elevation sine over the
    polygon) and the world, ``L_r = albedo (E cos_ground / pi + W)``, instead of the world W.
    ``cos_tilt``: the cosine between the shading normal and the polygon's; the flat polygon's
    closure takes no light from under its own plane (Cycles), so it gets ``W (1 + cos_tilt) / 2``
    from the world (the sky view factor of a plane tilted by that angle), and k divides by that.
    """
    sun = np.asarray(sun_strength, np.float64) * np.maximum(np.asarray(cos_light, np.float64), 0.0) / math.pi
    world = np.asarray(world_radiance, np.float64)
    ground = np.asarray(sun_strength, np.float64) * np.maximum(np.asarray(cos_ground, np.float64), 0.0) / math.pi
    occ = np.asarray(occlusion, np.float64)
    bounce = (1.0 - occ) * np.asarray(albedo, np.float64) * (ground + world)
    total = sun + world * (1.0 + np.asarray(cos_tilt, np.float64)) / 2.0
    k = (np.asarray(shadow) * sun + occ * world + bounce) / np.where(total > 0.0, total, 1.0)
    return np.where(total > 0.0, k, 1.0)
