# SPDX-License-Identifier: GPL-3.0-or-later
"""Light bounced between the faces of a height field: a gather over its horizons.

A marched surface is one flat polygon to the renderer: nothing on it can
light anything else on it. The displaced relief it imitates lights itself:
the sun on one brick's flank lights the mortar beside it. This module bakes
that light, per texel, from the same slices as the ambient occlusion of
core/ao.py.

In a slice toward azimuth ``phi`` the rays below the horizon hit the relief.
Walking outward over the horizon samples ``r_1 < r_2 < ...`` with the running
maximum ``m_k`` of the elevation tangents, the rays between ``atan(m_{k-1})``
and ``atan(m_k)`` are the ones the sample ``k`` stops first (a ray at
elevation ``e`` meets the relief at the first sample whose tangent exceeds
``tan e``). Their cosine-weighted share of the hemisphere around the normal
is ``G(h(m_{k-1})) - G(h(m_k))``, with ``h = pi/2 - atan(m)`` the angle from
the zenith and ``G`` the one-sided slice integral of core/ao.py
(``G(h) = |n_p| / 4 (-cos(2h - g) + cos g + 2 h sin g)``, ``h`` clipped to
the normal's hemisphere). What they bring is the radiance the relief leaves
where they meet it, ``y_k``:

    B(x) = 2 / D * sum over the D directions, sum over k of dG_k * L_out(y_k)

Where the relief rises more than 45 degrees between sample ``k - 1`` and
``k``, ``y_k`` is where the band's middle ray by weight (:func:`median_tangent`)
crosses the triangles between them (:func:`crossing`); elsewhere it is the
sample itself. Beside a wall many texels high the sample past the crossing is
often on the wall's sunlit top while the rays meet its face, and a sample
beyond the first few stands for a window's maximum anywhere in its window:
reading there brought a floor before a wall 40 texels high 0.07 of the
top's light it cannot see.

in the units of core/sunlight.light_weight (irradiance over pi, where the
sun's direct term is ``E cos / pi``). A Lambertian relief of albedo ``rho``
leaves

    L_out(y) = rho(y) * (E max(0, n(y) . l) S(y) / pi + W A(y) + B(y))

with ``S`` the visible fraction of the sun disc (core/sunlight.sun_shadow
from the texel centre), ``A`` the ambient occlusion (core/ao.py) and ``B``
the bounce itself: :func:`bounce_light` gathers ``bounces`` times, each pass
lit by the one before (the first by the direct light alone). ``B`` is linear
in the sun's strength ``E`` and the world's radiance ``W``, so it comes in
two parts, per unit of each: a material scales them by the live strength and
radiance; only the sun's *direction* is baked in.

This is the one-sided version of the screen-space directional occlusion of
Ritschel et al. 2009 ("Approximating dynamic global illumination in image
space"), exact in a height field up to the sampling of the slices, because
there nothing below the horizon escapes.
"""

import math

import numpy as np

from .ao import (DEFAULT_RADIUS_TEXELS, _shifted, ambient_occlusion, bilinear_view, check_options, relief_normals,
                 slice_setup)
from .errors import BumpKitError
from .height_grid import cell_planes, on_first
from .heightmap import finite_height
from .parallel import in_blocks
from .sunlight import DEFAULT_SUN_ANGLE, sun_shadow
from .texture import sample_bilinear, texel_centres_uv

_BLOCK_TEXELS = 1 << 14


def _read(padded, margin, rows, w, dy, dx):
    """``padded`` (rows, columns, channels) read bilinearly at (row + dy, col + dx) for the rows ``rows``."""
    iy, ix = math.floor(dy), math.floor(dx)
    return bilinear_view(padded, margin + iy + rows[0], margin + ix, rows[1] - rows[0], w, dx - ix, dy - iy)


def _bilinear_at(padded, y, x):
    """``padded`` ``(rows, columns, C)`` read bilinearly at the points ``(y, x)`` (arrays, padded indices)."""
    iy = np.floor(y).astype(np.intp)
    ix = np.floor(x).astype(np.intp)
    fy = (y - iy)[:, None].astype(np.float32)
    fx = (x - ix)[:, None].astype(np.float32)
    top = padded[iy, ix] * (1.0 - fx) + padded[iy, ix + 1] * fx
    return top * (1.0 - fy) + (padded[iy + 1, ix] * (1.0 - fx) + padded[iy + 1, ix + 1] * fx) * fy


def relief_at(m0, flips, y, x):
    """The triangle relief ``m0`` (padded heights, the level 0 of core/ao.window_maxima; cells as
    core/height_grid.cell_planes splits them, on the other diagonal where ``flips``, padded as ``m0``,
    says so; None: none) at the points ``(y, x)`` (arrays of padded indices)."""
    iy = np.floor(y).astype(np.intp)
    ix = np.floor(x).astype(np.intp)
    fy, fx = (y - iy).astype(np.float32), (x - ix).astype(np.float32)
    flip = np.zeros(iy.shape, bool) if flips is None else flips[iy, ix]
    (a1, p1, q1), (a2, p2, q2) = cell_planes(m0[iy, ix], m0[iy, ix + 1], m0[iy + 1, ix], m0[iy + 1, ix + 1], flip)
    return np.where(on_first(fx, fy, flip), a1 + fx * p1 + fy * q1, a2 + fx * p2 + fy * q2)


def median_tangent(low, high, nd, nz, floor, narrow=False, halvings=4):
    """The elevation tangent that halves the cosine-weighted share of the rays between the tangents
    ``low`` and ``high`` of a slice (:func:`_side_integral`, arrays): the band's middle ray by weight,
    whose crossing stands for the band's. ``narrow``: the band lies between two exact samples half a
    texel apart, where the middle tangent stands for it as well."""
    lo = np.maximum(low, floor)
    hi = np.maximum(high, lo)
    if narrow:
        return 0.5 * (lo + hi)
    goal = 0.5 * (_side_integral(lo, nd, nz, floor) + _side_integral(hi, nd, nz, floor))
    a, b = lo, hi
    for _ in range(halvings):
        mid = 0.5 * (a + b)
        past = _side_integral(mid, nd, nz, floor) < goal  # G falls as the tangent rises
        b = np.where(past, mid, b)
        a = np.where(past, a, mid)
    return 0.5 * (a + b)


def read_at_crossing(share, slope, last, r, r_last):
    """Which bands a horizon sample stops are read where their middle ray (:func:`median_tangent`)
    crosses the relief (:func:`crossing`), not at the sample: None for the first sample (all at the
    sample); else the bands where the relief (or a window's maximum) rises more from the last sample
    to this one than the step between them (steeper than 45 degrees), where the sample may lie on a
    wall's top while the rays meet its face. On gentler relief the sample's own read is as good."""
    if last is None:
        return None
    return (share > 0.0) & (slope * np.float32(r) - last * np.float32(r_last) > np.float32(r - r_last))


#: The search for a ray's crossing between two horizon samples: even steps of at most half a
#: texel (at most :data:`CROSSING_POINTS`), then :data:`CROSSING_HALVINGS` halvings of the step.
CROSSING_STEP = 0.5
CROSSING_POINTS = 8
CROSSING_HALVINGS = 2


def crossing(m0, flips, y0, x0, z0, tangent, cy, cx, r_from, r_to):
    """Where along a slice (unit step ``(cy, cx)`` from the padded points ``(y0, x0)`` at height
    ``z0``) a ray of elevation tangent ``tangent`` (arrays, one per point), above the relief at
    ``r_from``, first passes under it before ``r_to`` (numbers): even steps on the triangles
    (:func:`relief_at`), then halvings of the step where it went under; ``r_to`` where it stays
    above (a window's maximum stopped it, not the relief in reach)."""
    count = int(min(CROSSING_POINTS, max(1, math.ceil((r_to - r_from) / CROSSING_STEP))))
    k = np.arange(1, count + 1, dtype=np.float32)[:, None] / np.float32(count)
    r = np.float32(r_from) + k * np.float32(r_to - r_from) + np.zeros((1, tangent.shape[0]), np.float32)
    under = relief_at(m0, flips, y0 + r * cy, x0 + r * cx) > z0 + r * tangent
    found = under.any(axis=0)
    first = np.argmax(under, axis=0)
    cols = np.arange(r.shape[1])
    hi = np.where(found, r[first, cols], np.float32(r_to))
    lo = np.where(first > 0, r[np.maximum(first - 1, 0), cols], np.float32(r_from))
    for _ in range(CROSSING_HALVINGS):
        mid = 0.5 * (lo + hi)
        below = relief_at(m0, flips, y0 + mid * cy, x0 + mid * cx) > z0 + mid * tangent
        hi = np.where(found & below, mid, hi)
        lo = np.where(found & ~below, mid, lo)
    return np.where(found, 0.5 * (lo + hi), np.float32(r_to))


def band_crossings(far, low, best, z0, nd, nz, floor, m0, flips, base, offset, direction, r_last, r, level):
    """``(sel, y, x)`` for the bands ``far`` (:func:`read_at_crossing`) one horizon sample stops:
    their points' indices and the padded positions where each band's middle ray
    (:func:`median_tangent`) meets the relief between the last sample ``r_last`` and this one ``r``
    (a window's maximum, ``level`` > 0, reaches its window further on; :func:`crossing`). ``base``
    the padded (row, column) of point (0, 0), ``offset`` the points' own (row, column) offset in
    their cell, ``direction`` the slice's unit step (rows, columns)."""
    sel = np.nonzero(far)
    middle = median_tangent(low[sel], best[sel], nd[sel], nz[sel], floor[sel],
                            narrow=level == 0 and r - r_last <= CROSSING_STEP)
    y0 = (base[0] + sel[0] + offset[0]).astype(np.float32)
    x0 = (base[1] + sel[1] + offset[1]).astype(np.float32)
    cy, cx = np.float32(direction[0]), np.float32(direction[1])
    at = crossing(m0, flips, y0, x0, z0[sel], middle, cy, cx, r_last, r + ((1 << level) if level else 0.0))
    return sel, y0 + at * cy, x0 + at * cx


def _side_integral(m, nd, nz, floor):
    """One side of a slice, visible from the zenith down to the elevation tangent ``m``: core/ao.py's
    ``G(h)`` with ``h = pi/2 - atan(m)``, written in the normal's components in the slice (``nd``
    along it, ``nz`` up; ``g = atan2(nd, nz)``) so that one arctangent is left. ``floor`` =
    ``-nd / nz``: below it the rays leave the normal's hemisphere (``h`` clipped to ``g + pi/2``)."""
    m = np.maximum(m, floor)
    a = np.arctan(m)
    inv = np.float32(1.0) / (np.float32(1.0) + m * m)
    cos2a = (np.float32(1.0) - m * m) * inv
    sin2a = np.float32(2.0) * m * inv
    return np.float32(0.25) * ((cos2a + np.float32(1.0)) * nz - sin2a * nd + (np.float32(math.pi) - 2.0 * a) * nd)


def gather(z, radiance, texel_radius, directions=8, wrap="repeat", setup=None, at_crossing=True):
    """``(H, W, C)``: the radiance ``(H, W, C)`` of the relief ``z`` (texel units) gathered at every
    texel over the rays its horizons stop (see the module docstring). ``setup``: core/ao.slice_setup
    of the same relief and radius, when several gathers share it. ``at_crossing`` False: each band
    brings the radiance at the sample that stops it (the former read, for comparison)."""
    z = np.asarray(z, np.float32)
    radiance = np.asarray(radiance, np.float32)
    dist, levels, margin, maxima, normals = setup or slice_setup(z, texel_radius, wrap)
    light = np.pad(radiance, ((margin, margin), (margin, margin), (0, 0)), mode="wrap" if wrap == "repeat" else "edge")
    out = np.zeros(radiance.shape, np.float32)
    step = max(1, _BLOCK_TEXELS // z.shape[1])
    caps = [np.float32(math.sqrt(max(texel_radius * texel_radius - r * r, 0.0)) / r) for r in dist]

    def block(r0):
        rows = (r0, min(z.shape[0], r0 + step))
        h, w = rows[1] - rows[0], z.shape[1]
        z0 = maxima[0][margin + rows[0]:margin + rows[1], margin:margin + w]
        nx, ny, nz = (a[margin + rows[0]:margin + rows[1], margin:margin + w] for a in normals)
        acc = np.zeros((h, w, radiance.shape[2]), np.float32)
        for d in range(int(directions)):
            phi = 2.0 * math.pi * (d + 0.5) / directions
            cy, cx = math.sin(phi), math.cos(phi)
            nd = nx * np.float32(cx) + ny * np.float32(cy)
            floor = -nd / nz
            best = np.full((h, w), -np.inf, np.float32)
            before = _side_integral(best, nd, nz, floor)
            last, r_last = None, 0.0
            for r, level, cap in zip(dist, levels, caps):
                slope = _shifted(maxima, level, rows, w, margin, r * cy, r * cx)
                slope -= z0
                slope *= np.float32(1.0 / r)
                np.minimum(slope, cap, out=slope)
                low = best
                best = np.maximum(best, slope)
                after = _side_integral(best, nd, nz, floor)
                share = np.maximum(before - after, 0.0)
                far = read_at_crossing(share, slope, last if at_crossing else None, r, r_last)
                near = share if far is None else np.where(far, np.float32(0.0), share)
                if near.any():
                    acc += near[..., None] * _read(light, margin, rows, w, r * cy, r * cx)
                if far is not None and far.any():
                    sel, y, x = band_crossings(far, low, best, z0, nd, nz, floor, maxima[0], None,
                                               (margin + rows[0], margin), (0, 0), (cy, cx), r_last, r, level)
                    acc[sel] += share[sel][:, None] * _bilinear_at(light, y, x)
                before, last, r_last = after, slope, r
        out[rows[0]:rows[1]] = acc * np.float32(2.0 / directions)

    in_blocks(block, range(0, z.shape[0], step))
    return out


def _box(a, k, axis, wrap):
    """Mean over ``k`` neighbours along ``axis`` (centred; repeat or clamp at the edges)."""
    if k <= 1:
        return a
    lo, hi = k // 2, k - 1 - k // 2
    pad = [(0, 0)] * a.ndim
    pad[axis] = (lo + 1, hi)
    c = np.cumsum(np.pad(a, pad, mode="wrap" if wrap == "repeat" else "edge"), axis=axis, dtype=np.float64)
    n = a.shape[axis]
    upper = np.take(c, np.arange(k, k + n), axis=axis)
    lower = np.take(c, np.arange(0, n), axis=axis)
    return ((upper - lower) / k).astype(np.float32)


def coarse(height, max_size, max_factor=None, wrap="repeat"):
    """``(height, factor)``: the map brought to ``max_size`` texels or under on its longer side,
    ``factor`` the coarse texel's size in texels (1: the map itself). Sides that halve evenly are
    averaged over blocks of a power of two; others are box filtered by the factor and resampled at
    the coarse texel centres. The relief's own light spreads over its radius (8 H), so a coarser
    grid keeps it while the gather's cost falls with the texel count. ``max_factor``: the largest
    factor allowed (keep the radius over a few coarse texels)."""
    h = np.asarray(height, np.float32)
    limit = float("inf") if max_factor is None else float(max_factor)
    factor = 1
    while (max(h.shape) / factor > max_size and all(n % (2 * factor) == 0 for n in h.shape)
           and 2 * factor <= limit):
        factor *= 2
    if factor > 1:
        rows, cols = h.shape
        h = h.reshape(rows // factor, factor, cols // factor, factor).mean(axis=(1, 3))
    rest = min(max(h.shape) / max_size, limit / factor)
    if rest <= 1.0:
        return h, factor
    # Sides that do not halve: a box of the remaining factor, then bilinear reads at the coarse centres.
    k = int(math.ceil(rest))
    rows, cols = (max(1, int(math.ceil(n / rest))) for n in h.shape)
    smooth = _box(_box(h, k, 0, wrap), k, 1, wrap)
    s, t = texel_centres_uv(cols, rows)
    out = sample_bilinear(smooth, s, t, wrap).astype(np.float32)
    return out, factor * 0.5 * (h.shape[0] / rows + h.shape[1] / cols)


def texel_light(light_ts, shape, texel_size):
    """The unit light vector along (columns, rows, height in texels) of the array from a texture-space
    ``light_ts`` (ds, dt in UV units, dz in object units; rows run down the image, against t)."""
    h, w = shape
    v = np.array([light_ts[0] * w * texel_size, -light_ts[1] * h * texel_size, light_ts[2]], np.float64)
    n = np.linalg.norm(v)
    if not math.isfinite(n) or n == 0.0:
        raise BumpKitError(f"light direction {tuple(light_ts)} is not a direction")
    return v / n


def direct_light(height, height_scale, texel_size, light_ts, sun_angle=DEFAULT_SUN_ANGLE, radius=None,
                 wrap="repeat", midlevel=1.0, shadow_steps=16, occlusion=None):
    """``(sun, world)`` ``(H, W)``: the direct light on the relief at the texel centres, per unit sun
    strength (``max(0, n . l) S / pi``) and per unit world radiance (the ambient occlusion, baked
    here with 16 directions unless ``occlusion`` gives it)."""
    height = finite_height(height)
    z = np.asarray(height, np.float32) * np.float32(height_scale / texel_size)
    nx, ny, nz = relief_normals(z, wrap)
    lx, ly, lz = texel_light(light_ts, height.shape, texel_size)
    cos_l = np.maximum(nx * np.float32(lx) + ny * np.float32(ly) + nz * np.float32(lz), 0.0)
    rows, cols = height.shape
    uv = np.stack(texel_centres_uv(cols, rows), axis=-1).reshape(-1, 2)
    light = np.broadcast_to(np.asarray(light_ts, np.float64), uv.shape[:1] + (3,))
    if lz <= 0.0:
        sun = np.zeros(height.shape, np.float32)
    else:
        seen = sun_shadow(height, height_scale, midlevel, uv, light, sun_angle, shadow_steps, wrap)
        sun = (cos_l * seen.reshape(height.shape) / math.pi).astype(np.float32)
    if occlusion is None:
        world = ambient_occlusion(height, height_scale, texel_size, radius, 16, wrap)
    else:
        world = np.asarray(occlusion, np.float32)
        if world.shape != height.shape:
            raise BumpKitError(f"occlusion {world.shape} does not match the height {height.shape}")
    return sun, world


def bounce_tail(previous, last, depth, gathers, gain=None):
    """``last`` with the bounces after the last of ``gathers`` gathers up to ``depth`` bounces added,
    taken geometric per texel and channel: each further bounce brings ``q`` times the one before,
    ``q = (last - previous) / (previous - the gather before it)`` as the last two gathers show
    (``previous`` the gather before ``last``: with two gathers the first bounce), clipped to [0, 0.9]
    and to ``gain`` where given: the albedo times the share of the sky the relief hides, what a
    bounce keeps of light that reaches a texel evenly (under a grazing sun the first bounce, off the
    lit faces alone, grows faster than the later ones). Cycles' paths carry light through up to four
    diffuse bounces by default; the relief's light from the third and fourth is about 4 % of its own
    on white noise rising ten cells per unit height, which two gathers leave out (tests/core/
    test_facets.py). ``depth`` None or at most ``gathers``: ``last``."""
    if depth is None or depth <= gathers:
        return last
    if gathers != 2:
        raise BumpKitError(f"the bounce tail extrapolates two gathers (got {gathers})")
    step = last - previous
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.clip(np.where(previous > 0.0, step / previous, 0.0), 0.0, 0.9)
    if gain is not None:
        q = np.minimum(q, gain)
    tail = np.zeros_like(last)
    term = step
    for _ in range(int(depth) - int(gathers)):
        term = term * q
        tail += term
    return (last + tail).astype(np.float32)


def bounce_light(height, height_scale, texel_size, albedo, light_ts, sun_angle=DEFAULT_SUN_ANGLE, radius=None,
                 directions=8, wrap="repeat", midlevel=1.0, bounces=2, shadow_steps=16, occlusion=None, depth=None,
                 at_crossing=True):
    """``(sun, world)``, each ``(H, W, 3)`` float32: the light bounced off the relief onto each texel,
    per unit sun strength and per unit world radiance, in the units of core/sunlight.light_weight.

    Parameters
    ----------
    height : (H, W) in [0, 1], file row order; height_scale : H, object units.
    texel_size : object units one texel spans.
    albedo : (H, W, 3) linear RGB on the height's texels (or (3,) for one colour).
    light_ts : (3,) toward the sun in texture space (ds, dt, dz), as core/raymarch.view_to_texture gives.
    sun_angle : the sun's angular diameter (radians).
    radius : how far the relief lights itself (object units; default 16 texels), the AO radius.
    directions : azimuths of the gather (the relief's own light is smooth: 8 score as 16).
    bounces : gathers, each lit by the one before (at least 1).
    occlusion : the relief's ambient occlusion (core/ao.py, the same radius) if baked already.
    depth : the bounces to stand for (None: ``bounces``); more than ``bounces`` (2) adds the rest
        as :func:`bounce_tail` extrapolates them.
    at_crossing : as :func:`gather`.
    """
    radius = None if radius is None else float(radius)
    check_options(height_scale, texel_size, radius, directions, wrap)
    if int(bounces) != bounces or bounces < 1:
        raise BumpKitError(f"bounces must be a whole number of at least 1 (got {bounces})")
    height = finite_height(height)
    albedo = np.broadcast_to(np.asarray(albedo, np.float32), height.shape + (3,))
    if not np.all(np.isfinite(albedo)):
        raise BumpKitError("albedo has non-finite values")
    r_tex = DEFAULT_RADIUS_TEXELS if radius is None else radius / float(texel_size)
    if r_tex < 1.0:
        raise BumpKitError(f"radius {radius} is under one texel ({texel_size}); nothing can bounce")
    sun, world = direct_light(height, height_scale, texel_size, light_ts, sun_angle, radius, wrap, midlevel,
                              shadow_steps, occlusion)
    z = np.asarray(height, np.float32) * np.float32(height_scale / texel_size)
    direct = np.concatenate([albedo * sun[..., None], albedo * world[..., None]], axis=-1)
    radiance = direct
    setup = slice_setup(z, r_tex, wrap)
    got = previous = None
    for _ in range(int(bounces)):
        previous, got = got, gather(z, radiance, r_tex, directions, wrap, setup, at_crossing)
        radiance = direct + np.concatenate([albedo, albedo], axis=-1) * got
    if depth is not None:
        gain = albedo * (1.0 - world[..., None])
        got = bounce_tail(previous, got, depth, int(bounces), np.concatenate([gain, gain], axis=-1))
    return np.ascontiguousarray(got[..., :3]), np.ascontiguousarray(got[..., 3:])
