# SPDX-License-Identifier: GPL-3.0-or-later
"""Occlusion and bounced light per triangle of the Displace grid: the light EXACT's hit triangles see.

EXACT hits the triangles of the Displace modifier's surface (core/exact.py:
vertices on the texel corners, each cell split on Blender's UV diagonal) and
shades with the hit triangle's face normal, as the flat-shaded Displace plane
does. The world's light on that triangle is the cosine-weighted part of the
sky about its *face* normal that the relief leaves open, from a point on the
triangle:

    A_f = (1 / pi) * integral over the hemisphere of V(p, w) max(0, n_f . w) dw,

averaged over the triangle. core/ao.py bakes the same integral per texel
about the smooth normal of the grid through the texel centres, which is what
POM and relief shade on. Where the relief rises several texels per texel the
two differ most: beside a one-texel wall the smooth normal leans away from
the wall, each floor triangle faces straight up, and each side of the wall
faces the floor across it.

Per cell there are two values, one per triangle (``first`` and ``second`` of
core/exact.cell_planes: on the UV diagonal ``fx + fy <= 1``, holding vertices
``g00, g10, g01``, and the other; on the other diagonal ``fx <= fy`` and
``fx >= fy``), laid out as core/exact.gather_cells lays out the cells, so a
node group reads both with one Closest read of the cell it hit and keeps the
one of its triangle.

Each triangle's value is a quadrature over its area: the three points at
barycentric ``(2/3, 1/6, 1/6)`` and its permutations (exact for quadratics
on a triangle; Strang and Fix 1973), the slices of the horizon integral
(core/ao.py, after Jimenez et al. 2016) dealt among them in turn, so that the
cost is one point's per triangle. The horizons are read on the same
triangles (core/ao.py's level 0) with the same window maxima and radius.

The bounce (:func:`facet_bounce`) is core/bounce.py's gather on the same
triangles: each sends the light it gets with its own face normal, sun-disc
shadow and occlusion, and gathers about its own face normal.

Every cell is split as Blender splits the displaced quad (core/exact.Grid.flips:
the UV diagonal, or the other one where the quad folds), as EXACT's march. In
the relief's cell units ``z = g H / cell`` a cell flips where
``1 + (z10 - z00)(z11 - z01) + (z01 - z00)(z11 - z10) < 0``. Where any cell
flips, the per-point passes run twice (the points of either split) and each
cell keeps its own.
"""

import math

import numpy as np

from .ao import DEFAULT_RADIUS_TEXELS, _horizon, _shifted, _slice_integral, check_options, window_maxima
from .ao import sample_distances as ao_distances
from .bounce import _side_integral, band_crossings, bounce_tail, read_at_crossing, texel_light
from .errors import BumpKitError
from .height_grid import blender_split, cell_planes, folded, on_first
from .heightmap import finite_height
from .parallel import in_blocks
from .sunlight import DEFAULT_SUN_ANGLE, sun_shadow
from .texture import sample_bilinear

_BLOCK_TEXELS = 1 << 15
_DENSE = 6        # every half cell up to this distance, then 30 % apart as core/ao.py
#: The occlusion's horizons are exact up to this many cells (:func:`crossing_distances`): on 24^2
#: thin walls rising 4.6 cells (10 cells per unit height), against rays from each triangle, the mean
#: bias went from +0.0127 (half cells to 6) to +0.0046 with the crossings to 6 cells and -0.0025 to
#: 10; to 16 no better.
EXACT_REACH = 10.0
#: Quadrature points (row, column offsets from the cell's vertex ``g00``) per triangle.
UPPER_POINTS = ((1.0 / 6.0, 1.0 / 6.0), (1.0 / 6.0, 2.0 / 3.0), (2.0 / 3.0, 1.0 / 6.0))
LOWER_POINTS = tuple((1.0 - y, 1.0 - x) for y, x in UPPER_POINTS)
#: The same on the other diagonal: first ``fx <= fy`` (g00, g01, g11), second ``fx >= fy`` (g00, g10, g11).
FLIPPED_FIRST_POINTS = ((1.0 / 3.0, 1.0 / 6.0), (5.0 / 6.0, 1.0 / 6.0), (5.0 / 6.0, 2.0 / 3.0))
FLIPPED_SECOND_POINTS = tuple((x, y) for y, x in FLIPPED_FIRST_POINTS)
#: Per split (UV diagonal, other diagonal), the points of the first and the second triangle.
POINTS = ((UPPER_POINTS, LOWER_POINTS), (FLIPPED_FIRST_POINTS, FLIPPED_SECOND_POINTS))


def sample_distances(radius_cells):
    """``(distances, levels)`` of the horizon samples (cells) and their maxima levels: core/ao.py's,
    with every half cell up to :data:`_DENSE` cells. On the Displace grid a one-texel wall is a
    plateau one cell wide, which whole-cell samples can pass on its slopes (measured on 24^2 walls
    and white noise against core/ao's distances, brute-force rays as the reference: the facets'
    mean bias +0.021 and +0.017 with whole cells, +0.015 and +0.006 with halves). The bounce
    gathers on these; the occlusion on :func:`occlusion_distances`."""
    return ao_distances(radius_cells, dense=_DENSE, spacing=0.5)


def occlusion_distances(radius_cells):
    """``(distances, levels)`` of the occlusion's horizons beyond :data:`EXACT_REACH` (core/ao.py's
    30 % apart), the radius last; up to the reach each slice samples :func:`crossing_distances`."""
    dist, levels = ao_distances(radius_cells, dense=EXACT_REACH, spacing=0.5)
    far = [(r, level) for r, level in zip(dist, levels) if r > EXACT_REACH] or [(dist[-1], levels[-1])]
    return [r for r, _ in far], [level for _, level in far]


def crossing_distances(phi, origin, reach):
    """The distances (cells, ascending, in ``(0, reach]``) at which the line from ``origin`` (row,
    column offsets from a cell's vertex ``g00``) toward azimuth ``phi`` crosses a cell's edge or
    either diagonal, the same for every cell (the offsets are).

    Along a line the triangles are linear piece by piece, so the horizon's tangent
    ``(z - z0) / d`` (a ratio of two linear functions of ``d``, monotonic on each piece) is
    largest at one of these crossings: sampled there the horizon is exact up to ``reach``
    whichever diagonal each cell is split on, where half-cell samples pass the tops of one-cell
    ridges crossed at a slant."""
    oy, ox = origin
    c, s = math.cos(phi), math.sin(phi)
    found = set()
    for a0, da in ((ox, c), (oy, s), (ox + oy, c + s), (ox - oy, c - s)):
        if abs(da) < 1e-12:
            continue
        lo, hi = sorted((a0, a0 + reach * da))
        for n in range(math.ceil(lo), math.floor(hi) + 1):
            t = (n - a0) / da
            if 1e-6 < t <= reach:
                found.add(round(t, 9))
    return sorted(found)


def _exact_near(far, phi, origin):
    """The occlusion's horizon samples toward ``phi`` from ``origin``: :func:`crossing_distances` up to
    :data:`EXACT_REACH` (or the radius; level 0), then ``far`` (:func:`occlusion_distances`)."""
    dist, levels = far
    near = crossing_distances(phi, origin, min(EXACT_REACH, dist[-1]))
    rest = [(r, level) for r, level in zip(dist, levels) if not near or r > near[-1]]
    return near + [r for r, _ in rest], [0] * len(near) + [level for _, level in rest]


def cell_flips(p):
    """``(rows, columns)`` bool: the cells of the padded vertex heights ``p`` (cell units) that
    Blender splits on the other diagonal (core/exact.Grid.flips; the last row and column: False)."""
    flips = folded(p[:-1, :-1], p[:-1, 1:], p[1:, :-1], p[1:, 1:])
    return np.pad(flips, ((0, 1), (0, 1)), mode="constant")


def facet_normals(p, flips=None):
    """``((nx, ny, nz) first, (nx, ny, nz) second)`` of every cell of the padded vertex heights ``p``
    (cell units, ``(rows, columns)``; a cell's origin is its vertex ``g00``; the last row and
    column have no cell and come out flat), along columns, rows and height; cells split as
    ``flips`` says (:func:`cell_flips`; None: all on the UV diagonal)."""
    corners = p[:-1, :-1], p[:-1, 1:], p[1:, :-1], p[1:, 1:]
    flip = np.zeros(corners[0].shape, bool) if flips is None else flips[:-1, :-1]
    out = []
    for _, qx, qy in cell_planes(*corners, flip):
        inv = np.float32(1.0) / np.sqrt(np.float32(1.0) + qx * qx + qy * qy)
        out.append(tuple(np.pad(a, ((0, 1), (0, 1)), mode="edge") for a in (-qx * inv, -qy * inv, inv)))
    return tuple(out)


def _splits(flips, win):
    """``(split indices to run, the window's flipped cells or None)``: both splits where a cell of
    the window flips, else the UV diagonal alone."""
    inner = flips[win]
    return ((0, 1), inner) if inner.any() else ((0,), None)


def _keep(parts, inner):
    """Per cell the pass of its own split (``parts`` per split index, :func:`_splits`)."""
    if inner is None:
        return parts[0]
    mask = inner if parts[0].ndim == inner.ndim else inner[..., None]
    return np.where(mask, parts[1], parts[0])


def cell_heights(vertices, wrap):
    """The vertex heights whose cells are the gather layout's (core/exact.gather_cells): the grid
    itself for ``repeat``, one edge row and column put in front for ``clamp`` (cell ``-1``)."""
    v = np.asarray(vertices, np.float32)
    return v if wrap == "repeat" else np.pad(v, ((1, 0), (1, 0)), mode="edge")


def facet_occlusion(vertices, height_scale, cell_size, radius=None, directions=16, wrap="repeat", crossings=True):
    """``(rows', cols', 2)`` float32 in [0, 1]: the occlusion of each cell's upper and lower
    triangle (1 = open), in core/exact.gather_cells' layout.

    Parameters
    ----------
    vertices : the Displace grid's vertex heights ``g`` (core/exact.Grid.vertices), file row order.
    height_scale : H, object units of a height difference of 1.
    cell_size : object units one cell spans.
    radius : the occlusion's distance in object units (default 16 cells).
    directions : azimuths sampled (even; opposite pairs make one slice).
    wrap : "repeat" | "clamp" (the grid's).
    crossings : the horizons up to :data:`EXACT_REACH` sampled where the lines cross the cells
        (:func:`crossing_distances`); False: every half cell up to 6 cells (the former samples, for
        the benchmark and the tests).
    """
    radius = None if radius is None else float(radius)
    check_options(height_scale, cell_size, radius, directions, wrap)
    g = finite_height(np.asarray(vertices, np.float32))
    r_tex = DEFAULT_RADIUS_TEXELS if radius is None else radius / float(cell_size)
    if r_tex < 1.0:
        raise BumpKitError(f"radius {radius} is under one cell ({cell_size}); nothing can occlude")
    z = cell_heights(g, wrap) * np.float32(height_scale / cell_size)
    dist, levels, margin, maxima, normals, flips = _setup(z, r_tex, wrap)
    far = occlusion_distances(r_tex)

    def samples(phi, origin):
        return _exact_near(far, phi, origin) if crossings else (dist, levels)
    slices = int(directions) // 2
    out = np.zeros(z.shape + (2,), np.float32)
    step = max(1, _BLOCK_TEXELS // z.shape[1])

    def block(r0):
        rows = (r0, min(z.shape[0], r0 + step))
        w = z.shape[1]
        win = (slice(margin + rows[0], margin + rows[1]), slice(margin, margin + w))
        splits, inner = _splits(flips, win)
        for tri in (0, 1):
            nx, ny, nz = (a[win] for a in normals[tri])
            parts = {}
            for split in splits:
                points = POINTS[split][tri]
                acc = np.zeros((rows[1] - rows[0], w), np.float32)
                for k in range(slices):
                    oy, ox = points[k % len(points)]
                    z0 = _shifted(maxima, 0, rows, w, margin, oy, ox, flips)
                    phi = math.pi * (k + 0.5) / slices
                    up = _horizon(maxima, margin, z0, rows, phi, *samples(phi, (oy, ox)), r_tex, (oy, ox), flips)
                    down = _horizon(maxima, margin, z0, rows, phi + math.pi, *samples(phi + math.pi, (oy, ox)),
                                    r_tex, (oy, ox), flips)
                    h2 = np.float32(0.5 * math.pi) - np.arctan(up)
                    h1 = np.arctan(down) - np.float32(0.5 * math.pi)
                    nd = nx * np.float32(math.cos(phi)) + ny * np.float32(math.sin(phi))
                    acc += _slice_integral(h1, h2, np.arctan2(nd, nz), np.sqrt(nd * nd + nz * nz))
                parts[split] = acc
            out[rows[0]:rows[1], :, tri] = _keep(parts, inner) * np.float32(1.0 / slices)

    in_blocks(block, range(0, z.shape[0], step))
    return np.clip(out, 0.0, 1.0)


def _setup(z, r_cells, wrap):
    """``(distances, levels, margin, maxima, normals, flips)`` of the relief ``z`` (cell units): the
    horizon samples, the margin every read stays within, the padded window maxima, the padded face
    normals and the padded cells on the other diagonal."""
    dist, levels = sample_distances(r_cells)
    top = max(levels + occlusion_distances(r_cells)[1])  # the gather's levels and the occlusion's
    margin = int(math.ceil(r_cells)) + (1 << top) + 3
    maxima = window_maxima(z, top, margin, wrap)
    flips = cell_flips(maxima[0])
    return dist, levels, margin, maxima, facet_normals(maxima[0], flips), flips


def _triangle_view(padded, margin, rows, w, dy, dx, flips):
    """Per-triangle values ``padded`` ``(2, rows, columns, C)`` read at (row + dy, col + dx) of every
    cell of the rows ``rows``: the triangle that holds the offset (a view where every cell read
    takes the same, else the pick per cell by its split, ``flips`` padded as ``padded``)."""
    iy, ix = math.floor(dy), math.floor(dx)
    fy, fx = dy - iy, dx - ix
    tri = 0 if fx + fy <= 1.0 else 1
    other = 0 if fx <= fy else 1
    r0, c0 = margin + iy + rows[0], margin + ix
    view = padded[tri, r0:r0 + rows[1] - rows[0], c0:c0 + w]
    if other == tri:
        return view
    flipped = flips[r0:r0 + rows[1] - rows[0], c0:c0 + w]
    if not flipped.any():
        return view
    return np.where(flipped[..., None], padded[other, r0:r0 + rows[1] - rows[0], c0:c0 + w], view)


def _triangle_at(padded, flips, y, x):
    """Per-triangle values ``padded`` ``(2, rows, columns, C)`` at the points ``(y, x)`` (arrays of
    padded indices): the triangle of the cell that holds each point, split as ``flips`` says."""
    iy = np.floor(y).astype(np.intp)
    ix = np.floor(x).astype(np.intp)
    tri = (~on_first(x - ix, y - iy, flips[iy, ix])).astype(np.intp)
    return padded[tri, iy, ix]


def facet_gather(setup, radiance, r_cells, directions, wrap, at_crossing=True):
    """``(2, rows', cols', C)``: the radiance ``(2, rows', cols', C)`` that the relief's triangles send
    (constant per triangle) gathered on each triangle over the rays its horizons stop, about its face
    normal: core/bounce.gather on the Displace grid's triangles (the quadrature points of
    :func:`facet_occlusion`, the directions dealt among them). The rays a sample stops bring the
    radiance of the triangle where their middle ray crosses the relief between that sample and the
    one before (core/bounce.band_crossings), not of the sample itself: beside a wall many cells high the
    next sample is often on the wall's top while the rays meet its face. ``at_crossing`` False: the
    radiance at the sample (the former read, for comparison)."""
    dist, levels, margin, maxima, normals, flips = setup
    mode = "wrap" if wrap == "repeat" else "edge"
    light = np.pad(np.asarray(radiance, np.float32), ((0, 0), (margin, margin), (margin, margin), (0, 0)), mode=mode)
    shape = radiance.shape[1:3]
    out = np.zeros(radiance.shape, np.float32)
    step = max(1, (_BLOCK_TEXELS // 2) // shape[1])
    caps = [np.float32(math.sqrt(max(r_cells * r_cells - r * r, 0.0)) / r) for r in dist]

    def block(r0):
        rows = (r0, min(shape[0], r0 + step))
        w = shape[1]
        win = (slice(margin + rows[0], margin + rows[1]), slice(margin, margin + w))
        splits, inner = _splits(flips, win)
        for tri in (0, 1):
            nx, ny, nz = (a[win] for a in normals[tri])
            parts = {}
            for split in splits:
                points = POINTS[split][tri]
                acc = np.zeros((rows[1] - rows[0], w, radiance.shape[3]), np.float32)
                for d in range(int(directions)):
                    oy, ox = points[d % len(points)]
                    z0 = _shifted(maxima, 0, rows, w, margin, oy, ox, flips)
                    phi = 2.0 * math.pi * (d + 0.5) / directions
                    cy, cx = math.sin(phi), math.cos(phi)
                    nd = nx * np.float32(cx) + ny * np.float32(cy)
                    floor = -nd / nz
                    best = np.full(z0.shape, -np.inf, np.float32)
                    before = _side_integral(best, nd, nz, floor)
                    last, r_last = None, 0.0
                    for r, level, cap in zip(dist, levels, caps):
                        slope = _shifted(maxima, level, rows, w, margin, oy + r * cy, ox + r * cx, flips)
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
                            acc += near[..., None] * _triangle_view(light, margin, rows, w, oy + r * cy,
                                                                    ox + r * cx, flips)
                        if far is not None and far.any():
                            sel, y, x = band_crossings(far, low, best, z0, nd, nz, floor, maxima[0], flips,
                                                       (margin + rows[0], margin), (oy, ox), (cy, cx), r_last, r,
                                                       level)
                            acc[sel] += share[sel][:, None] * _triangle_at(light, flips, y, x)
                        before, last, r_last = after, slope, r
                parts[split] = acc
            out[tri, rows[0]:rows[1]] = _keep(parts, inner) * np.float32(2.0 / directions)

    in_blocks(block, range(0, shape[0], step))
    return out


def centroid_uv(shape, grid, flips=None):
    """``(2, rows', cols', 2)``: the UV of each cell's first and second triangle's centroid (cells in
    the gather layout of ``grid``, core/exact.Grid; ``flips`` ``(rows', cols')`` the cells on the
    other diagonal, None: none)."""
    rows, cols = shape
    first = 0 if grid.wrap == "repeat" else -1
    j, i = np.mgrid[first:first + rows, first:first + cols].astype(np.float64)
    (cx, cy), (ox, oy) = grid.per_uv, grid.offset
    flip = np.zeros(shape, bool) if flips is None else np.asarray(flips, bool)
    out = []
    for fx, fy in ((1.0 / 3.0, np.where(flip, 2.0 / 3.0, 1.0 / 3.0)),
                   (2.0 / 3.0, np.where(flip, 1.0 / 3.0, 2.0 / 3.0))):
        out.append(np.stack([(i + fx + ox) / cx, 1.0 - (j + fy + oy) / cy], axis=-1))
    return np.stack(out)


def facet_bounce(grid, height, height_scale, cell_size, albedo, light_ts, sun_angle=DEFAULT_SUN_ANGLE, radius=None,
                 directions=8, midlevel=1.0, bounces=2, shadow_steps=16, occlusion=None, depth=None, at_crossing=True):
    """``(sun, world)``, each ``(2, rows', cols', 3)`` float32: core/bounce.bounce_light per triangle of
    the Displace grid ``grid`` (core/exact.displace_grid of ``height``), in the cells' gather layout.

    Each triangle sends ``rho (E max(0, n_f . l) S / pi + W A_f + B)``: ``n_f`` its face normal,
    ``S`` the sun disc's visible part at its centroid on the triangles (core/sunlight.sun_shadow
    with the grid), ``A_f`` :func:`facet_occlusion` (``occlusion`` if baked already), ``rho``
    ``albedo`` ``(rows, cols, 3)`` linear (the colour image, read bilinearly at the centroid) or
    ``(3,)``; and gathers about its face normal (:func:`facet_gather`). Other parameters as
    core/bounce.bounce_light (``depth``: core/bounce.bounce_tail; ``at_crossing``: :func:`facet_gather`).
    """
    radius = None if radius is None else float(radius)
    wrap = grid.wrap
    check_options(height_scale, cell_size, radius, directions, wrap)
    if int(bounces) != bounces or bounces < 1:
        raise BumpKitError(f"bounces must be a whole number of at least 1 (got {bounces})")
    r_cells = DEFAULT_RADIUS_TEXELS if radius is None else radius / float(cell_size)
    if r_cells < 1.0:
        raise BumpKitError(f"radius {radius} is under one cell ({cell_size}); nothing can bounce")
    z = cell_heights(finite_height(np.asarray(grid.vertices, np.float32)), wrap) * np.float32(height_scale / cell_size)
    setup = _setup(z, r_cells, wrap)
    margin = setup[2]
    inner = (slice(margin, margin + z.shape[0]), slice(margin, margin + z.shape[1]))
    uv = centroid_uv(z.shape, grid, setup[5][inner])
    # The sun's shadow on the same triangles, split as Blender splits them.
    grid = blender_split(grid, height_scale, (cell_size * grid.per_uv[0], cell_size * grid.per_uv[1]))
    albedo = np.asarray(albedo, np.float32)
    if albedo.ndim == 1:
        rho = np.broadcast_to(albedo[:3], uv.shape[:3] + (3,))
    else:
        rho = sample_bilinear(albedo, uv[..., 0], uv[..., 1], wrap).astype(np.float32)
    if not np.all(np.isfinite(rho)):
        raise BumpKitError("albedo has non-finite values")
    lx, ly, lz = texel_light(light_ts, z.shape, cell_size)
    cos_l = np.stack([np.maximum(n[0][inner] * np.float32(lx) + n[1][inner] * np.float32(ly)
                                 + n[2][inner] * np.float32(lz), 0.0) for n in setup[4]])
    if lz <= 0.0:
        sun = np.zeros(cos_l.shape, np.float32)
    else:
        flat = uv.reshape(-1, 2)
        light = np.broadcast_to(np.asarray(light_ts, np.float64), flat.shape[:1] + (3,))
        seen = sun_shadow(height, height_scale, midlevel, flat, light, sun_angle, shadow_steps, wrap, grid=grid)
        sun = (cos_l * seen.reshape(cos_l.shape) / math.pi).astype(np.float32)
    if occlusion is None:
        occlusion = facet_occlusion(grid.vertices, height_scale, cell_size, radius, 16, wrap)
    world = np.moveaxis(np.asarray(occlusion, np.float32), -1, 0)
    if world.shape != sun.shape:
        raise BumpKitError(f"occlusion {world.shape} does not match the cells {sun.shape}")
    direct = np.concatenate([rho * sun[..., None], rho * world[..., None]], axis=-1)
    radiance = direct
    both = np.concatenate([rho, rho], axis=-1)
    got = previous = None
    for _ in range(int(bounces)):
        previous, got = got, facet_gather(setup, radiance, r_cells, directions, wrap, at_crossing)
        radiance = direct + both * got
    if depth is not None:
        gain = rho * (1.0 - world[..., None])
        got = bounce_tail(previous, got, depth, int(bounces), np.concatenate([gain, gain], axis=-1))
    return np.ascontiguousarray(got[..., :3]), np.ascontiguousarray(got[..., 3:])
