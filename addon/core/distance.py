# SPDX-License-Identifier: GPL-3.0-or-later
"""Euclidean distance transform and distance-map volumes (numpy only).

Danielsson's vector propagation
-------------------------------
P.-E. Danielsson, "Euclidean distance mapping", CGIP 14 (1980) 227-248.
Every element keeps the integer offset vector to the nearest feature found so
far; a sweep passes these vectors on to the next element along one axis
(vector + unit step) and keeps whichever is shorter. Danielsson's 4SED runs
its scans row by row with a serial scan inside each row; here the scans are
reorganised so that every step of a sweep handles a whole row (2D) or plane
(3D) at once: for each axis a forward and a backward sweep (a Python loop over
the slices along that axis, numpy over each slice). Each step also offers the
two (2D) or four (3D) diagonal neighbours in the previous slice, which makes
the propagation cone of a sweep 90 degrees wide as in Danielsson's 8SSED.
One round of all sweeps (``passes=1``) is the default; more rounds can only
shorten a vector, never lengthen it.

Error against the exact transform (scipy's ``distance_transform_edt``,
measured by tests/core/test_distance_core.py, bench/bench_distance.py and
tools/measure_limits.py): the result is never below the exact distance
(every vector points at a real feature). Measured: exact (error 0) on the
random 2D / 3D masks of the tests and on the 256 x 256 x 16 brick volume of
the benchmark; on smooth relief volumes (waves and Gaussian bumps, 64 x 64
x 16 and x 32) the largest error is 0.19 to 0.21 voxel and the mean below
5e-4 voxel. (The 0.29 pixel often quoted is Danielsson's bound for his 2D
4SED, not a measurement of this 3D propagation.) The tests hold it to
largest < 0.3 and mean < 0.01 voxel.

Distance-map volume (docs/conventions.md)
-------------------------------------------
A height map ``h`` (file row order, ``(rows, cols)``) becomes a volume of
``D`` slices, array shape ``(D, rows, cols)``; slice ``k`` holds the voxels
whose centres lie at level ``w = k + 0.5`` where ``w = 0`` is the deepest
level (h = 0) and ``w = D`` the top of the relief (h = 1, the polygon for the
default midlevel m = 1). Voxel-centre rule: a voxel is *solid* exactly where
its centre is strictly below the relief surface, ``k + 0.5 < h * D``, with
``h`` the height at the texel centre (after any resampling). Each voxel stores
the distance to the nearest solid voxel centre in voxels (0 on solid),
divided by ``D`` and clamped to [0, 1].

Units: the distance is measured in voxel index space, where a voxel is one
texel wide and one slice high, although in object units a texel spans
``|S| / W`` and a slice ``H / D``. The sphere tracer (core/sphere_trace.py)
therefore marches in the same voxel index space (it maps the ray into it
before normalising); a sphere of radius d there is an ellipsoid in object
space that still contains no solid voxel, so the step is conservative at any
UV scale and height scale (Donnelly's "scaled space", GPU Gems 2 ch. 8).

Atlas
-----
Blender has no 3D image textures: the ``D`` slices are laid side by side in
one 2D image, slice 0 (the deepest) on the left. Each tile carries a one
texel border so that Blender's bilinear (Linear) lookup never mixes two
slices: the border holds the opposite edge for ``wrap='repeat'`` and the edge
itself for ``wrap='clamp'``, so a lookup at the edge of a tile equals the
wrapped (or clamped) bilinear sample of the slice. The layout dict says all
of this; it is written into the file's metadata and a sidecar JSON.
"""

import json
import math

import numpy as np

from .errors import BumpKitError, InvalidImageError
from .parallel import in_blocks
from .texture import sample_bilinear

LAYOUT_FORMAT = "bumpkit-distance-atlas"
LAYOUT_VERSION = 1


# --------------------------------------------------------------------------
# Danielsson's transform
# --------------------------------------------------------------------------

def _sweep(vmov, dmov, axis, forward):
    """One sweep along the first axis of a slice stack: each slice takes its
    predecessor's vectors.

    vmov : int32 (ndim, n, *rest), offset from each element to its feature,
        the swept axis moved to position 1 (contiguous, for fast slices)
    dmov : int32 (n, *rest), squared length of ``vmov`` (kept in step with it)
    axis : the swept axis's index in the original array (vector component)
    """
    ndim = vmov.shape[0]
    n = dmov.shape[0]
    order = range(1, n) if forward else range(n - 2, -1, -1)
    step = 1 if forward else -1
    others = [a for a in range(ndim) if a != axis]
    # Diagonal neighbours: the predecessor slice shifted by +-1 along each
    # other axis (one at a time; that gives the 90 degree cone per sweep).
    shifts = []
    for ax, a in enumerate(others):
        for sgn in (1, -1):
            src = [slice(None)] * (ndim - 1)
            dst = [slice(None)] * (ndim - 1)
            src[ax], dst[ax] = (slice(0, -1), slice(1, None)) if sgn == 1 else (slice(1, None), slice(0, -1))
            off = np.zeros((ndim,) + (1,) * (ndim - 1), dtype=np.int32)
            off[axis] = step
            off[a] = sgn
            shifts.append((a, sgn, tuple(src), tuple(dst), off))
    face = np.zeros((ndim,) + (1,) * (ndim - 1), dtype=np.int32)
    face[axis] = step
    for i in order:
        prev_v = vmov[:, i - step]
        prev_d = dmov[i - step]
        cur_v = vmov[:, i]
        cur_d = dmov[i]
        # From the predecessor: feature - here = (feature - prev) - step.
        cand = prev_d - (2 * step) * prev_v[axis] + 1
        better = cand < cur_d
        np.copyto(cur_d, cand, where=better)
        np.copyto(cur_v, prev_v - face, where=better)
        for a, sgn, src, dst, off in shifts:
            # Neighbour at index j - sgn along axis a of the predecessor slice
            # feeds element j: feature - here = v_nb - step*e_axis - sgn*e_a.
            pv = prev_v[(slice(None),) + src]
            cand = prev_d[src] - (2 * step) * pv[axis] - (2 * sgn) * pv[a] + 2
            target = cur_d[dst]
            better = cand < target
            np.copyto(target, cand, where=better)
            np.copyto(cur_v[(slice(None),) + dst], pv - off, where=better)


def danielsson(mask, return_vectors=False, passes=1):
    """Euclidean distance to the nearest True element, by vector propagation.

    Parameters
    ----------
    mask : array_like bool, shape (H, W) or (D, H, W)
        True = feature (distance 0).
    return_vectors : bool
        Also return the offset from each element to its nearest feature.
    passes : int
        Rounds of all sweeps (1 reaches the documented error bounds).

    Returns
    -------
    dist : ndarray float64, shape of ``mask``; ``inf`` everywhere when the
        mask has no True element.
    vectors : ndarray int32, shape (mask.ndim, *mask.shape), only with
        ``return_vectors``: ``index + vectors[:, index]`` is the feature.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim not in (2, 3):
        raise BumpKitError(f"danielsson: expected a 2D or 3D mask, got shape {mask.shape}")
    if mask.size == 0:
        raise BumpKitError("danielsson: the mask is empty")
    ndim = mask.ndim
    if not mask.any():
        dist = np.full(mask.shape, np.inf)
        if return_vectors:
            return dist, np.zeros((ndim,) + mask.shape, dtype=np.int32)
        return dist
    # Sentinel offset far outside the grid: any real candidate beats it, and
    # its square still fits int64 comfortably.
    big = 4 * max(mask.shape) + 16
    if ndim * (big + 2) ** 2 >= 2 ** 31:
        raise BumpKitError(f"danielsson: mask {mask.shape} too large for 32-bit offsets")
    vec = np.where(mask, 0, big).astype(np.int32)[None].repeat(ndim, axis=0)
    dist = np.where(mask, 0, ndim * big * big).astype(np.int32)
    for _ in range(max(1, int(passes))):
        for axis in range(ndim):
            if mask.shape[axis] < 2:
                continue
            # The swept axis first and contiguous: each step is a whole slice.
            vmov = np.ascontiguousarray(np.moveaxis(vec, axis + 1, 1))
            dmov = np.ascontiguousarray(np.moveaxis(dist, axis, 0))
            _sweep(vmov, dmov, axis, True)
            _sweep(vmov, dmov, axis, False)
            vec = np.moveaxis(vmov, 1, axis + 1)
            dist = np.moveaxis(dmov, 0, axis)
    vec = np.ascontiguousarray(vec)
    out = np.sqrt(dist.astype(np.float64))
    if return_vectors:
        return out, vec
    return out


def brute_force_distance(mask):
    """Exact Euclidean distance by testing every feature (small masks only).

    ``mask`` (H, W) or (D, H, W) bool; returns float64 of the same shape.
    """
    mask = np.asarray(mask, dtype=bool)
    feats = np.argwhere(mask).astype(np.float64)
    pts = np.indices(mask.shape).reshape(mask.ndim, -1).T.astype(np.float64)
    if len(feats) == 0:
        return np.full(mask.shape, np.inf)
    best = np.full(len(pts), np.inf)
    for chunk in range(0, len(feats), 256):
        f = feats[chunk:chunk + 256]
        d2 = ((pts[:, None, :] - f[None, :, :]) ** 2).sum(axis=2)
        best = np.minimum(best, d2.min(axis=1))
    return np.sqrt(best).reshape(mask.shape)


# --------------------------------------------------------------------------
# Height map -> volume -> atlas
# --------------------------------------------------------------------------

def resample_height(height, size, wrap="repeat"):
    """Bilinear resampling of a height map to ``size`` = (rows, cols).

    ``height`` (H, W) float, file order; returns float64 (rows, cols)
    sampled at the new texel centres (Blender's Linear, with ``wrap``).
    """
    rows, cols = size
    s = (np.arange(cols) + 0.5) / cols
    t = 1.0 - (np.arange(rows) + 0.5) / rows
    ss, tt = np.meshgrid(s, t)
    return sample_bilinear(np.asarray(height, dtype=np.float64), ss, tt, wrap=wrap)


def height_to_solid(height, slices=16):
    """Solid voxels under a relief: bool ``(slices, rows, cols)``.

    Voxel ``(k, r, c)`` is solid where ``k + 0.5 < height[r, c] * slices``
    (its centre strictly below the surface). ``height`` (rows, cols) in [0, 1].
    """
    height = np.asarray(height, dtype=np.float64)
    if height.ndim != 2 or height.size == 0:
        raise InvalidImageError(f"height map must be 2D and non-empty, got shape {height.shape}")
    if not np.isfinite(height).all():
        raise InvalidImageError("height map holds NaN or infinite values")
    slices = int(slices)
    if slices < 1:
        raise BumpKitError(f"slices must be at least 1, got {slices}")
    levels = np.arange(slices, dtype=np.float64) + 0.5
    return levels[:, None, None] < height[None, :, :] * slices


def distance_volume(height, slices=16, size=None, wrap="repeat", passes=1):
    """Normalised distance volume of a height map.

    Parameters
    ----------
    height : ndarray (rows, cols) in [0, 1], file row order
    slices : int, D
    size : None, int or (rows, cols): resample the height map first (an int
        gives a square ``size x size`` volume)
    wrap : "repeat" (the relief tiles, distances see across the edges) or
        "clamp" (nothing outside the map)

    Returns
    -------
    ndarray float32 (D, rows, cols): distance to the nearest solid voxel, in
    voxels, divided by D and clamped to [0, 1].
    """
    height = np.asarray(height, dtype=np.float64)
    if size is not None:
        if np.isscalar(size):
            size = (int(size), int(size))
        if min(size) < 1:
            raise BumpKitError(f"size must be positive, got {size}")
        if tuple(size) != height.shape:
            height = resample_height(height, size, wrap=wrap)
    solid = height_to_solid(height, slices)
    d = int(slices)
    rows, cols = height.shape
    if wrap == "repeat":
        # Stored distances saturate at D voxels, so D texels of the
        # neighbouring tiles are all that can matter.
        pr, pc = min(d, rows), min(d, cols)
        padded = np.pad(solid, ((0, 0), (pr, pr), (pc, pc)), mode="wrap")
        dist = danielsson(padded, passes=passes)[:, pr:pr + rows, pc:pc + cols]
    elif wrap == "clamp":
        dist = danielsson(solid, passes=passes)
    else:
        raise BumpKitError(f"unknown wrap mode {wrap!r}; use 'repeat' or 'clamp'")
    dist = np.minimum(dist / d, 1.0)  # inf (no solid voxel at all) -> 1
    return dist.astype(np.float32)


def make_layout(slices, rows, cols, wrap="repeat", border=1):
    """Layout dict of a horizontal-strip atlas (see the module docstring)."""
    return {
        "format": LAYOUT_FORMAT,
        "version": LAYOUT_VERSION,
        "slices": int(slices),
        "tile_width": int(cols),
        "tile_height": int(rows),
        "border": int(border),
        "columns": int(slices),
        "rows": 1,
        "order": "left-to-right, slice 0 leftmost",
        "slice_zero": "deepest level (h = 0); slice D-1 is just under the top (h = 1)",
        "voxel_centre": "slice k centre at level k + 0.5; solid where k + 0.5 < h * D",
        "normalisation": "distance to nearest solid voxel in voxels / D, clamped to [0, 1]",
        "wrap": wrap,
        "atlas_width": int(slices) * (int(cols) + 2 * int(border)),
        "atlas_height": int(rows) + 2 * int(border),
    }


def pack_atlas(volume, wrap="repeat", border=1):
    """Pack a volume ``(D, rows, cols)`` into a strip atlas.

    Returns ``(atlas, layout)``: atlas float32 ``(rows + 2b, D * (cols + 2b))``
    in file row order, layout as :func:`make_layout`.
    """
    volume = np.asarray(volume, dtype=np.float32)
    if volume.ndim != 3:
        raise BumpKitError(f"volume must be (D, rows, cols), got shape {volume.shape}")
    d, rows, cols = volume.shape
    mode = {"repeat": "wrap", "clamp": "edge"}.get(wrap)
    if mode is None:
        raise BumpKitError(f"unknown wrap mode {wrap!r}; use 'repeat' or 'clamp'")
    tiles = np.pad(volume, ((0, 0), (border, border), (border, border)), mode=mode)
    atlas = np.concatenate(list(tiles), axis=1)
    return np.ascontiguousarray(atlas), make_layout(d, rows, cols, wrap, border)


def check_layout(layout):
    """Raise BumpKitError if ``layout`` is not a usable atlas layout."""
    if not isinstance(layout, dict) or layout.get("format") != LAYOUT_FORMAT:
        raise BumpKitError("not a BumpKit distance-atlas layout (format key missing)")
    if not isinstance(layout.get("version", 0), int) or layout.get("version", 0) > LAYOUT_VERSION:
        raise BumpKitError(f"distance-atlas layout version {layout.get('version')} is newer than this BumpKit")
    for key in ("slices", "tile_width", "tile_height", "border"):
        value = layout.get(key, -1)
        if not isinstance(value, int) or isinstance(value, bool) or value < (0 if key == "border" else 1):
            raise BumpKitError(f"distance-atlas layout: bad {key} {value!r}")
    return layout


def unpack_atlas(atlas, layout):
    """Inverse of :func:`pack_atlas`: ``(D, rows, cols)`` float32."""
    check_layout(layout)
    atlas = np.asarray(atlas)
    if atlas.ndim == 3:
        atlas = atlas[:, :, 0]
    b = layout["border"]
    w, h, d = layout["tile_width"], layout["tile_height"], layout["slices"]
    tw = w + 2 * b
    if atlas.shape != (h + 2 * b, d * tw):
        raise BumpKitError(
            f"atlas is {atlas.shape[1]} x {atlas.shape[0]} texels, the layout expects "
            f"{d * tw} x {h + 2 * b}"
        )
    tiles = [atlas[b:b + h, k * tw + b:k * tw + b + w] for k in range(d)]
    return np.stack(tiles).astype(np.float32)


def layout_to_json(layout):
    return json.dumps(layout, sort_keys=True)


def layout_from_json(text):
    try:
        layout = json.loads(text)
    except (TypeError, ValueError) as exc:
        raise BumpKitError(f"distance-atlas layout is not valid JSON ({exc})") from exc
    return check_layout(layout)


def _tile_coordinates(s, t, layout):
    """``(s, t)`` as float64 inside one tile: wrapped with fract for repeat, clamped to [0, 1] for clamp."""
    s = np.asarray(s, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if layout.get("wrap", "repeat") == "repeat":
        s = s - np.floor(s)
        t = t - np.floor(t)
    else:
        s = np.clip(s, 0.0, 1.0)
        t = np.clip(t, 0.0, 1.0)
    return s, t


def atlas_coordinates(s, t, k, layout):
    """Atlas texture coordinates of slice ``k`` at ``(s, t)``, as the shader computes them.

    ``s``, ``t`` any shape (wrapped with fract for repeat, clamped to [0, 1]
    for clamp); ``k`` integer slice index of the same shape. Returns
    ``(u, v)`` in the atlas image's Blender texture coordinates.
    """
    b = layout["border"]
    w, h, d = layout["tile_width"], layout["tile_height"], layout["slices"]
    s, t = _tile_coordinates(s, t, layout)
    tw = w + 2 * b
    u = (k * tw + b + s * w) / (d * tw)
    v = (b + t * h) / (h + 2 * b)
    return u, v


def sample_atlas(atlas, layout, s, t, level):
    """Trilinear distance at ``(s, t, level)`` from a packed atlas.

    Two bilinear atlas reads (Blender's Linear with Extend) at the slices
    around ``level - 0.5`` mixed by the fractional slice, exactly the
    lookups of the PPDM shader. ``level`` in slices (0 = deepest, D = top),
    clamped to the slice centres. ``atlas`` (rows, cols) file order.
    Returns float64 of the broadcast shape, in normalised units (voxels / D).
    """
    d = layout["slices"]
    f = np.clip(np.asarray(level, dtype=np.float64) - 0.5, 0.0, d - 1.0)
    k0 = np.minimum(np.floor(f), max(d - 2, 0))
    frac = f - k0
    u0, v0 = atlas_coordinates(s, t, k0, layout)
    a = sample_bilinear(atlas, u0, v0, wrap="clamp")
    if d == 1:
        return a
    u1, v1 = atlas_coordinates(s, t, k0 + 1, layout)
    b = sample_bilinear(atlas, u1, v1, wrap="clamp")
    return a * (1.0 - frac) + b * frac


def gather_quads(atlas):
    """RGBA "gather" packing of an atlas for exact bilinear lookups with one read.

    Each texel holds its own value and those of its right, upper and
    upper-right neighbours (Blender's bottom-up texel order): a single
    Closest read at the texel below-left of a lookup point gives all four
    corners of the bilinear footprint, which the shader mixes itself (a GPU
    Linear read of the atlas would be mipmapped across slices in Eevee).
    Edges repeat the last row / column (never read by the PPDM shader,
    whose footprints stay inside a tile and its border).

    atlas (h, w) file order -> float32 (h, w, 4) file order:
    R = value, G = right, B = above, A = above-right.
    """
    a = np.asarray(atlas, dtype=np.float32)
    right = np.concatenate([a[:, 1:], a[:, -1:]], axis=1)
    # "Above" is the previous row of the file.
    up = np.concatenate([a[:1], a[:-1]], axis=0)
    up_right = np.concatenate([right[:1], right[:-1]], axis=0)
    return np.stack([a, right, up, up_right], axis=2)


def sample_gathered(quads, layout, s, t, level):
    """:func:`sample_atlas` computed from a gathered atlas the way the shader reads it.

    quads (h, w, 4) from :func:`gather_quads`; returns float64 like sample_atlas.
    """
    b = layout["border"]
    w, h, d = layout["tile_width"], layout["tile_height"], layout["slices"]
    s, t = _tile_coordinates(s, t, layout)
    f = np.clip(np.asarray(level, dtype=np.float64) - 0.5, 0.0, d - 1.0)
    k0 = np.minimum(np.floor(f), max(d - 2, 0))
    frac = f - k0
    x = b + s * w - 0.5
    y = b + t * h - 0.5  # bottom-up texel coordinate inside the tile
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = x - x0
    fy = y - y0
    rows = h + 2 * b - 1 - y0.astype(np.int64)  # file row of texel y0
    tw = w + 2 * b

    def read(k):
        q = quads[rows, (k * tw + x0).astype(np.int64)].astype(np.float64)
        bottom = q[..., 0] * (1 - fx) + q[..., 1] * fx
        top = q[..., 2] * (1 - fx) + q[..., 3] * fx
        return bottom * (1 - fy) + top * fy

    a = read(k0)
    if d == 1:
        return a
    return a * (1 - frac) + read(k0 + 1) * frac


# --------------------------------------------------------------------------
# Cone step mapping (Dummer 2006): cone ratios of a height map
# --------------------------------------------------------------------------

def cone_ratios(height, radius=32, wrap="repeat", former=False):
    """Conservative cone ratio of every texel (J. Dummer, "Cone Step Mapping", 2006).

    The cone with its apex on the relief at texel ``p``, opening upward with
    ratio ``c`` (texels of horizontal distance per unit of height h), holds no
    texel of the map: ``c(p) = min |q - p| / (h(q) - h(p))`` over the texels
    ``q`` higher than ``p``. Texels farther than ``radius`` are not visited;
    the ratio is capped at ``radius`` instead, which keeps the cone
    conservative (a farther texel is more than ``radius`` away and at most
    1 higher).

    Computed as ``1 / max(1 / radius, max_q (h(q) - h(p)) / |q - p|)``, the
    steepest rise seen from ``p``: three in-place passes per offset of the window
    over blocks of rows small enough to stay in the cache, handed to worker
    threads (core/parallel.py). ``former=True``: the former whole-map passes of
    ``|q - p| / (h(q) - h(p))`` (for the benchmark and the tests; the same ratios).

    height (rows, cols) in [0, 1], file order; wrap 'repeat' or 'clamp'.
    Returns float32 (rows, cols), in [1 / sqrt(2) ... radius] where a higher
    texel exists nearby.
    """
    h = np.asarray(height, dtype=np.float64)
    if h.ndim != 2 or h.size == 0:
        raise InvalidImageError(f"height map must be 2D and non-empty, got shape {h.shape}")
    rows, cols = h.shape
    r = int(radius)
    if r < 1:
        raise BumpKitError(f"cone radius must be at least 1 texel, got {radius}")
    mode = {"repeat": "wrap", "clamp": "edge"}.get(wrap)
    if mode is None:
        raise BumpKitError(f"unknown wrap mode {wrap!r}; use 'repeat' or 'clamp'")
    padded = np.pad(h, r, mode=mode)
    offsets = [(dy, dx, math.sqrt(dy * dy + dx * dx)) for dy in range(-r, r + 1) for dx in range(-r, r + 1)
               if 0 < dy * dy + dx * dx <= r * r]
    if former:
        return _former_cone_ratios(h, padded, r, offsets)
    rise = np.full(h.shape, 1.0 / r)
    # About 256 KiB of float64 a block: the block, its rise and one temporary stay in the cache.
    step = max(1, (1 << 15) // cols)

    def block(r0):
        r1 = min(r0 + step, rows)
        here, best = h[r0:r1], rise[r0:r1]
        tmp = np.empty_like(here)
        for dy, dx, d in offsets:
            np.subtract(padded[r + dy + r0:r + dy + r1, r + dx:r + dx + cols], here, out=tmp)
            tmp *= 1.0 / d
            np.maximum(best, tmp, out=best)

    in_blocks(block, range(0, rows, step))
    return (1.0 / rise).astype(np.float32)


def _former_cone_ratios(h, padded, r, offsets):
    rows, cols = h.shape
    best = np.full(h.shape, float(r))
    for dy, dx, d in offsets:
        dh = padded[r + dy:r + dy + rows, r + dx:r + dx + cols] - h
        with np.errstate(divide="ignore"):
            ratio = np.where(dh > 0.0, d / np.where(dh > 0.0, dh, 1.0), np.inf)
        np.minimum(best, ratio, out=best)
    return best.astype(np.float32)
