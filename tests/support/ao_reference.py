# SPDX-License-Identifier: GPL-3.0-or-later
"""Brute-force ambient occlusion of a height field, the reference of core/ao.

Rays are drawn on a fixed stratified grid of the cosine-weighted hemisphere
around each texel's normal (central differences, or the normals given) and
marched in small steps through the relief (bilinear, or with a footprint the
Displace grid's triangles from each footprint point); a ray is blocked when
it passes under the relief closer than the radius. Slow (vectorised over
texels only): for small maps.
"""

import math

import numpy as np


def _cell(z, y, x, wrap):
    """The four corner heights of the cell holding (y, x) (rows, columns) and the offsets in it."""
    h, w = z.shape
    y0 = np.floor(y).astype(np.int64)
    x0 = np.floor(x).astype(np.int64)
    if wrap == "repeat":
        ya, yb, xa, xb = y0 % h, (y0 + 1) % h, x0 % w, (x0 + 1) % w
    else:
        ya, yb = np.clip(y0, 0, h - 1), np.clip(y0 + 1, 0, h - 1)
        xa, xb = np.clip(x0, 0, w - 1), np.clip(x0 + 1, 0, w - 1)
    return z[ya, xa], z[ya, xb], z[yb, xa], z[yb, xb], y - y0, x - x0


def _bilinear(z, y, x, wrap):
    g00, g10, g01, g11, fy, fx = _cell(z, y, x, wrap)
    top = g00 * (1 - fx) + g10 * fx
    bot = g01 * (1 - fx) + g11 * fx
    return top * (1 - fy) + bot * fy


def _triangles(z, y, x, wrap, split=False):
    """The relief of the Displace grid: each cell split from (row + 1, col) to
    (row, col + 1), linear on each triangle (as core/exact.py states it); with
    ``split``, cells whose two triangles face more than 90 degrees apart split
    on the other diagonal, as Blender splits the displaced quads."""
    g00, g10, g01, g11, fy, fx = _cell(z, y, x, wrap)
    low = g00 + fx * (g10 - g00) + fy * (g01 - g00)
    high = g11 + (1 - fx) * (g01 - g11) + (1 - fy) * (g10 - g11)
    out = np.where(fx + fy <= 1.0, low, high)
    if split:
        heights = {(0, 0): g00, (0, 1): g10, (1, 0): g01, (1, 1): g11}
        flip = folds(g00, g10, g01, g11)
        first = _plane(heights, CORNERS[True, 0], fy, fx)
        second = _plane(heights, CORNERS[True, 1], fy, fx)
        out = np.where(flip, np.where(fx <= fy, first, second), out)
    return out


#: The corners (row, column offsets in the cell) of each triangle: ``CORNERS[flipped, triangle]``.
CORNERS = {(False, 0): ((0, 0), (0, 1), (1, 0)), (False, 1): ((1, 1), (1, 0), (0, 1)),
           (True, 0): ((0, 0), (1, 0), (1, 1)), (True, 1): ((0, 0), (0, 1), (1, 1))}


def folds(g00, g10, g01, g11):
    """True where the cell's two triangles on the UV diagonal face more than 90 degrees apart (their
    face normals' dot product, from cross products of their edges, is negative); heights in cell units."""
    one = np.ones_like(g00)
    zero = np.zeros_like(g00)
    e1 = np.stack([one, zero, g10 - g00], -1)    # (0, 0) -> (0, 1): along x
    e2 = np.stack([zero, one, g01 - g00], -1)    # (0, 0) -> (1, 0): along y
    f1 = np.stack([-one, zero, g01 - g11], -1)   # (1, 1) -> (1, 0)
    f2 = np.stack([zero, -one, g10 - g11], -1)   # (1, 1) -> (0, 1)
    return np.einsum("...c,...c->...", np.cross(e1, e2), np.cross(f1, f2)) < 0.0


def _plane(heights, corners, fy, fx):
    """The plane through a triangle's three corners (``heights`` per corner) at (fy, fx): barycentric
    weights by Cramer's rule, extrapolated outside the triangle."""
    (ay, ax), (by, bx), (cy, cx) = corners
    det = (by - ay) * (cx - ax) - (bx - ax) * (cy - ay)
    wb = ((fy - ay) * (cx - ax) - (fx - ax) * (cy - ay)) / det
    wc = ((by - ay) * (fx - ax) - (bx - ax) * (fy - ay)) / det
    return (1 - wb - wc) * heights[corners[0]] + wb * heights[corners[1]] + wc * heights[corners[2]]


def normal_frames(n):
    """``(n, t, b)``: the unit normals and an orthonormal frame around each."""
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    a = np.where(np.abs(n[..., :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    t = np.cross(n, a)
    t /= np.linalg.norm(t, axis=-1, keepdims=True)
    return n, t, np.cross(n, t)


def cosine_rays(n, t, b, rings, sectors):
    """The ``rings x sectors`` directions of a fixed stratified cosine-weighted hemisphere about the
    unit normals ``n`` (frames ``t``, ``b``): ``sin(theta)^2`` uniform in [0, 1)."""
    for i in range(rings):
        s = math.sqrt((i + 0.5) / rings)
        c = math.sqrt(1.0 - s * s)
        for j in range(sectors):
            ph = 2 * math.pi * (j + 0.5 * (i % 2)) / sectors
            yield t * (s * math.cos(ph)) + b * (s * math.sin(ph)) + n * c


def brute_force_ao(height, height_scale, texel_size, radius, wrap="repeat", rings=12, sectors=48, step=0.25,
                   normals=None, footprint=None):
    """AO ``(H, W)`` float64 by marching ``rings x sectors`` cosine-distributed rays per texel.

    ``normals``: ``(n_x, n_y, n_z)`` arrays to weight by (default: central differences).
    ``footprint``: (row, column) offsets in texels; then each texel is the mean
    over rays from those points on the triangle relief (:func:`_triangles`),
    weighted about the normals mixed bilinearly there; default: from the texel
    centre over the bilinear relief.
    """
    if footprint is not None:
        if normals is None:
            raise ValueError("a footprint needs the vertex normals")
        out = np.zeros(np.shape(height))
        for oy, ox in footprint:
            out += _march(height, height_scale, texel_size, radius, wrap, rings, sectors, step, normals, (oy, ox))
        return out / len(footprint)
    return _march(height, height_scale, texel_size, radius, wrap, rings, sectors, step, normals, None)


def _march(height, height_scale, texel_size, radius, wrap, rings, sectors, step, normals, origin):
    z = np.asarray(height, np.float64) * height_scale / texel_size
    r_tex = radius / texel_size
    rows, cols = np.mgrid[0:z.shape[0], 0:z.shape[1]].astype(np.float64)
    relief = _bilinear
    if origin is not None:
        rows += origin[0]
        cols += origin[1]
        relief = _triangles
        normals = [_bilinear(np.asarray(c, np.float64), rows, cols, wrap) for c in normals]
    z0 = relief(z, rows, cols, wrap) if origin is not None else z
    if normals is None:
        mode = "wrap" if wrap == "repeat" else "edge"
        p = np.pad(z, 1, mode=mode)
        gx = 0.5 * (p[1:-1, 2:] - p[1:-1, :-2])
        gy = 0.5 * (p[2:, 1:-1] - p[:-2, 1:-1])
        n = np.stack([-gx, -gy, np.ones_like(z)], axis=-1)
    else:
        n = np.stack([np.asarray(c, np.float64) for c in normals], axis=-1)
    n, t, b = normal_frames(n)
    visible = np.zeros(z.shape)
    for d in cosine_rays(n, t, b, rings, sectors):
        blocked = np.zeros(z.shape, bool)
        dist = step
        while dist <= r_tex:
            px = cols + d[..., 0] * dist
            py = rows + d[..., 1] * dist
            pz = z0 + d[..., 2] * dist
            blocked |= relief(z, py, px, wrap) > pz + 1e-9
            dist += step
        visible += ~blocked
    return visible / (rings * sectors)



#: Points of a triangle for :func:`brute_force_facets` (barycentric, a grid of six; not the
#: quadrature of core/facets.py).
FACET_BARYCENTRIC = ((4, 1, 1), (1, 4, 1), (1, 1, 4), (2.5, 2.5, 1), (2.5, 1, 2.5), (1, 2.5, 2.5))


def _triangle_of(values, y, x, wrap, z):
    """Per-triangle ``values`` ``(2, rows, cols, C)`` at (y, x): the triangle of the relief ``z``
    (cell units, split as Blender splits it) that holds the point."""
    n_rows, n_cols = values.shape[1:3]
    y0 = np.floor(y).astype(np.int64)
    x0 = np.floor(x).astype(np.int64)
    g00, g10, g01, g11, fy, fx = _cell(z, y, x, wrap)
    tri = np.where(folds(g00, g10, g01, g11), fx > fy, fy + fx > 1.0).astype(np.int64)
    if wrap == "repeat":
        y0, x0 = y0 % n_rows, x0 % n_cols
    else:
        y0, x0 = np.clip(y0, 0, n_rows - 1), np.clip(x0, 0, n_cols - 1)
    return values[tri, y0, x0]


def brute_force_facets(vertices, height_scale, cell_size, radius, wrap="repeat", radiance=None, rings=10,
                       sectors=40, step=0.2):
    """Each cell's first and second triangle of the Displace grid (``vertices``: its heights; cells
    split as Blender splits the displaced quads, :func:`folds`, :data:`CORNERS`; on the UV diagonal
    the first holds g00, g10, g01; cells indexed by their vertex g00, repeat wrap), by marching
    cosine-distributed rays about the triangle's face normal from six points on it over the triangle
    relief: ``(rows, cols, 2)`` occlusion (the share of rays that leave within the radius), or with
    ``radiance`` ``(2, rows, cols, C)`` (constant per triangle) ``(2, rows, cols, C)``: the mean
    radiance the rays bring from the triangle they first pass under."""
    z = np.asarray(vertices, np.float64) * height_scale / cell_size
    r_tex = radius / cell_size
    rows, cols = np.mgrid[0:z.shape[0], 0:z.shape[1]].astype(np.float64)
    g00, g10, g01, g11, _, _ = _cell(z, rows, cols, wrap)
    flip = folds(g00, g10, g01, g11)
    heights = {(0, 0): g00, (0, 1): g10, (1, 0): g01, (1, 1): g11}
    if radiance is None:
        out = np.zeros(z.shape + (2,))
    else:
        radiance = np.asarray(radiance, np.float64)
        out = np.zeros(radiance.shape)
    count = rings * sectors * len(FACET_BARYCENTRIC)
    for tri in (0, 1):
        plain, other = CORNERS[False, tri], CORNERS[True, tri]
        slopes = []
        for dy, dx in ((0, 1), (1, 0)):
            slopes.append(np.where(flip, _plane(heights, other, dy, dx) - _plane(heights, other, 0, 0),
                                   _plane(heights, plain, dy, dx) - _plane(heights, plain, 0, 0)))
        n, t, b = normal_frames(np.stack([-slopes[0], -slopes[1], np.ones_like(z)], axis=-1))
        for weights in FACET_BARYCENTRIC:
            w = np.asarray(weights, np.float64) / sum(weights)
            py0 = rows + np.where(flip, sum(wk * c[0] for wk, c in zip(w, other)),
                                  sum(wk * c[0] for wk, c in zip(w, plain)))
            px0 = cols + np.where(flip, sum(wk * c[1] for wk, c in zip(w, other)),
                                  sum(wk * c[1] for wk, c in zip(w, plain)))
            z0 = _triangles(z, py0, px0, wrap, split=True)
            for d in cosine_rays(n, t, b, rings, sectors):
                hit = np.zeros(z.shape, bool)
                got = None if radiance is None else np.zeros(radiance.shape[1:])
                dist = step
                while dist <= r_tex:
                    py, px = py0 + d[..., 1] * dist, px0 + d[..., 0] * dist
                    new = ~hit & (_triangles(z, py, px, wrap, split=True) > z0 + d[..., 2] * dist + 1e-9)
                    if got is not None and np.any(new):
                        got[new] = _triangle_of(radiance, py[new], px[new], wrap, z)
                    hit |= new
                    dist += step
                if radiance is None:
                    out[..., tri] += ~hit
                else:
                    out[tri] += got
    return out / count
