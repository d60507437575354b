# SPDX-License-Identifier: GPL-3.0-or-later
"""Texel-exact ray intersection with a triangulated height field, numpy only.

The reference of technique EXACT: the hit is exact (up to float64 rounding)
for a surface made of triangles over a grid of height vertices, the kind of
surface Blender's Displace modifier builds on a subdivided plane.

The surface is :class:`addon.core.height_grid.Grid` (that module's docstring: the
vertices, the two triangles of each cell and Blender's split of folded quads); its
names are importable from here too.

The march
---------
The eye ray of :mod:`addon.core.raymarch` runs from ``z_top`` down; with
``tau = z_top - z`` (object units of descent, 0 at z_top, ``H`` at z_bottom)
its grid position is ``x(tau) = x_top + tau * dx`` with
``dx = -cx * V.x / max(V.z, MIN_VZ)`` and ``dy = +cy * V.y / max(V.z, MIN_VZ)``
(rows grow downward in t).

Cells are visited in ray order with a 2D DDA, accelerated by a maximum
mipmap (Tevs, Ihrke and Seidel, "Maximum mipmaps for fast, accurate, and
scalable dynamic height field rendering", I3D 2008): level 0 holds each
cell's largest vertex height (the largest height of its two triangles),
level ``l`` the maximum over 2^l x 2^l cells (:func:`max_pyramid`). At a node
of level ``l > 0``: if the ray is above the node's maximum where it leaves
the node, the node is skipped and the traversal goes one level up; else it
advances to where it meets the maximum's plane (if later) and descends; a
ray starts at the level whose nodes are as wide as the cells it crosses
(the next power of two), not wider. At
level 0 the cell's two triangles are intersected exactly
(:func:`_cell_hit`, a pure function of the ray and the cell, so the
accelerated march returns bit for bit the same hits as the plain DDA,
``levels=0``). The first hit ends the ray; a ray that reaches z_bottom
without one (only by rounding: every height is >= 0) ends there.

Outputs per ray as the other marchers: hit UV, ``depth = -z``, ``mask``.
"""

import numpy as np

from .height_grid import (  # noqa: F401 - the surface's names are public here too
    GRIDS, Grid, blender_split, cell_planes, displace_grid, facet_slopes, folded, gather_cells, make_grid,
    max_pyramid, node_lookup, on_first, pack_pyramid, split_flips, texel_grid, unpack_pyramid)
from .raymarch import MIN_VZ, as_rays, check_relief, clamp_mask, ray_uv, view_to_texture

#: Grid-space nudge along the ray used to pick the node a point on a boundary enters.
NUDGE = 1e-9


def _axis_span(p0, d, lo, hi):
    """tau range of the ray ``p0 + tau * d`` inside ``[lo, hi]`` along one axis."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = (lo - p0) / d
        tb = (hi - p0) / d
    enter = np.where(d > 0, ta, np.where(d < 0, tb, -np.inf))
    leave = np.where(d > 0, tb, np.where(d < 0, ta, np.inf))
    return enter, leave


def _plane_root(c, k, lo, hi):
    """First tau in [lo, hi] where ``c - tau * k <= 0`` (for a segment known to end at or below)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.where(k != 0.0, c / np.where(k != 0.0, k, 1.0), lo)
    return np.clip(root, lo, hi)


def _cell_hit(grid, ci, cj, ray, H, m, tau_lo, tau_hi):
    """Exact first crossing of the ray with cell ``(ci, cj)``'s two triangles.

    ``ray = (x_top, y_top, dx, dy, z_top)``; ``[tau_lo, tau_hi]`` the ray's
    span in the cell. Returns ``hit (n,) bool, tau (n,)``. The cell's diagonal
    (``fx + fy = 1``, or ``fx = fy`` where the cell flips, :meth:`Grid.flips`)
    splits the span in at most two pieces, each inside one triangle where
    ``z_ray - z_surface = c - tau * k`` is linear.
    """
    x0, y0, dx, dy, z_top = ray
    fx0, fy0 = x0 - ci, y0 - cj
    corners = grid.corners(ci, cj)
    flip = grid.flips(ci, cj, corners)
    # The diagonal fx + sigma fy = kappa; a triangle g = alpha + fx P + fy Q gives
    # c = z_top - (alpha - m) H - fx0 P H - fy0 Q H and k = 1 + (dx P + dy Q) H.
    sigma = np.where(flip, -1.0, 1.0)
    kappa = np.where(flip, 0.0, 1.0)
    lines = []
    for alpha, p, q in cell_planes(*corners, flip):
        lines.append((z_top - (alpha - m) * H - (fx0 * p + fy0 * q) * H, 1.0 + (dx * p + dy * q) * H))
    s = dx + sigma * dy
    with np.errstate(divide="ignore", invalid="ignore"):
        t_diag = np.where(s != 0.0, (kappa - fx0 - sigma * fy0) / np.where(s != 0.0, s, 1.0), tau_lo)
    t_mid = np.clip(t_diag, tau_lo, tau_hi)

    def piece(lo, hi):
        mid = 0.5 * (lo + hi)
        first = (fx0 + mid * dx) + sigma * (fy0 + mid * dy) <= kappa
        return np.where(first, lines[0][0], lines[1][0]), np.where(first, lines[0][1], lines[1][1])

    c1, k1 = piece(tau_lo, t_mid)
    c2, k2 = piece(t_mid, tau_hi)
    hit1 = c1 - t_mid * k1 <= 0.0
    hit2 = ~hit1 & (c2 - tau_hi * k2 <= 0.0)
    tau = np.where(hit1, _plane_root(c1, k1, tau_lo, t_mid), _plane_root(c2, k2, t_mid, tau_hi))
    return hit1 | hit2, tau


def _ray_setup(grid, height_scale, midlevel, uv0, view_ts):
    vz = np.maximum(view_ts[:, 2], MIN_VZ)
    z_top = (1.0 - midlevel) * height_scale
    uv_top = ray_uv(uv0, view_ts, np.full(uv0.shape[0], z_top))
    x_top, y_top = grid.to_grid(uv_top[:, 0], uv_top[:, 1])
    cx, cy = grid.per_uv
    dx = -cx * view_ts[:, 0] / vz
    dy = cy * view_ts[:, 1] / vz
    return x_top, y_top, dx, dy, z_top


def intersect(grid, height_scale, midlevel, uv0, view_ts, levels=None, tau_start=None, pyramid=None,
              max_cells=None):
    """Descent ``tau`` of the first hit of each eye ray with the grid's surface.

    Parameters
    ----------
    grid : :class:`Grid`
    height_scale, midlevel : float (H >= 0, m)
    uv0 : (n, 2); view_ts : (n, 3) toward-eye in texture space
    levels : None (the whole pyramid) or the number of pyramid levels above
        0 to use; 0 is the plain DDA
    tau_start : None or (n,) descent at which each ray starts (a finish
        after another march); the span before it is not searched
    pyramid : a :func:`max_pyramid` of ``grid`` to reuse (else built)
    max_cells : None or the most level-0 cells a ray may test (a shader's
        budget); a ray that spends it without a hit ends where it left its
        last cell (a point above the surface)

    Returns
    -------
    tau (n,) float64 in [tau_start, H]; visits (n, 2) int: per ray, the
    pyramid nodes read (levels > 0, one read each) and the cells tested
    (level 0, four vertex reads each)
    """
    uv0, view_ts = as_rays(uv0, view_ts)
    n = uv0.shape[0]
    H, m = float(height_scale), float(midlevel)
    if pyramid is None:
        pyramid = max_pyramid(grid, levels)
    top_all = len(pyramid) - 1 if levels is None else min(int(levels), len(pyramid) - 1)
    x_top, y_top, dx, dy, z_top = _ray_setup(grid, H, m, uv0, view_ts)
    # A ray that crosses c cells needs no node wider than the next power of two of c.
    span = np.maximum(np.abs(dx), np.abs(dy)) * H
    top = np.clip(np.ceil(np.log2(np.maximum(span, 1.0))), 0, top_all).astype(np.int64)
    start = np.zeros(n) if tau_start is None else np.clip(np.asarray(tau_start, dtype=np.float64), 0.0, H)
    tau = start.copy()
    level = top.copy()
    hit_tau = np.full(n, H)
    active = np.ones(n, dtype=bool) if H > 0 else np.zeros(n, dtype=bool)
    # Bound: every level-0 cell costs at most 2 (top + 1) visits, plus the descent.
    crossed = (np.abs(dx) + np.abs(dy)) * H + 2.0
    limit = int(np.max(crossed, initial=0.0) * 2 * (top_all + 1)) + 4 * (top_all + 1) + 16
    sx, sy = np.sign(dx) * NUDGE, np.sign(dy) * NUDGE
    tested = np.zeros(n, dtype=np.int64)
    nodes = np.zeros(n, dtype=np.int64)
    it = 0
    while active.any():
        it += 1
        if it > limit:
            raise RuntimeError(f"exact march did not finish in {limit} iterations (a traversal bug)")
        idx = np.nonzero(active)[0]
        t, lev = tau[idx], level[idx]
        size = np.ldexp(1.0, lev)
        x = x_top[idx] + t * dx[idx]
        y = y_top[idx] + t * dy[idx]
        ni = np.floor((x + sx[idx]) / size).astype(np.int64)
        nj = np.floor((y + sy[idx]) / size).astype(np.int64)
        _, leave_x = _axis_span(x_top[idx], dx[idx], ni * size, (ni + 1) * size)
        _, leave_y = _axis_span(y_top[idx], dy[idx], nj * size, (nj + 1) * size)
        leave = np.minimum(np.minimum(leave_x, leave_y), H)
        new_tau = leave.copy()
        new_level = np.minimum(lev + 1, top[idx])
        done = np.zeros(idx.shape[0], dtype=bool)
        coarse = lev > 0
        if coarse.any():
            c = np.nonzero(coarse)[0]
            nodes[idx[c]] += 1
            zmax = (node_lookup(pyramid, lev[c], ni[c], nj[c], grid.wrap) - m) * H
            skip = z_top - leave[c] > zmax
            down = c[~skip]
            new_level[down] = lev[down] - 1
            new_tau[down] = np.maximum(t[down], np.minimum(z_top - zmax[~skip], leave[down]))
        fine = np.nonzero(~coarse)[0]
        if fine.size:
            r = idx[fine]
            enter_x, _ = _axis_span(x_top[r], dx[r], ni[fine], ni[fine] + 1)
            enter_y, _ = _axis_span(y_top[r], dy[r], nj[fine], nj[fine] + 1)
            lo = np.maximum(np.maximum(enter_x, enter_y), start[r])
            hi = np.maximum(leave[fine], lo)
            ray = (x_top[r], y_top[r], dx[r], dy[r], z_top)
            hit, th = _cell_hit(grid, ni[fine], nj[fine], ray, H, m, lo, hi)
            hit_tau[r[hit]] = th[hit]
            done[fine[hit]] = True
            tested[r] += 1
            if max_cells is not None:
                spent = ~hit & (tested[r] >= int(max_cells))
                hit_tau[r[spent]] = np.minimum(leave[fine[spent]], H)
                done[fine[spent]] = True
        new_tau = np.maximum(new_tau, t)
        done |= new_tau >= H
        tau[idx] = new_tau
        level[idx] = new_level
        active[idx[done]] = False
    return hit_tau, np.stack([nodes, tested], axis=1)


def walk_cells(cells, search_steps):
    """The walk's cell budget after a search of ``search_steps`` even steps (:func:`search_start`)
    for rays that cross at most ``cells`` cells over the whole descent (a shader's Steps): one
    search step's Manhattan length is at most ``cells / search_steps`` cells, and a segment of
    Manhattan length ``a + b`` visits at most ``ceil(a) + ceil(b) + 1 <= a + b + 3`` cells."""
    cells, search_steps = int(cells), int(search_steps)
    if cells < 1 or search_steps < 1:
        raise ValueError(f"cells and search steps must be at least 1, got {cells} and {search_steps}")
    return -(-cells // search_steps) + 3


def search_start(grid, height_scale, midlevel, uv0, view_ts, search_steps):
    """Where the walk of a searched EXACT starts: the descent of the last of ``search_steps`` even
    samples of each eye ray (``tau = DT, 2 DT, ...``, ``DT = H / search_steps``, each the one before
    plus DT, at most H) that is still above the grid's surface before the first one on or below it
    (0 where the first sample is already there).

    The walk from there (:func:`intersect` with ``tau_start``) needs only the cells of one search
    step (:func:`walk_cells`), so a ray costs ``search_steps + walk_cells`` reads instead of every
    cell of its descent. It finds the first crossing after that sample: the same hit as the plain
    walk unless the ray passed through the relief and out again between two samples that are both
    above it (a feature thinner than one search step along the ray, missed as relief mapping's
    linear search misses it; Policarpo et al. 2005). A loop over the samples, vectorised over the
    rays (the node group's repeat zone does the same in float32). Returns tau (n,) float64.
    """
    uv0, view_ts = as_rays(uv0, view_ts)
    H, m, count = float(height_scale), float(midlevel), int(search_steps)
    if count < 1:
        raise ValueError(f"search steps must be at least 1, got {search_steps!r}")
    x_top, y_top, dx, dy, z_top = _ray_setup(grid, H, m, uv0, view_ts)
    dt = H / count
    tau = np.zeros(uv0.shape[0])
    open_ = np.full(uv0.shape[0], H > 0.0)
    for _ in range(count):
        t = np.minimum(tau + dt, H)
        below = z_top - t <= (grid.height_xy(x_top + t * dx, y_top + t * dy) - m) * H
        open_ &= ~below
        tau = np.where(open_, t, tau)
    return tau


#: :func:`choose_search`: the most of its probe rays a search may send elsewhere (over a pixel away).
SEARCH_TOLERANCE = 0.01


def search_moves(grid, height_scale, midlevel, uv0, view_ts, cells, search_steps, plain=None, beyond=1.0):
    """Share of the rays whose searched walk (``search_steps``, :func:`walk_cells` of ``cells``)
    lands over ``beyond`` cells along the ray from the plain walk's hit (``plain``: its tau, else
    walked)."""
    uv0, view_ts = as_rays(uv0, view_ts)
    H, m = float(height_scale), float(midlevel)
    if plain is None:
        plain, _ = intersect(grid, H, m, uv0, view_ts, 0, max_cells=cells)
    start = search_start(grid, H, m, uv0, view_ts, search_steps)
    tau, _ = intersect(grid, H, m, uv0, view_ts, 0, tau_start=start, max_cells=walk_cells(cells, search_steps))
    _, _, dx, dy, _ = _ray_setup(grid, H, m, uv0, view_ts)
    return float(np.mean(np.abs(tau - plain) * np.hypot(dx, dy) > float(beyond))) if tau.size else 0.0


def choose_search(grid, height_scale, midlevel, uv0, view_ts, cells, largest, least=2,
                  tolerance=SEARCH_TOLERANCE, pixel=None):
    """The search step for EXACT that keeps its hits: ``largest`` cells, halved while more than
    ``tolerance`` of the probe rays ``(uv0, view_ts)`` land over ``pixel`` cells (one pixel's
    width; default ``2 largest``) away from the plain walk's hit (:func:`search_moves`); 0 (no
    search) once the step would be under ``least`` cells.

    Thin tall walls are what a search misses (a ray passes through one between two samples) and
    what a grazing view shows large (its face, not its width): at a 3-cell step on 1024 px maps
    at 12 degrees, 31.5 % of the rays move over a pixel on 1-texel walls and 5.8 % on 4-texel
    ridges. Relief without such walls keeps its hits to within a pixel: 0.15 to 0.5 % moved
    over a pixel on stones, ridged noise and planks, 0.27 % on scanned-like noise, whose
    texel-sized bumps move 7.8 % of the rays by a cell or more but not by a pixel.
    Returns ``(step cells, share moved at that step or at the last step tried)``."""
    uv0, view_ts = as_rays(uv0, view_ts)
    plain, _ = intersect(grid, height_scale, midlevel, uv0, view_ts, 0, max_cells=cells)
    reach = 2.0 * int(largest) if pixel is None else float(pixel)
    step, share = int(largest), 0.0
    while step >= least:
        share = search_moves(grid, height_scale, midlevel, uv0, view_ts, cells, -(-int(cells) // step), plain,
                             reach)
        if share <= tolerance:
            return step, share
        step //= 2
    return 0, share


def probe_search(height, height_scale, midlevel, wrap, uv_size, elevation, cells, largest, least=2, rays=4096,
                 seed=0):
    """:func:`choose_search` on the Displace plane's own triangles of ``height`` (file order,
    cells split as Blender splits them for a plane of ``uv_size`` object units per UV unit) with
    ``rays`` probe rays ``elevation`` degrees above the plane, at random places and headings
    (``seed``), counting a ray as moved over a pixel of ``2 largest`` cells. Returns the step."""
    grid = blender_split(make_grid("DISPLACE", np.asarray(height, dtype=np.float64), None, wrap), height_scale,
                         uv_size)
    rng = np.random.default_rng(seed)
    heading = rng.random(rays) * 2.0 * np.pi
    el = np.radians(float(elevation))
    toward = np.stack([np.cos(heading) * np.cos(el), np.sin(heading) * np.cos(el), np.full(rays, np.sin(el))], 1)
    su, sv = (float(v) for v in uv_size)
    view_ts = view_to_texture(toward, np.tile([su, 0.0, 0.0], (rays, 1)), np.tile([0.0, sv, 0.0], (rays, 1)),
                              np.tile([0.0, 0.0, 1.0], (rays, 1)))
    step, _ = choose_search(grid, height_scale, midlevel, rng.random((rays, 2)), view_ts, cells, largest, least,
                            pixel=2.0 * largest)
    return step


def finish(height, height_scale, midlevel, uv0, view_ts, z_stop, back, wrap="repeat", grid="DISPLACE",
           max_cells=None, uv_size=None):
    """Exact search after another march: :func:`intersect` from above ``z_stop``.

    The ray restarts at ``z = min(z_stop + back, z_top)``, a point the other
    march passed, and runs the exact traversal from there, so a march that
    stopped above the real surface (PPDM on its voxelised relief) or just
    below it ends on the triangulated surface instead. Where that restart
    point is itself below the surface (a voxelised step half a jump off the
    real one) it moves up to ``z_stop + 4 * back``, and where that is below
    too, to ``z_top`` (two more height reads in a shader).

    height (H, W) file order; uv0 (n, 2); view_ts (n, 3); z_stop (n,); back
    float >= 0 (object units); grid 'DISPLACE' | 'TEXELS' | :class:`Grid`; uv_size (S, T) to split
    the cells as Blender does (:func:`blender_split`). Returns the hit z (n,).
    """
    g = grid if isinstance(grid, Grid) else make_grid(grid, height, None, wrap)
    g = blender_split(g, height_scale, uv_size)
    uv0, view_ts = as_rays(uv0, view_ts)
    z_top = (1.0 - midlevel) * height_scale
    z_stop = np.asarray(z_stop, dtype=np.float64)
    z0 = np.minimum(z_stop + float(back), z_top)
    for wider in (4.0 * float(back), np.inf):
        p = ray_uv(uv0, view_ts, z0)
        inside = z0 <= (g.height(p[:, 0], p[:, 1]) - midlevel) * height_scale
        z0 = np.where(inside, np.minimum(z_stop + wider, z_top), z0)
    tau, _ = intersect(g, height_scale, midlevel, uv0, view_ts, tau_start=z_top - z0, max_cells=max_cells)
    return z_top - tau


def exact(height, height_scale, midlevel, uv0, view_ts, wrap="repeat", grid="DISPLACE", cells=None, levels=None,
          uv_size=None, search_steps=0, walk=None):
    """Technique EXACT: the first hit with the triangulated height field.

    Parameters
    ----------
    height : (H, W) float, file order, values in [0, 1]
    height_scale, midlevel : float (H object units, m)
    uv0 : (n, 2); view_ts : (n, 3) toward-eye in texture space
    wrap : 'repeat' | 'clamp'
    grid : 'DISPLACE' (:func:`displace_grid`, the comparison plane's surface)
        or 'TEXELS' (:func:`texel_grid`); or a :class:`Grid`
    cells : (nx, ny) cells per UV unit for 'DISPLACE' (default the image size)
    levels : pyramid levels (None: all; 0: plain DDA); with ``search_steps`` the walk is the
        plain DDA
    uv_size : None (every cell on the UV diagonal) or ``(S, T)`` object units per UV
        unit: the Displace plane's own triangles (:func:`blender_split`)
    search_steps : 0 (walk every cell from the top) or the even samples of the descent
        searched first (:func:`search_start`); the walk then starts at the last sample above
        the surface, at most ``walk`` cells (None: unbounded; a shader's :func:`walk_cells`)

    Returns
    -------
    uv (n, 2), depth (n,), mask (n,)
    """
    height = check_relief(height, height_scale, midlevel, wrap)
    uv0, view_ts = as_rays(uv0, view_ts)
    g = grid if isinstance(grid, Grid) else make_grid(grid, height, cells, wrap)
    g = blender_split(g, height_scale, uv_size)
    if search_steps:
        start = search_start(g, height_scale, midlevel, uv0, view_ts, search_steps)
        tau, _ = intersect(g, height_scale, midlevel, uv0, view_ts, 0, tau_start=start, max_cells=walk)
    else:
        tau, _ = intersect(g, height_scale, midlevel, uv0, view_ts, levels)
    z = (1.0 - midlevel) * height_scale - tau
    uv = ray_uv(uv0, view_ts, z)
    return uv, -z, clamp_mask(uv, wrap)
