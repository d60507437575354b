# SPDX-License-Identifier: GPL-3.0-or-later
"""How a dielectric specular lobe answers a scaled Fresnel: the numpy side of the split's specular weight.

The light split (blender/lighting.py) can only dim the Principled BSDF's specular through its
Specular IOR Level, which scales the reflectance at normal incidence, F0, and sets the IOR from
it; the Fresnel curve of that IOR then rises toward 1 at grazing angles for any IOR above 1. So
scaling F0 by ``x`` scales the lobe's light by much less than ``x`` at grazing views: for GGX of
roughness 0.5 seen 65 degrees from the normal, F0 times 0.25 keeps about 0.53 of the reflection.
Over the range that matters it is close to a power law,

    E(mu; x F0) / E(mu; F0) ~ x ^ p(mu),

with ``E`` the lobe's directional albedo at ``mu = n . v`` (GGX with Smith shadowing and the
dielectric Fresnel of the IOR, single scattering), and ``p`` between about 0.25 at grazing views
and 1 at normal incidence; the exponent of a mirror (roughness 0) at the half vector's angle
serves the sun's highlight. Below half the F0 the light falls more slowly than that power (at
grazing views a lobe asked for 0.2 kept 0.10), so the exponent grows with ``u = -ln x``:
``E(mu; x F0) / E(mu; F0) ~ x ^ (p0(mu) + p1(mu) u)`` (:func:`exponent_slope`). To dim the lobe by
``k`` the split sets the level's factor to the ``x`` that solves it (:func:`scale_for`, within 0.01
of the quadrature from k = 0.05 to 1). :func:`exponent_fit` gives ``p0`` and ``p1`` as cubics in
``mu`` for one roughness and F0, whose coefficients the split group takes as inputs.
"""

import math

import numpy as np

#: Stratified microfacet samples per side of the directional-albedo quadrature.
_SAMPLES = 96
#: The view cosines the exponent is fitted over.
_MUS = np.linspace(0.05, 1.0, 24)
#: The F0 scale the exponent is measured at (the middle of the range the weights take).
_PROBE = 0.5
#: Smallest exponent the split uses (a view along the surface: the Fresnel is 1 for any F0).
MIN_EXPONENT = 0.05


def ior_of_f0(f0):
    """The IOR whose normal-incidence reflectance is ``f0`` (``((n - 1) / (n + 1))^2 = f0``)."""
    r = np.sqrt(np.clip(np.asarray(f0, np.float64), 0.0, 0.999999))
    return (1.0 + r) / (1.0 - r)


def dielectric_fresnel(cos_i, ior):
    """Unpolarised Fresnel reflectance of a dielectric of ``ior`` (> 1) at incidence cosine ``cos_i``."""
    c = np.clip(np.asarray(cos_i, np.float64), 1e-6, 1.0)
    n = np.asarray(ior, np.float64)
    cos_t = np.sqrt(np.maximum(1.0 - (1.0 - c * c) / (n * n), 0.0))
    rs = (c - n * cos_t) / (c + n * cos_t)
    rp = (n * c - cos_t) / (n * c + cos_t)
    return 0.5 * (rs * rs + rp * rp)


def ggx_albedo(mu, f0, roughness):
    """Directional albedo of a GGX lobe (alpha = roughness^2, Smith shadowing, the dielectric
    Fresnel of ``f0``'s IOR) seen at ``mu = n . v`` (array): stratified sampling of the
    microfacet normals by ``D cos``."""
    alpha = max(float(roughness) ** 2, 1e-4)
    mu = np.atleast_1d(np.asarray(mu, np.float64))[:, None]
    u = (np.arange(_SAMPLES) + 0.5) / _SAMPLES
    u1, u2 = (a.ravel()[None, :] for a in np.meshgrid(u, u, indexing="ij"))
    tan2 = alpha * alpha * u1 / (1.0 - u1)
    cos_m = 1.0 / np.sqrt(1.0 + tan2)
    sin_m = np.sqrt(1.0 - cos_m * cos_m)
    phi = 2.0 * math.pi * u2
    sin_v = np.sqrt(np.maximum(1.0 - mu * mu, 0.0))
    v_m = sin_v * sin_m * np.cos(phi) + mu * cos_m
    n_l = 2.0 * v_m * cos_m - mu

    def g1(c):
        c = np.clip(c, 1e-6, 1.0)
        return 2.0 / (1.0 + np.sqrt(1.0 + alpha * alpha * (1.0 - c * c) / (c * c)))

    ok = (n_l > 0.0) & (v_m > 0.0)
    w = dielectric_fresnel(v_m, ior_of_f0(f0)) * g1(mu) * g1(n_l) * v_m / (mu * cos_m)
    return np.where(ok, w, 0.0).mean(axis=1)


def level_exponent(mu, roughness, f0):
    """The single power of the half F0, ``log(E(mu; F0 / 2) / E(mu; F0)) / log(1 / 2)``: the factor
    ``k ^ (1 / p)`` before :func:`scale_for` (kept for the tests' comparison)."""
    full = ggx_albedo(mu, f0, roughness)
    half = ggx_albedo(mu, _PROBE * f0, roughness)
    return np.log(np.maximum(half, 1e-30) / np.maximum(full, 1e-30)) / math.log(_PROBE)


#: The F0 scales the exponent and its slope are fitted over (``u = -ln x`` from 0 to 5.3).
_SCALES = np.geomspace(0.005, 1.0, 12)
_FITS = {}


def exponent_slope(mu, roughness, f0):
    """``(p0, p1)`` per ``mu``: ``E(mu; x F0) / E(mu; F0) ~ x ^ (p0 + p1 u)``, ``u = -ln x``, by least
    squares over :data:`_SCALES`. A single power (:func:`level_exponent`) fits from half the F0 to
    all of it, but below that the lobe's light falls more slowly than the power: asked to dim a lobe
    seen at ``mu = 0.1`` by 0.2, the power of the half F0 left 0.10."""
    mu = np.atleast_1d(np.asarray(mu, np.float64))
    full = ggx_albedo(mu, f0, roughness)
    u = -np.log(_SCALES)
    logs = np.stack([np.log(np.maximum(ggx_albedo(mu, x * f0, roughness), 1e-30) / np.maximum(full, 1e-30))
                     for x in _SCALES], axis=1)           # (mu, scales): -ln r = p0 u + p1 u^2
    design = np.stack([u, u * u], axis=1)
    coef, *_ = np.linalg.lstsq(design, -logs.T, rcond=None)
    return coef[0], coef[1]


def exponent_fit(roughness, f0):
    """Cubic coefficients ``((c3, c2, c1, c0) of p0, (c3, c2, c1, c0) of p1)`` of
    :func:`exponent_slope` in ``mu`` for one roughness and F0 (cached)."""
    key = (round(float(roughness), 4), round(float(f0), 5))
    fit = _FITS.get(key)
    if fit is None:
        p0, p1 = exponent_slope(_MUS, *key)
        fit = (tuple(float(c) for c in np.polyfit(_MUS, p0, 3)), tuple(float(c) for c in np.polyfit(_MUS, p1, 3)))
        _FITS[key] = fit
    return fit


def scale_for(k, p0, p1):
    """The F0 scale ``x`` that leaves ``k`` (in [0, 1]) of the lobe's light where it goes as
    ``x ^ (p0 + p1 u)``: ``u = -ln x`` solves ``p1 u^2 + p0 u + ln k = 0``, taken as
    ``-2 ln k / (p0 + sqrt(p0^2 - 4 p1 ln k))`` (no division by ``p1``, which may be 0); ``p0`` at
    least :data:`MIN_EXPONENT`; 0 where ``k`` is 0. The split group's nodes compute the same."""
    k = np.asarray(k, np.float64)
    p0 = np.maximum(np.asarray(p0, np.float64), MIN_EXPONENT)
    ln_k = np.minimum(np.log(np.maximum(k, 1e-30)), 0.0)
    root = np.sqrt(np.maximum(p0 * p0 - 4.0 * np.asarray(p1, np.float64) * ln_k, 0.0))
    return np.exp(2.0 * ln_k / (p0 + root)) * (k > 1e-30)


def level_factor(k, mu, roughness, f0):
    """The Specular IOR Level factor that dims the lobe seen at ``mu`` by ``k`` (:func:`scale_for`)."""
    c0, c1 = exponent_fit(roughness, f0)
    mu = np.asarray(mu, np.float64)
    return scale_for(k, np.polyval(c0, mu), np.polyval(c1, mu))


#: :func:`lobe_width`: ``sigma = LOBE_WIDTH_K * roughness ^ (4 / 3)`` (alpha = roughness^2).
LOBE_WIDTH_K = 0.886
#: The logistic that stands for the normal distribution's CDF (max error 0.0095; Bowling et al.,
#: "A logistic approximation to the cumulative normal distribution", JIEM 2(1), 2009).
LOGISTIC_K = 1.702


def lobe_width(roughness):
    """The spread (radians, one standard deviation) in elevation of a GGX lobe's reflected light,
    as :func:`lobe_share` models it: ``0.886 roughness^(4/3)``, 0.35 at Blender's default 0.5.

    Fitted to the lobe's light above the horizon along the mirror's azimuth (exact horizons, rays
    into the lobe on thin walls at 25 degrees): the best widths were 0.10, 0.35 and 0.65 at
    roughness 0.2, 0.5 and 0.8, within 0.01 of this curve."""
    return LOBE_WIDTH_K * max(float(roughness), 1e-3) ** (4.0 / 3.0)


def lobe_share(theta, horizon, width):
    """The share of a glossy lobe's light above the polygon that comes from above ``horizon``.

    The lobe's reflected light is taken as a normal distribution in elevation about the mirror
    direction's elevation ``theta`` (radians over the polygon, may be below 0) with the standard
    deviation ``width`` (:func:`lobe_width`), cut at the polygon's plane (a reflection closure on
    the polygon gets no light from under it): ``(1 - P(max(horizon, 0))) / (1 - P(0))``, P its CDF
    taken as the logistic of :data:`LOGISTIC_K`, which makes it
    ``(1 + exp(-K theta / w)) / (1 + exp(K (max(horizon, 0) - theta) / w))``, the exponents clipped
    to [-80, 80] as in the node group (float32). ``horizon``: the elevation of the relief's horizon
    along the mirror's azimuth, radians. Arrays broadcast; in [0, 1]."""
    theta = np.asarray(theta, np.float64)
    k = LOGISTIC_K / max(float(width), 1e-6)
    top = 1.0 + np.exp(np.clip(-k * theta, -80.0, 80.0))
    bottom = 1.0 + np.exp(np.clip(k * (np.maximum(np.asarray(horizon, np.float64), 0.0) - theta), -80.0, 80.0))
    return np.clip(top / bottom, 0.0, 1.0)
