# SPDX-License-Identifier: GPL-3.0-or-later
"""The glossy lobe's sky share by rays into the lobe: the reference for core/sunlight.reflection_share.

From each hit, microfacet normals are drawn from GGX's ``D cos`` (stratified), the eye reflected
about them, each direction weighted by the single-scattering estimator ``F G (v.m) / ((n.v)(n.m))``
(the dielectric Fresnel of IOR 1.5, Smith's G) and marched in fine even steps over the triangles
of a ``core.exact.Grid`` until it leaves the relief's top. The share is the weight of the rays that
leave unblocked over the weight of all rays above the polygon (a reflection closure on the polygon
gets no light from under it). Plane: S = T = (2, 0, 0), (0, 2, 0), N = z, object space = texture
frame scaled.
"""

import math

import numpy as np

from addon.core.specular import dielectric_fresnel


def _frame(n):
    a = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    tx = np.cross(a, n)
    tx /= np.linalg.norm(tx, axis=1, keepdims=True)
    return tx, np.cross(n, tx)


def _blocked(grid, height_scale, midlevel, uv, z0, w, samples, reach):
    """Whether rays from ``uv`` (height ``z0``) along object-space unit ``w`` (z > 0) meet the relief."""
    z_top = (1.0 - midlevel) * height_scale
    horiz = np.sqrt(np.maximum(1.0 - w[:, 2] ** 2, 0.0))
    exit_d = np.minimum(np.maximum(z_top - z0, 0.0) / np.maximum(w[:, 2], 1e-6) * horiz, reach)
    per = w[:, :2] / np.maximum(horiz, 1e-9)[:, None] / 2.0   # UV per horizontal object unit
    slope = w[:, 2] / np.maximum(horiz, 1e-9)
    hit = np.zeros(len(uv), bool)
    for f in (np.arange(samples) + 1.0) / samples:
        d = f * exit_d
        p = uv + d[:, None] * per
        hit |= (grid.height(p[:, 0], p[:, 1]) - midlevel) * height_scale > z0 + d * slope + 1e-9
    return hit


def lobe_share(grid, height_scale, midlevel, uv, normal, eye, roughness, strata=(6, 8), samples=300, reach=3.0,
               seed=0):
    """``(n,)`` share of the lobe's weight above the polygon whose rays see the sky; ``normal``,
    ``eye``: ``(n, 3)`` unit object-space vectors (the hit triangle's face normal, toward the eye)."""
    rng = np.random.default_rng(seed)
    n = len(uv)
    alpha = max(float(roughness) ** 2, 1e-4)
    tx, ty = _frame(normal)
    nv = np.maximum(np.sum(normal * eye, axis=1), 1e-6)
    z0 = (grid.height(uv[:, 0], uv[:, 1]) - midlevel) * height_scale

    def g1(c):
        c = np.clip(c, 1e-6, 1.0)
        return 2.0 / (1.0 + np.sqrt(1.0 + alpha * alpha * (1.0 - c * c) / (c * c)))

    up_weight = np.zeros(n)
    sky_weight = np.zeros(n)
    for i in range(strata[0]):
        for j in range(strata[1]):
            u1 = (i + rng.random(n)) / strata[0]
            u2 = (j + rng.random(n)) / strata[1]
            cm = 1.0 / np.sqrt(1.0 + alpha * alpha * u1 / (1.0 - u1))
            sm = np.sqrt(1.0 - cm * cm)
            ph = 2.0 * math.pi * u2
            m = tx * (sm * np.cos(ph))[:, None] + ty * (sm * np.sin(ph))[:, None] + normal * cm[:, None]
            vm = np.sum(m * eye, axis=1)
            w = 2.0 * vm[:, None] * m - eye
            nl = np.sum(w * normal, axis=1)
            wt = np.where((nl > 0) & (vm > 0), dielectric_fresnel(vm, 1.5) * g1(nv) * g1(nl) * vm / (nv * cm), 0.0)
            up = w[:, 2] > 1e-4
            wt = np.where(up, wt, 0.0)
            up_weight += wt
            open_ = np.zeros(n, bool)
            if up.any():
                open_[up] = ~_blocked(grid, height_scale, midlevel, uv[up], z0[up], w[up], samples, reach)
            sky_weight += wt * open_
    return sky_weight / np.maximum(up_weight, 1e-12), up_weight > 1e-9
