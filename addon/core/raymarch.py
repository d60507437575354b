# SPDX-License-Identifier: GPL-3.0-or-later
"""Reference ray marchers of the parallax family, numpy only, vectorised over rays.

This module is the authority that the shader node groups (addon/nodes/parallax.py),
the OSL shader (shaders/bumpkit_parallax.osl) and the distance-map march are
tested against. Every definition below is exact; a shader that matches it
matches the tests.

Geometry (docs/conventions.md)
--------------------------------
Texture space at a surface point has the basis ``S = dP/ds``, ``T = dP/dt``
(object space, with their lengths: object units per UV unit) and the unit
object-space normal ``N``. A texture-space vector ``(ds, dt, dz)`` is the
object-space vector ``ds*S + dt*T + dz*N``: ``ds, dt`` are in UV units and
``dz`` is in object units.

The relief surface is ``z(s, t) = (h(s, t) - m) * H`` (object units; z = 0 is
the polygon, negative is carved), with ``h`` the height map sampled bilinearly
as Blender's Linear interpolation (:func:`addon.core.texture.sample_bilinear`,
wrap ``'repeat'`` (Blender REPEAT) or ``'clamp'`` (Blender EXTEND)), ``H`` the
height scale (object units, ``H >= 0``; a depth map is inverted instead) and
``m`` the midlevel. The relief lies between
``z_top = (1 - m) * H`` and ``z_bottom = -m * H``.

The view vector ``V = (V.x, V.y, V.z)`` is the *toward-eye* direction in texture
space: ``V = [S T N]^-1 normalize(E_obj)`` (:func:`view_to_texture`), where
``E_obj`` is the object-space vector from the shaded point toward the eye. The
eye ray that arrives at the polygon point with UV ``uv0`` is, at height ``z``::

    uv(z) = uv0 + z * V.xy / V.z

(z < 0 below the polygon). ``V.z`` is clamped to at least :data:`MIN_VZ` so that
a ray grazing or behind the polygon stays finite (shaders do the same).

Outputs per ray: the hit UV ``(s, t)``, ``depth = -z`` at the hit (object units
below the polygon; positive into the surface, negative above it when m < 1),
and ``mask``: 1 where the hit UV lies in [0, 1]^2 (closed) or the wrap is
``'repeat'``, else 0 (rays that leave a clamped texture: silhouettes of open
borders).

Techniques
----------
PARALLAX (Kaneko 2001)
    ``uv = uv0 + (h(uv0) - m) * H * V.xy / V.z``; ``depth = (m - h(uv0)) * H``.
PARALLAX_LIMITED (offset limiting, Welsh 2004)
    ``uv = uv0 + (h(uv0) - m) * H * V.xy``; ``depth = (m - h(uv0)) * H``.
    (V is a unit vector in object space mapped to texture space, so the shift
    is bounded by ``H * |V.xy|`` whatever the angle.)
RELIEF (Policarpo et al. 2005)
    Linear search: ``z_i = z_top - i * (z_top - z_bottom) / N`` for i = 0..N;
    the first i with ``z_i <= z(uv(z_i))`` (at or below the surface) is taken;
    i = N always qualifies because h >= 0. Then M bisection steps between
    ``a = z_{i-1}`` (above) and ``b = z_i`` (below): ``c = (a + b) / 2``; if
    ``c <= z(uv(c))`` then ``b = c`` else ``a = c``. The hit is the midpoint
    ``(a + b) / 2`` of the final interval (M = 0: of the linear interval). If
    i = 0 (the ray starts on a texel at h = 1) the interval is ``[z_0, z_0]``.
POM (Tatarchuk 2006)
    Step count ``n = max(1, floor(max_steps + (min_steps - max_steps) * cos_theta
    + 0.5))`` with ``cos_theta = |dot(normalize(E_obj), N)|``; the same linear
    search with n steps; then, with ``d = z_ray - z_surface`` at the last sample
    above (A, d_A > 0) and the first at or below (B, d_B <= 0),
    ``f = d_A / (d_A - d_B)`` and ``z_hit = z_A + f * (z_B - z_A)``. If i = 0 the
    hit is ``z_0``.

Steps that follow the texture (``step_texels``, RELIEF and POM; off by
default): the step count of each ray becomes
``n = clip(ceil(X / step_texels), n_min, steps)`` with
``X = max(|ds| * W, |dt| * Ht)``, ``(ds, dt) = (z_top - z_bottom) * V.xy / V.z``,
the texels the ray crosses between z_top and z_bottom along its longer axis
(:func:`texel_steps`): a tiled texture, a taller relief or a lower angle get
more steps, ``steps`` is the user's maximum, ``n_min`` is 1 for RELIEF and
``min_steps`` for POM (whose angle rule it replaces).

Self-shadowing (:func:`shadow`) is a second march toward the light that starts
on the relief surface at the hit UV (for every technique), documented there.
"""

import numpy as np

from .. import techniques as _techniques
from .texture import sample_bilinear
from . import constants as _constants

#: The parallax family (addon/techniques.py): the techniques :func:`march` implements.
TECHNIQUES = _techniques.ids(family=_techniques.PARALLAX)
SHADOW_MODES = ("NONE", "HARD", "SOFT")
#: Where the shadow march starts: on the surface at the hit UV, or at the hit depth.
SHADOW_STARTS = ("SURFACE", "HIT")

#: Smallest V.z (and L.z) used in a division: keeps grazing rays finite.
MIN_VZ = _constants.MIN_VZ
#: A shadow blocker must rise this fraction of H above the light ray (guards
#: against a hit that lies a rounding error below the surface shadowing itself).
SHADOW_BIAS = _constants.SHADOW_BIAS


def as_rays(uv0, view_ts):
    uv0 = np.asarray(uv0, dtype=np.float64).reshape(-1, 2)
    view_ts = np.asarray(view_ts, dtype=np.float64).reshape(-1, 3)
    if uv0.shape[0] != view_ts.shape[0]:
        raise ValueError(f"uv0 has {uv0.shape[0]} rays but view_ts has {view_ts.shape[0]}")
    return uv0, view_ts


def check_relief(height, height_scale, midlevel, wrap):
    height = np.asarray(height, dtype=np.float64)
    if height.ndim != 2 or height.size == 0:
        raise ValueError(f"height must be a non-empty (H, W) array, got shape {height.shape}")
    if wrap not in ("repeat", "clamp"):
        raise ValueError(f"unknown wrap mode {wrap!r}; expected 'repeat' or 'clamp'")
    if not np.isfinite(height_scale) or not np.isfinite(midlevel):
        raise ValueError("height_scale and midlevel must be finite")
    if height_scale < 0:
        # The march runs from z_top down to z_bottom; a negative H would turn it
        # upside down. Invert the height map instead.
        raise ValueError(f"height_scale must be >= 0 (got {height_scale}); invert the height map for depth maps")
    return height


def clamp_mask(uv, wrap):
    if wrap == "repeat":
        return np.ones(uv.shape[0])
    inside = np.all((uv >= 0.0) & (uv <= 1.0), axis=1)
    return inside.astype(np.float64)


def surface_z(height, uv, height_scale, midlevel, wrap):
    """Relief surface z at ``uv`` (n, 2) -> (n,), object units."""
    return (sample_bilinear(height, uv[:, 0], uv[:, 1], wrap) - midlevel) * height_scale


def view_to_texture(E_obj, S, T, N, normalize=True):
    """Object-space vectors into texture space: ``[S T N]^-1 E``, per ray.

    Parameters
    ----------
    E_obj : (n, 3) or (3,) float
        Object-space vectors (toward the eye for view rays, toward the light
        for shadow rays). Normalised first when ``normalize`` (the contract:
        V comes from the *normalised* object-space eye vector).
    S, T : (n, 3) or (3,) float
        Object-space dP/ds and dP/dt with their lengths.
    N : (n, 3) or (3,) float
        Object-space normal; normalised here.

    Returns
    -------
    (n, 3) float64
        ``(ds, dt, dz)``: ds, dt in UV units, dz in object units.
    """
    E = np.atleast_2d(np.asarray(E_obj, dtype=np.float64))
    S = np.atleast_2d(np.asarray(S, dtype=np.float64))
    T = np.atleast_2d(np.asarray(T, dtype=np.float64))
    N = np.atleast_2d(np.asarray(N, dtype=np.float64))
    n = max(len(E), len(S), len(T), len(N))
    E, S, T, N = (np.broadcast_to(a, (n, 3)) for a in (E, S, T, N))
    N = N / np.linalg.norm(N, axis=1, keepdims=True)
    if normalize:
        E = E / np.linalg.norm(E, axis=1, keepdims=True)
    basis = np.stack([S, T, N], axis=2)  # columns S, T, N: (n, 3, 3)
    det = np.linalg.det(basis)
    if np.any(np.abs(det) < 1e-20):
        raise ValueError("degenerate texture-space frame: S, T and N are (nearly) coplanar")
    return np.linalg.solve(basis, E[:, :, None])[:, :, 0]


def ray_uv(uv0, view_ts, z):
    """UV of the eye ray at height ``z``: ``uv0 + z * V.xy / max(V.z, MIN_VZ)``.

    uv0 (n, 2), view_ts (n, 3), z (n,) -> (n, 2).
    """
    vz = np.maximum(view_ts[:, 2], MIN_VZ)
    return uv0 + (np.asarray(z, dtype=np.float64) / vz)[:, None] * view_ts[:, :2]


def parallax(height, height_scale, midlevel, uv0, view_ts, wrap="repeat"):
    """Parallax mapping (Kaneko 2001): one height read, offset ``b * V.xy / V.z``.

    height (H, W) in file order; uv0 (n, 2); view_ts (n, 3) toward the eye in
    texture space. Returns ``uv (n, 2), depth (n,), mask (n,)``.
    """
    height = check_relief(height, height_scale, midlevel, wrap)
    uv0, view_ts = as_rays(uv0, view_ts)
    z = surface_z(height, uv0, height_scale, midlevel, wrap)
    uv = ray_uv(uv0, view_ts, z)
    return uv, -z, clamp_mask(uv, wrap)


def parallax_limited(height, height_scale, midlevel, uv0, view_ts, wrap="repeat"):
    """Offset-limited parallax (Welsh 2004): offset ``b * V.xy`` (no division by V.z).

    Same arguments and returns as :func:`parallax`.
    """
    height = check_relief(height, height_scale, midlevel, wrap)
    uv0, view_ts = as_rays(uv0, view_ts)
    z = surface_z(height, uv0, height_scale, midlevel, wrap)
    uv = uv0 + z[:, None] * view_ts[:, :2]
    return uv, -z, clamp_mask(uv, wrap)


def _linear_search(height, height_scale, midlevel, uv0, view_ts, steps, wrap):
    """Shared linear search; ``steps`` (n,) int >= 1 per ray.

    Returns ``z_above (n,), z_below (n,), d_above (n,), d_below (n,)`` with
    ``d = z_ray - z_surface`` at the two samples; at i = 0 both are sample 0.
    """
    n = uv0.shape[0]
    z_top = (1.0 - midlevel) * height_scale
    z_bottom = -midlevel * height_scale
    dz = (z_top - z_bottom) / steps
    z_prev = np.full(n, z_top)
    d_prev = np.zeros(n)
    z_below = np.full(n, z_bottom)
    d_below = np.zeros(n)
    z_above = np.full(n, z_top)
    d_above = np.zeros(n)
    found = np.zeros(n, dtype=bool)
    for i in range(int(steps.max()) + 1):
        active = ~found & (i <= steps)
        if not active.any():
            break
        # The last step lands on z_bottom exactly, whatever the rounding.
        z = np.where(i >= steps, z_bottom, z_top - i * dz)
        idx = np.nonzero(active)[0]
        d = z[idx] - surface_z(height, ray_uv(uv0[idx], view_ts[idx], z[idx]), height_scale, midlevel, wrap)
        hit = d <= 0.0
        # i == N always qualifies (h >= 0): guard against h slightly below 0 by rounding.
        hit |= i >= steps[idx]
        hi = idx[hit]
        first = i == 0
        z_below[hi] = z[hi]
        d_below[hi] = d[hit]
        z_above[hi] = z[hi] if first else z_prev[hi]
        d_above[hi] = d[hit] if first else d_prev[hi]
        found[hi] = True
        z_prev[idx] = z[idx]
        d_prev[idx] = d
    return z_above, z_below, d_above, d_below


def texel_steps(shape, height_scale, view_ts, step_texels, min_steps, max_steps):
    """Per-ray step counts that follow the texture (module docstring), ``(n,)`` int.

    shape : (rows, cols) of the height map; view_ts (n, 3); step_texels > 0
    texels per step; min_steps <= max_steps bounds.
    """
    if not step_texels > 0.0:
        raise ValueError(f"step_texels must be > 0, got {step_texels}")
    rows, cols = shape
    vz = np.maximum(view_ts[:, 2], MIN_VZ)
    span = height_scale / vz
    crossed = np.maximum(np.abs(view_ts[:, 0]) * span * cols, np.abs(view_ts[:, 1]) * span * rows)
    n = np.ceil(crossed / float(step_texels) - 1e-9)
    return np.clip(n, max(int(min_steps), 1), max(int(max_steps), 1)).astype(np.int64)


def relief(height, height_scale, midlevel, uv0, view_ts, steps=32, refine_steps=6, wrap="repeat", step_texels=None):
    """Relief mapping (Policarpo et al. 2005): N linear steps, then M bisection steps.

    Parameters
    ----------
    height : (H, W) float, file order, values in [0, 1]
    height_scale, midlevel : float (H object units, m)
    uv0 : (n, 2) float; view_ts : (n, 3) toward-eye in texture space
    steps : int N >= 1 (with ``step_texels``: the maximum); refine_steps : int M >= 0
    wrap : 'repeat' | 'clamp'
    step_texels : None (N steps for every ray) or texels per step (:func:`texel_steps`)

    Returns
    -------
    uv (n, 2), depth (n,), mask (n,)
    """
    height = check_relief(height, height_scale, midlevel, wrap)
    uv0, view_ts = as_rays(uv0, view_ts)
    steps = int(steps)
    if steps < 1 or int(refine_steps) < 0:
        raise ValueError("relief needs steps >= 1 and refine_steps >= 0")
    n = uv0.shape[0]
    per_ray = np.full(n, steps) if step_texels is None else texel_steps(
        height.shape, height_scale, view_ts, step_texels, 1, steps)
    a, b, _, _ = _linear_search(height, height_scale, midlevel, uv0, view_ts, per_ray, wrap)
    for _ in range(int(refine_steps)):
        c = 0.5 * (a + b)
        below = c <= surface_z(height, ray_uv(uv0, view_ts, c), height_scale, midlevel, wrap)
        b = np.where(below, c, b)
        a = np.where(below, a, c)
    z = 0.5 * (a + b)
    uv = ray_uv(uv0, view_ts, z)
    return uv, -z, clamp_mask(uv, wrap)


def pom_steps(cos_theta, min_steps, max_steps):
    """POM step count per ray: ``max(1, floor(max + (min - max) * |cos| + 0.5))`` (n,) int."""
    cos_theta = np.abs(np.asarray(cos_theta, dtype=np.float64))
    n = np.floor(max_steps + (min_steps - max_steps) * cos_theta + 0.5)
    return np.maximum(1, n).astype(np.int64)


def pom(height, height_scale, midlevel, uv0, view_ts, min_steps=8, max_steps=32, cos_theta=None, wrap="repeat",
        step_texels=None):
    """Parallax occlusion mapping (Tatarchuk 2006).

    Step count from the view angle (:func:`pom_steps`), linear search, then
    linear interpolation between the last sample above and the first below.

    Parameters
    ----------
    cos_theta : (n,) float or None
        ``|dot(normalize(E_obj), N)|``. When None it is taken as ``|V.z|``,
        which equals it when S and T are perpendicular to N (a plane, or
        tangent-space frames); pass it explicitly for skewed frames.
    step_texels : None (the angle rule) or texels per step: the count
        :func:`texel_steps` between ``min_steps`` and ``max_steps`` instead
    Other parameters as :func:`relief`.

    Returns
    -------
    uv (n, 2), depth (n,), mask (n,)
    """
    height = check_relief(height, height_scale, midlevel, wrap)
    uv0, view_ts = as_rays(uv0, view_ts)
    if cos_theta is None:
        cos_theta = view_ts[:, 2]
    if step_texels is None:
        steps = np.broadcast_to(pom_steps(cos_theta, min_steps, max_steps), (uv0.shape[0],))
    else:
        steps = texel_steps(height.shape, height_scale, view_ts, step_texels, min_steps, max_steps)
    za, zb, da, db = _linear_search(height, height_scale, midlevel, uv0, view_ts, steps, wrap)
    denom = da - db
    # In [0, 1]: the hit stays between the two samples. A height outside [0, 1] (a float image)
    # lies outside the march's slab: below z_bottom the forced last sample is still above it
    # (d_below > 0), and da / (da - db) would land past it, or anywhere where db nears da.
    f = np.clip(np.where(denom > 0.0, da / np.where(denom > 0.0, denom, 1.0), 0.0), 0.0, 1.0)
    z = za + f * (zb - za)
    uv = ray_uv(uv0, view_ts, z)
    return uv, -z, clamp_mask(uv, wrap)


def march(technique, height, height_scale, midlevel, uv0, view_ts, steps=32, min_steps=8, refine_steps=6,
          cos_theta=None, wrap="repeat", step_texels=None):
    """Dispatch by technique name (see :data:`TECHNIQUES`); POM uses ``steps`` as its maximum.

    ``step_texels`` (RELIEF and POM only): steps that follow the texture.
    """
    if technique == "PARALLAX":
        return parallax(height, height_scale, midlevel, uv0, view_ts, wrap)
    if technique == "PARALLAX_LIMITED":
        return parallax_limited(height, height_scale, midlevel, uv0, view_ts, wrap)
    if technique == "RELIEF":
        return relief(height, height_scale, midlevel, uv0, view_ts, steps, refine_steps, wrap, step_texels)
    if technique == "POM":
        return pom(height, height_scale, midlevel, uv0, view_ts, min_steps, steps, cos_theta, wrap, step_texels)
    raise ValueError(f"unknown technique {technique!r}; expected one of {TECHNIQUES}")


def shadow(height, height_scale, midlevel, uv_hit, depth_hit, light_ts, steps=16, mode="HARD", softness=0.1,
           wrap="repeat", start="SURFACE"):
    """Self-shadowing: a second march from the hit toward the light.

    The light ray starts ON the relief surface at the hit UV,
    ``z_0 = z_surface(uv_hit) = (h(uv_hit) - m) * H``, for every technique
    (``start='SURFACE'``, the default and what the node groups and the OSL
    shader do). Why the surface and not the march's depth: PARALLAX and
    PARALLAX_LIMITED report the depth of the *unshifted* UV,
    ``(m - h(uv0)) * H``, while the point they shade is ``uv_hit``; starting
    there puts the start below the surface wherever h(uv_hit) > h(uv0) and the
    point shadows itself (most of every lit brick top went dark). RELIEF's
    bisection and POM's interpolation land on the surface only up to their
    precision (POM's chord can end below a convex surface), so the same rule
    removes their self-shadowing too; on a flat top it makes the start exact.
    ``start='HIT'`` starts at ``z_0 = -depth_hit`` instead (the former rule,
    kept for callers that march from their own hit, e.g. distance maps).

    The ray runs along ``L = light_ts`` (toward the light, texture space, from
    the normalised object-space light vector through :func:`view_to_texture`;
    the light vector is world space toward the light, as a sun's
    ``-Z`` axis reversed, brought to object space) and is sampled at
    ``z_j = z_0 + j * (z_top - z_0) / steps`` for j = 1..steps, at
    ``uv_j = uv_hit + (z_j - z_0) * L.xy / max(L.z, MIN_VZ)``. The height of
    the surface above the ray there, in units of H, is
    ``e_j = (z_surface(uv_j) - z_j) / H``.

    * ``'NONE'``: 1 everywhere.
    * ``'HARD'``: 0 if any ``e_j > SHADOW_BIAS``, else 1.
    * ``'SOFT'`` (after Tatarchuk 2006's penumbra estimate: blockers close to the
      point and high above the ray darken most): with weights
      ``w_j = 1 - (j - 1) / steps``,
      ``shadow = 1 - clip(max_j (e_j - SHADOW_BIAS) * w_j / softness, 0, 1)``.
      ``softness`` is the blocker height (fraction of H) that makes a full
      shadow at the nearest sample; smaller is harder, and ``softness -> 0``
      tends to HARD.

    A light at or below the polygon's horizon (``L.z <= 0``) gives 0.

    Parameters
    ----------
    height : (H, W) file order; uv_hit (n, 2); light_ts (n, 3)
    depth_hit : (n,) the march's hit depth; used only with ``start='HIT'``
        (may be None otherwise)
    steps : int >= 1; mode : 'NONE' | 'HARD' | 'SOFT'; softness : float > 0
    start : 'SURFACE' | 'HIT'

    Returns
    -------
    (n,) float64 in [0, 1], 1 = lit.
    """
    height = check_relief(height, height_scale, midlevel, wrap)
    uv_hit, light_ts = as_rays(uv_hit, light_ts)
    n = uv_hit.shape[0]
    if mode not in SHADOW_MODES:
        raise ValueError(f"unknown shadow mode {mode!r}; expected one of {SHADOW_MODES}")
    if start not in SHADOW_STARTS:
        raise ValueError(f"unknown shadow start {start!r}; expected one of {SHADOW_STARTS}")
    if mode == "NONE":
        return np.ones(n)
    if int(steps) < 1:
        raise ValueError("shadow needs steps >= 1")
    if mode == "SOFT" and not softness > 0.0:
        raise ValueError("soft shadows need softness > 0")
    steps = int(steps)
    scale = height_scale if height_scale != 0.0 else 1.0
    z_top = (1.0 - midlevel) * height_scale
    if start == "SURFACE":
        z_hit = surface_z(height, uv_hit, height_scale, midlevel, wrap)
    else:
        if depth_hit is None:
            raise ValueError("start='HIT' needs depth_hit")
        z_hit = -np.asarray(depth_hit, dtype=np.float64).reshape(-1)
    dz = (z_top - z_hit) / steps
    lz = np.maximum(light_ts[:, 2], MIN_VZ)
    occlusion = np.zeros(n)
    for j in range(1, steps + 1):
        z = z_hit + j * dz
        uv = uv_hit + ((z - z_hit) / lz)[:, None] * light_ts[:, :2]
        e = (surface_z(height, uv, height_scale, midlevel, wrap) - z) / scale
        if mode == "HARD":
            occlusion = np.maximum(occlusion, (e > SHADOW_BIAS).astype(np.float64))
        else:
            w = 1.0 - (j - 1) / steps
            occlusion = np.maximum(occlusion, (e - SHADOW_BIAS) * w / softness)
    lit = 1.0 - np.clip(occlusion, 0.0, 1.0)
    return np.where(light_ts[:, 2] > 0.0, lit, 0.0)


def camera_rays(cam_matrix, angle, resolution):
    """World-space rays through pixel centres, as Blender's perspective camera.

    Parameters
    ----------
    cam_matrix : (4, 4) float
        The camera object's ``matrix_world`` (the camera looks down its local
        -Z with +Y up; no scale).
    angle : float
        Field of view in radians along the larger image side (Blender's
        ``camera.data.angle`` with sensor fit AUTO).
    resolution : (width, height) int

    Returns
    -------
    origin (3,), directions (height, width, 3) unit vectors, file row order
    (row 0 = top of the image, as an EXR read back).
    """
    m = np.asarray(cam_matrix, dtype=np.float64)
    w, h = int(resolution[0]), int(resolution[1])
    half = np.tan(0.5 * angle)
    big = max(w, h)
    x = ((np.arange(w) + 0.5) - 0.5 * w) / big * 2.0 * half
    y = (0.5 * h - (np.arange(h) + 0.5)) / big * 2.0 * half
    xx, yy = np.meshgrid(x, y)
    local = np.stack([xx, yy, -np.ones_like(xx)], axis=-1)
    world = local @ m[:3, :3].T
    world /= np.linalg.norm(world, axis=-1, keepdims=True)
    return m[:3, 3].copy(), world


def camera_rays_to_plane(cam_matrix, angle, resolution, obj_matrix, origin, S, T, N=None, uv_origin=(0.0, 0.0)):
    """Per-pixel start UV and texture-space view vector for a flat, UV-affine surface.

    The surface is, in object space, ``P(s, t) = origin + (s - s0) * S + (t - t0) * T``
    (``uv_origin = (s0, t0)``), with unit normal ``N`` (default
    ``normalize(S x T)``), and ``obj_matrix`` its object's ``matrix_world``.
    Rays are intersected in object space; the toward-eye vector is
    ``E_obj = -d_obj`` normalised and brought to texture space with
    :func:`view_to_texture` (the frame the shaders read from the attributes).

    Returns
    -------
    uv0 : (h, w, 2) float64, file row order (NaN where the ray misses the plane)
    view_ts : (h, w, 3) float64
    hit : (h, w) bool, the ray meets the plane in front of the camera (any UV)
    cos_theta : (h, w) float64, ``|dot(normalize(E_obj), N)|``
    """
    S = np.asarray(S, dtype=np.float64)
    T = np.asarray(T, dtype=np.float64)
    N = np.cross(S, T) if N is None else np.asarray(N, dtype=np.float64)
    N = N / np.linalg.norm(N)
    o_world, d_world = camera_rays(cam_matrix, angle, resolution)
    inv = np.linalg.inv(np.asarray(obj_matrix, dtype=np.float64))
    o = inv[:3, :3] @ o_world + inv[:3, 3]
    d = d_world @ inv[:3, :3].T
    origin = np.asarray(origin, dtype=np.float64)
    denom = d @ N
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = ((origin - o) @ N) / denom
    hit = np.isfinite(lam) & (lam > 0.0)
    p = o + np.where(hit, lam, np.nan)[..., None] * d
    rel = p - origin
    basis = np.stack([S, T, N], axis=1)  # columns
    coords = rel @ np.linalg.inv(basis).T
    uv0 = coords[..., :2] + np.asarray(uv_origin, dtype=np.float64)
    shape = d.shape[:2]
    e = -d.reshape(-1, 3)
    view_ts = view_to_texture(e, S, T, N).reshape(shape + (3,))
    cos_theta = np.abs(e @ N / np.linalg.norm(e, axis=1)).reshape(shape)
    return uv0, view_ts, hit, cos_theta


def surface_normal(height, height_scale, uv, S, T, N, wrap="repeat"):
    """Object-space unit normal of the relief surface at ``uv``, from the height's slopes.

    Slopes are central differences one texel apart:
    ``h_s = (h(s + 1/W, t) - h(s - 1/W, t)) * W / 2``, likewise ``h_t`` with the
    image height. The relief surface ``P(s, t) = s*S + t*T + z(s, t)*N`` has
    tangents ``S + H*h_s*N`` and ``T + H*h_t*N``; the normal is their cross
    product, oriented to the side of N.

    height (H, W); uv (n, 2); S, T, N (n, 3) or (3,) object space -> (n, 3).
    """
    height = np.asarray(height, dtype=np.float64)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    rows, cols = height.shape
    ds, dt = 1.0 / cols, 1.0 / rows
    s, t = uv[:, 0], uv[:, 1]
    h_s = (sample_bilinear(height, s + ds, t, wrap) - sample_bilinear(height, s - ds, t, wrap)) * (0.5 * cols)
    h_t = (sample_bilinear(height, s, t + dt, wrap) - sample_bilinear(height, s, t - dt, wrap)) * (0.5 * rows)
    S = np.broadcast_to(np.asarray(S, dtype=np.float64), (uv.shape[0], 3))
    T = np.broadcast_to(np.asarray(T, dtype=np.float64), (uv.shape[0], 3))
    N = np.broadcast_to(np.asarray(N, dtype=np.float64), (uv.shape[0], 3))
    N = N / np.linalg.norm(N, axis=1, keepdims=True)
    du = S + (height_scale * h_s)[:, None] * N
    dv = T + (height_scale * h_t)[:, None] * N
    n = np.cross(du, dv)
    n *= np.sign(np.sum(n * N, axis=1, keepdims=True) + 1e-300)
    return n / np.linalg.norm(n, axis=1, keepdims=True)
