# SPDX-License-Identifier: GPL-3.0-or-later
"""The triangulated height grid, numpy only: the surface technique EXACT intersects
(:mod:`addon.core.exact`), the kind of surface Blender's Displace modifier builds on a
subdivided plane, its maximum mipmap and the images the shaders read it from.

The surface (:class:`Grid`)
---------------------------
A grid of vertices with heights ``g`` in [0, 1] (the height map's units),
stored as an image in file row order (row 0 = top, conventions.md). Grid
coordinates of a texture coordinate ``(s, t)`` are::

    x = s * cx - ox,   y = (1 - t) * cy - oy

(``cx, cy`` vertices per UV unit, ``(ox, oy)`` the offset); vertex
``(col, row)`` sits at integer ``(x, y) = (col, row)``. Each cell
``[i, i+1] x [j, j+1]`` is split by the diagonal from its lower-left corner
(in UV: smallest s, smallest t; grid ``(i, j+1)``) to its upper-right
``(i+1, j)``, the split Blender's loop triangles of the subdivided comparison
plane use on a flat or gently displaced plane (measured: every triangle holds
the UV diagonal (s0, t0)-(s1, t1)).
With ``fx = x - i``, ``fy = y - j`` and vertex heights ``g00 = g[j, i]``,
``g10 = g[j, i+1]``, ``g01 = g[j+1, i]``, ``g11 = g[j+1, i+1]``::

    fx + fy <= 1:  g = g00 + fx (g10 - g00) + fy (g01 - g00)
    fx + fy >= 1:  g = g11 + (1 - fx) (g01 - g11) + (1 - fy) (g10 - g11)

Once displaced, Blender splits a folded quad on the other diagonal, ``(i, j)``
to ``(i+1, j+1)`` (:func:`folded`; a grid follows it once given the height
scale and the plane's size, :func:`blender_split`)::

    fx <= fy:  g = g00 + fx (g11 - g01) + fy (g01 - g00)
    fx >= fy:  g = g00 + fx (g10 - g00) + fy (g11 - g10)

and the relief is ``z = (g - m) * H`` (conventions.md). Vertex indices wrap
(``'repeat'``: modulo the vertex count, which is then the period) or clamp
(``'clamp'``: the edge vertices extend outward, so the border cells are
flat across, as Blender's EXTEND).

Two grids are built here:

* :func:`texel_grid`: the height texels themselves as vertices, at the texel
  centres (``c = size``, ``o = 0.5``, ``g = h``): no resampling, the height
  image is the vertex image.
* :func:`displace_grid`: the surface of the Displace modifier on a plane
  simple-subdivided into ``cells`` quads per UV unit: vertices at
  ``(i / nx, 1 - j / ny)`` (``o = 0``) with ``g = `` the bilinear height there
  (measured in Blender 5.0: the modifier's evaluated vertices equal the
  bilinear sample of :func:`addon.core.texture.sample_bilinear` at the vertex
  UV to 1e-8, repeat wrap).
"""

from dataclasses import dataclass, replace

import numpy as np

from .texture import sample_bilinear

GRIDS = ("TEXELS", "DISPLACE")


def cell_planes(g00, g10, g01, g11, flip):
    """``((alpha, P, Q) first, (alpha, P, Q) second)``: the two triangles of cells as planes
    ``g = alpha + fx P + fy Q`` (arrays; ``flip`` bool, the cells Blender splits on the other
    diagonal). UV diagonal (``fx + fy = 1``): first holds ``g00, g10, g01``, second ``g10, g01, g11``.
    Other diagonal (``fx = fy``): first ``fx <= fy`` holds ``g00, g01, g11``, second ``g00, g10, g11``."""
    px0, px1 = g10 - g00, g11 - g01
    qy0, qy1 = g01 - g00, g11 - g10
    first = (g00, np.where(flip, px1, px0), qy0)
    second = (np.where(flip, g00, g01 + g10 - g11), np.where(flip, px0, px1), qy1)
    return first, second


def folded(g00, g10, g01, g11, a2=1.0, b2=1.0):
    """True where Blender splits cells on the other diagonal: where the UV diagonal's two triangles
    face more than 90 degrees apart (measured in 5.0 on every one of 65536 quads of a 256 px white
    noise at H = 0.08 on a 2 x 2 plane, 11.9 % flipped). Their normals' dot product is, up to a
    positive factor, ``1 + a2 (g10 - g00)(g11 - g01) + b2 (g01 - g00)(g11 - g10)`` (``a2, b2``
    the fold, :func:`blender_split`; 1, 1 for heights in cell units)."""
    return 1.0 + a2 * (g10 - g00) * (g11 - g01) + b2 * (g01 - g00) * (g11 - g10) < 0.0


def on_first(fx, fy, flip):
    """True where ``(fx, fy)`` in a cell lies on its first triangle (:func:`cell_planes`)."""
    return np.where(flip, fx <= fy, fx + fy <= 1.0)


@dataclass(frozen=True)
class Grid:
    """Vertex heights and their placement in UV (see the module docstring).

    vertices : (rows, cols) float64, file row order, heights in [0, 1]
    per_uv : (cx, cy) vertices per UV unit along s and t (the period for repeat)
    offset : (ox, oy) grid coordinates of UV (0, 1)
    wrap : 'repeat' | 'clamp'
    fold : None (every cell on the UV diagonal) or ``(a2, b2)``, the squared object-space rise
        per unit height along x and y, ``(H cx / S)^2`` and ``(H cy / T)^2``: each cell is then
        split as Blender splits the displaced quad (:meth:`flips`, :func:`blender_split`)
    """

    vertices: np.ndarray
    per_uv: tuple
    offset: tuple
    wrap: str
    fold: tuple = None

    @property
    def cells(self):
        """(columns, rows) of cells that are not edge extrusions."""
        rows, cols = self.vertices.shape
        if self.wrap == "repeat":
            return cols, rows
        return max(cols - 1, 1), max(rows - 1, 1)

    def to_grid(self, s, t):
        """Grid coordinates ``x, y`` of texture coordinates (arrays)."""
        cx, cy = self.per_uv
        ox, oy = self.offset
        return np.asarray(s, dtype=np.float64) * cx - ox, (1.0 - np.asarray(t, dtype=np.float64)) * cy - oy

    def vertex(self, i, j):
        """Vertex heights at integer grid indices (wrapped or clamped)."""
        rows, cols = self.vertices.shape
        if self.wrap == "repeat":
            return self.vertices[np.mod(j, rows), np.mod(i, cols)]
        return self.vertices[np.clip(j, 0, rows - 1), np.clip(i, 0, cols - 1)]

    def corners(self, i, j):
        """``(g00, g10, g01, g11)`` of cells ``(i, j)`` (integer arrays)."""
        return self.vertex(i, j), self.vertex(i + 1, j), self.vertex(i, j + 1), self.vertex(i + 1, j + 1)

    def flips(self, i, j, corners=None):
        """True for the cells ``(i, j)`` split on the other diagonal, ``(i, j)`` to ``(i + 1, j + 1)``
        (:func:`folded` with ``fold = (a2, b2)``; a clamped grid's border cells never flip)."""
        g00, g10, g01, g11 = self.corners(i, j) if corners is None else corners
        if self.fold is None:
            return np.zeros(np.shape(g00), dtype=bool)
        return folded(g00, g10, g01, g11, *self.fold)

    def locate(self, s, t):
        """``(i, j, fx, fy, corners, flip, first)`` of the cell and triangle holding ``(s, t)``."""
        return self.locate_xy(*self.to_grid(s, t))

    def locate_xy(self, x, y):
        """:meth:`locate` for grid coordinates ``(x, y)``."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        i = np.floor(x).astype(np.int64)
        j = np.floor(y).astype(np.int64)
        fx, fy = x - i, y - j
        corners = self.corners(i, j)
        flip = self.flips(i, j, corners)
        return i, j, fx, fy, corners, flip, on_first(fx, fy, flip)

    def height(self, s, t):
        """The triangulated surface's height ``g`` at ``(s, t)`` (arrays)."""
        return self.height_xy(*self.to_grid(s, t))

    def height_xy(self, x, y):
        """:meth:`height` at grid coordinates ``(x, y)``."""
        _, _, fx, fy, corners, flip, first = self.locate_xy(x, y)
        (a1, p1, q1), (a2, p2, q2) = cell_planes(*corners, flip)
        return np.where(first, a1 + fx * p1 + fy * q1, a2 + fx * p2 + fy * q2)


def blender_split(grid, height_scale, uv_size):
    """``grid`` with its cells split as Blender splits the displaced quads (:meth:`Grid.flips`):
    ``uv_size = (S, T)`` object units per UV unit, ``height_scale`` H. ``uv_size`` None: unchanged."""
    if uv_size is None:
        return grid
    size = [float(v) for v in uv_size]
    if not all(v > 0.0 for v in size):
        raise ValueError(f"uv_size must be positive, got {uv_size}")
    a, b = (float(height_scale) * c / v for c, v in zip(grid.per_uv, size))
    return replace(grid, fold=(a * a, b * b))


def _check_wrap(wrap):
    if wrap not in ("repeat", "clamp"):
        raise ValueError(f"unknown wrap mode {wrap!r}; expected 'repeat' or 'clamp'")


def texel_grid(height, wrap="repeat"):
    """The height texels as vertices at their centres: ``height (rows, cols)`` -> :class:`Grid`."""
    _check_wrap(wrap)
    height = np.asarray(height, dtype=np.float64)
    if height.ndim != 2 or height.size == 0:
        raise ValueError(f"height must be a non-empty (H, W) array, got shape {height.shape}")
    rows, cols = height.shape
    return Grid(height.copy(), (float(cols), float(rows)), (0.5, 0.5), wrap)


def displace_grid(height, cells=None, wrap="repeat"):
    """The Displace modifier's surface on a plane with ``cells = (nx, ny)`` quads per UV unit.

    Vertex ``(i, j)`` at ``s = i / nx``, ``t = 1 - j / ny`` holds the bilinear
    height there. ``cells`` defaults to the image size (vertices on the texel
    corners, the comparison's plane at any map size and whole-texel tiling).
    ``'repeat'`` keeps ``nx x ny`` vertices (the last row and column repeat the
    first), ``'clamp'`` ``(nx + 1) x (ny + 1)``.
    """
    _check_wrap(wrap)
    height = np.asarray(height, dtype=np.float64)
    if height.ndim != 2 or height.size == 0:
        raise ValueError(f"height must be a non-empty (H, W) array, got shape {height.shape}")
    rows, cols = height.shape
    nx, ny = (cols, rows) if cells is None else (int(cells[0]), int(cells[1]))
    if nx < 1 or ny < 1:
        raise ValueError(f"cells must be positive, got {cells}")
    extra = 0 if wrap == "repeat" else 1
    i = np.arange(nx + extra, dtype=np.float64)
    j = np.arange(ny + extra, dtype=np.float64)
    s, t = np.meshgrid(i / nx, 1.0 - j / ny)
    return Grid(sample_bilinear(height, s, t, wrap), (float(nx), float(ny)), (0.0, 0.0), wrap)


def make_grid(kind, height, cells=None, wrap="repeat"):
    """:func:`texel_grid` for ``'TEXELS'``, :func:`displace_grid` for ``'DISPLACE'``."""
    if kind == "TEXELS":
        if cells is not None:
            raise ValueError("the TEXELS grid takes no cell count (it is the image size)")
        return texel_grid(height, wrap)
    if kind == "DISPLACE":
        return displace_grid(height, cells, wrap)
    raise ValueError(f"unknown grid {kind!r}; expected one of {GRIDS}")


def _pool_max(a, wrap):
    """2 x 2 maximum; clamp pads odd sizes with the edge (repeat needs even sizes)."""
    rows, cols = a.shape
    if rows % 2 or cols % 2:
        if wrap == "repeat":
            raise ValueError("a repeating pyramid level needs even sizes")
        a = np.pad(a, ((0, rows % 2), (0, cols % 2)), mode="edge")
    return np.maximum(np.maximum(a[0::2, 0::2], a[1::2, 0::2]), np.maximum(a[0::2, 1::2], a[1::2, 1::2]))


def max_pyramid(grid, levels=None):
    """Maximum mipmap of a grid's cells: a list of (rows_l, cols_l) arrays, level 0 first.

    Level 0: each cell's largest vertex height. Level ``l``: the maximum
    over the 2^l x 2^l cells it covers. A repeating grid stops where a size
    turns odd (a node must not straddle the period); a clamped one pads odd
    sizes with the edge (conservative) and stops at one node. ``levels``
    caps the number of levels above 0 (None: as many as allowed).
    """
    ncx, ncy = grid.cells
    i, j = np.meshgrid(np.arange(ncx), np.arange(ncy))
    base = np.maximum(np.maximum(grid.vertex(i, j), grid.vertex(i + 1, j)),
                      np.maximum(grid.vertex(i, j + 1), grid.vertex(i + 1, j + 1)))
    pyramid = [base]
    while levels is None or len(pyramid) <= int(levels):
        rows, cols = pyramid[-1].shape
        if rows == 1 and cols == 1:
            break
        if grid.wrap == "repeat" and (rows % 2 or cols % 2):
            break
        pyramid.append(_pool_max(pyramid[-1], grid.wrap))
    return pyramid


def node_lookup(pyramid, level, ni, nj, wrap):
    """Pyramid values at node indices per ray (level (n,) int)."""
    out = np.empty(level.shape[0])
    for lev in np.unique(level):
        sel = level == lev
        arr = pyramid[lev]
        rows, cols = arr.shape
        if wrap == "repeat":
            out[sel] = arr[np.mod(nj[sel], rows), np.mod(ni[sel], cols)]
        else:
            out[sel] = arr[np.clip(nj[sel], 0, rows - 1), np.clip(ni[sel], 0, cols - 1)]
    return out


def pack_pyramid(grid, levels=None):
    """One 2D image holding a grid's vertices and its maximum mipmap (docs/conventions.md).

    Region A, columns ``[0, vc)`` and rows ``[0, vr)``: the vertex heights
    ``grid.vertices`` (vr x vc, file row order). Region B, to its right: level
    ``l = 1..L`` of :func:`max_pyramid` at columns ``[vc, vc + C_l)`` and rows
    ``[R_1 + ... + R_(l-1), ... + R_l)``, where ``(C_0, R_0)`` is the cell
    count and ``C_l = ceil(C_(l-1) / 2)``, likewise ``R_l``. Level 0 (a cell's
    maximum) is not stored: the cell test reads the four vertices. Unused
    texels are 0. Width ``vc + C_1`` (``vc`` with no levels), height
    ``max(vr, R_1 + ... + R_L)``.

    Returns ``image (rows, cols) float32, layout dict`` with ``vertex_cols``,
    ``vertex_rows``, ``cells`` (C_0, R_0), ``levels`` L, ``per_uv``, ``offset``,
    ``wrap``.
    """
    pyramid = max_pyramid(grid, levels)
    vr, vc = grid.vertices.shape
    stored = pyramid[1:]
    width = vc + (stored[0].shape[1] if stored else 0)
    height = max(vr, sum(p.shape[0] for p in stored))
    image = np.zeros((height, width), dtype=np.float32)
    image[:vr, :vc] = grid.vertices
    row = 0
    for p in stored:
        image[row:row + p.shape[0], vc:vc + p.shape[1]] = p
        row += p.shape[0]
    layout = {"vertex_cols": vc, "vertex_rows": vr, "cells": tuple(int(c) for c in grid.cells),
              "levels": len(stored), "per_uv": tuple(float(c) for c in grid.per_uv),
              "offset": tuple(float(o) for o in grid.offset), "wrap": grid.wrap}
    return image, layout


def unpack_pyramid(image, layout):
    """Inverse of :func:`pack_pyramid`: ``(Grid, [level 1, ..., level L])``."""
    vc, vr = layout["vertex_cols"], layout["vertex_rows"]
    image = np.asarray(image, dtype=np.float64)
    grid = Grid(image[:vr, :vc].copy(), tuple(layout["per_uv"]), tuple(layout["offset"]), layout["wrap"])
    cols, rows = layout["cells"]
    out, row = [], 0
    for _ in range(layout["levels"]):
        cols, rows = -(-cols // 2), -(-rows // 2)
        out.append(image[row:row + rows, vc:vc + cols].copy())
        row += rows
    return grid, out


def gather_cells(grid):
    """A grid's cells as one RGBA image for the node groups, one texel read per cell.

    Texel ``(row b, col a)`` (file order) holds ``(g00, g10, g01, g11)`` of
    cell ``(i, j)`` (vertex heights as in the module docstring). Repeat:
    ``a = i mod cols``, ``b = j mod rows`` (the period). Clamp: cells
    ``i = -1 .. cols - 1`` at ``a = i + 1`` (likewise ``b``); cells further
    out equal the nearest stored one (their vertices clamp to the edge), so a
    reader clamps ``i`` to ``[-1, cols - 1]``. Returns float32 (rows', cols', 4).
    """
    rows, cols = grid.vertices.shape
    first = 0 if grid.wrap == "repeat" else -1
    i, j = np.meshgrid(np.arange(first, cols), np.arange(first, rows))
    quads = [grid.vertex(i, j), grid.vertex(i + 1, j), grid.vertex(i, j + 1), grid.vertex(i + 1, j + 1)]
    return np.stack(quads, axis=-1).astype(np.float32)


def split_flips(grid, height_scale, uv_size):
    """``(rows, cols)`` bool, cell ``(i, j)`` at ``[j, i]`` (the grid's cells): :func:`folded` cells."""
    i, j = np.meshgrid(*(np.arange(n) for n in grid.cells))
    return blender_split(grid, height_scale, uv_size).flips(i, j)


def facet_slopes(grid, s, t):
    """``(dg/ds, dg/dt)`` of the triangle holding ``(s, t)`` (arrays): the flat-shaded facet's slopes.

    The shading normal of a hit is then ``(S + H g_s N) x (T + H g_t N)``
    (object space), the face normal of the Displace plane's triangle.
    """
    _, _, _, _, corners, flip, first = grid.locate(s, t)
    (_, p1, q1), (_, p2, q2) = cell_planes(*corners, flip)
    cx, cy = grid.per_uv
    return cx * np.where(first, p1, p2), -cy * np.where(first, q1, q2)
