# SPDX-License-Identifier: GPL-3.0-or-later
"""Ambient occlusion of a height field, horizon based and multi-scale.

The relief is the surface ``z = H h`` over texels of ``texel_size`` object
units (``H`` = height scale). The ambient occlusion of a texel is the
cosine-weighted fraction of the hemisphere around the relief's normal that
is not blocked by the relief within ``radius`` object units:

    AO(p) = (1 / pi) * integral over the hemisphere of V(p, w) max(0, n . w) dw,

1 fully open, 0 closed. It is the quantity Cycles bakes as AO: rays drawn
cosine-weighted about the shading normal (here the normal of the smooth-shaded
grid with one vertex per texel that the Displace modifier makes: each texel's
four quads averaged, which tilts less than central differences on rough maps), blocked by geometry closer than the
world's AO distance (``world.light_settings.distance`` = ``radius``).

In a height field everything below the horizon is blocked, so the integral
splits into slices through the vertical (Jimenez et al. 2016, "Practical
real-time strategies for accurate indirect occlusion"): for a slice at
azimuth ``phi`` with horizon angles ``h1 <= 0 <= h2`` from the zenith, the
normal projected into the slice (length ``|n_p|``, angle ``g`` from the
zenith) gives the exact cosine-weighted slice integral

    a = |n_p| / 4 * sum over i of (-cos(2 h_i - g) + cos g + 2 h_i sin g),

with ``h_i`` clipped to ``g +- pi/2`` (the normal's hemisphere), and AO is the
mean of ``a`` over ``directions / 2`` slices (each slice covers two opposite
directions).

The horizon in a direction is the largest elevation tangent ``(z(p + r d) - z(p)) / r``
of the samples, each capped at ``sqrt(R^2 - r^2) / r``: a ray at elevation ``e``
reaches the sample's column at distance ``r / cos(e)``, so a tall occluder
blocks only the rays that meet it within the radius, as in Cycles. The
samples are at half a texel, every texel up to 4 texels, then spaced 30 % apart up to the
radius; a sample spaced ``s`` texels from the previous one reads the
relief's maximum over a window of ``2^L`` texels (``2^L <= s``) centred on it,
so that a thin ridge between two far samples still blocks (a max pyramid kept
at full resolution, so that every read is a shifted view of one padded array,
bilinear between texels). The cost grows with the logarithm of the radius.
The relief itself (level 0) is read on the Displace grid's triangles (each
texel quad split from (row + 1, col) to (row, col + 1), as core/exact.py).

A texel is the mean over its footprint (:data:`FOOTPRINT`, the centres of
its four quarters), each point with the smooth normal mixed there and its
own horizon: Cycles' bake jitters every sample over the texel (the texel
centre's barycentric coordinates, mirrored back into its triangle), so a
baked texel is an area average, not the value at the vertex (measured
against 1024-sample bakes, 48^2: +3 to +5 dB on smooth, scanned-like and
per-texel noise relief over the vertex alone). The four points share the
slices (point j takes every fourth), so the cost is that of one point.
Edges: ``repeat`` (the relief tiles) or ``clamp`` (the edge texel extends).
Row blocks run on the machine's cores (core/parallel.py).
"""

import math

import numpy as np

from .errors import BumpKitError
from .heightmap import finite_height
from .parallel import in_blocks

WRAPS = ("repeat", "clamp")
DEFAULT_RADIUS_TEXELS = 16.0
_DENSE = 4        # every texel up to this distance
_GROWTH = 1.3     # then each sample 30 % farther than the last
_BLOCK_TEXELS = 1 << 15
# Where a texel is evaluated, in texels from its centre (rows, columns): the
# centres of its four quarters. Cycles' bake jitters each sample over the
# texel (the barycentric coordinates of the texel centre, mirrored back into
# its triangle), so a baked texel is the occlusion averaged over its area.
FOOTPRINT = ((-0.25, -0.25), (-0.25, 0.25), (0.25, -0.25), (0.25, 0.25))


def sample_distances(radius_texels, dense=_DENSE, spacing=1.0):
    """``(distances, levels)``: the horizon samples in texels and their pyramid levels (half a
    texel, then every ``spacing`` texels up to ``dense``, then 30 % apart)."""
    r_max = float(radius_texels)
    near = {0.5} | {spacing * k for k in range(1, int(round(dense / spacing)) + 1)}
    dist = [float(r) for r in sorted(near) if r < r_max]
    while dist and dist[-1] * _GROWTH < r_max:
        dist.append(dist[-1] * _GROWTH)
    dist.append(r_max)
    levels, prev = [], 0.0
    for r in dist:
        levels.append(max(0, int(math.floor(math.log2(max(1.0, r - prev))))))
        prev = r
    return dist, levels


def window_maxima(z, levels, margin, wrap="repeat"):
    """``[m_0, m_1, ...]``: ``m_L[j]`` is the maximum of the padded relief over the
    ``2^L x 2^L`` window starting at padded index ``j`` (``m_0`` the padded relief).

    The relief is padded by ``margin`` texels on every side (periodically for
    repeat, by the edge texel for clamp), so that every read below is a view.
    A level is the level below maxed with itself shifted by half its window
    (van Herk's doubling), per axis.
    """
    base = np.pad(np.asarray(z, np.float32), margin, mode="wrap" if wrap == "repeat" else "edge")
    out = [base]
    for level in range(1, levels + 1):
        s = 1 << (level - 1)
        m = out[-1]
        m = np.maximum(m[:, :-s], m[:, s:])
        m = np.maximum(m[:-s, :], m[s:, :])
        out.append(m)
    return out


def _shifted(maxima, level, rows, w, margin, dy, dx, flips=None):
    """The level-``level`` maxima read bilinearly at the window centred on
    (row + dy, col + dx) of every texel of the rows ``rows = (start, end)``: four
    views of the padded map, no gathers. ``flips``: None, or the padded cells
    (bool, as ``maxima[0]``) that level 0 splits on the other diagonal
    (core/exact.Grid.flips)."""
    h = rows[1] - rows[0]
    m = maxima[level]
    half = 0.5 * ((1 << level) - 1)
    y, x = dy - half, dx - half
    iy, ix = math.floor(y), math.floor(x)
    fy, fx = np.float32(y - iy), np.float32(x - ix)
    r0, c0 = margin + iy + rows[0], margin + ix
    if level == 0:
        # The relief itself: the Displace grid's triangles (each quad split from
        # (row + 1, col) to (row, col + 1), core/exact.py), linear on the one
        # triangle that holds the offset; fx, fy are the same for every texel.
        if fx + fy <= 1.0:
            g00 = m[r0:r0 + h, c0:c0 + w]
            out = g00 + fx * (m[r0:r0 + h, c0 + 1:c0 + 1 + w] - g00)
            out += fy * (m[r0 + 1:r0 + 1 + h, c0:c0 + w] - g00)
        else:
            g11 = m[r0 + 1:r0 + 1 + h, c0 + 1:c0 + 1 + w]
            out = g11 + (np.float32(1.0) - fx) * (m[r0 + 1:r0 + 1 + h, c0:c0 + w] - g11)
            out += (np.float32(1.0) - fy) * (m[r0:r0 + h, c0 + 1:c0 + 1 + w] - g11)
        if flips is not None:
            flipped = flips[r0:r0 + h, c0:c0 + w]
            if flipped.any():
                g00 = m[r0:r0 + h, c0:c0 + w]
                g11 = m[r0 + 1:r0 + 1 + h, c0 + 1:c0 + 1 + w]
                if fx <= fy:  # the other diagonal's triangle (g00, g01, g11)
                    g01 = m[r0 + 1:r0 + 1 + h, c0:c0 + w]
                    other = g00 + fx * (g11 - g01) + fy * (g01 - g00)
                else:         # (g00, g10, g11)
                    g10 = m[r0:r0 + h, c0 + 1:c0 + 1 + w]
                    other = g00 + fx * (g10 - g00) + fy * (g11 - g10)
                out = np.where(flipped, other, out)
        return out
    return bilinear_view(m, r0, c0, h, w, fx, fy)


def bilinear_view(m, r0, c0, h, w, fx, fy):
    """``m`` (rows, columns[, channels]) read bilinearly, ``h x w`` texels from padded index (r0, c0)
    shifted by (fy, fx) in [0, 1): four views of one array, no gathers."""
    fx, fy = np.float32(fx), np.float32(fy)
    top = m[r0:r0 + h, c0:c0 + w]
    out = top + fx * (m[r0:r0 + h, c0 + 1:c0 + 1 + w] - top)
    bot = m[r0 + 1:r0 + 1 + h, c0:c0 + w]
    bot = bot + fx * (m[r0 + 1:r0 + 1 + h, c0 + 1:c0 + 1 + w] - bot)
    bot -= out
    bot *= fy
    out += bot
    return out


def relief_normals(z, wrap):
    """Relief normals ``(n_x, n_y, n_z)`` along columns and rows of the array:
    those of a smooth-shaded mesh with one vertex per texel (the Displace
    modifier's grid): each quad's normal from its two diagonals, normalised,
    and the four quads around a vertex averaged (their corner angles are near
    equal on a grid)."""
    mode = "wrap" if wrap == "repeat" else "edge"
    p = np.pad(z, 1, mode=mode)
    # Quads between texel centres (H + 1, W + 1): corners a b / c d.
    a, b, c, d = p[:-1, :-1], p[:-1, 1:], p[1:, :-1], p[1:, 1:]
    qx = 0.5 * ((b - a) + (d - c))
    qy = 0.5 * ((c - a) + (d - b))
    inv = 1.0 / np.sqrt(1.0 + qx * qx + qy * qy)
    fx, fy, fz = -qx * inv, -qy * inv, inv
    def around(f):
        return f[:-1, :-1] + f[:-1, 1:] + f[1:, :-1] + f[1:, 1:]
    nx, ny, nz = around(fx), around(fy), around(fz)
    inv = 1.0 / np.sqrt(nx * nx + ny * ny + nz * nz)
    return nx * inv, ny * inv, nz * inv


def _horizon(maxima, margin, z0, rows, phi, dist, levels, radius, origin=(0.0, 0.0), flips=None):
    """Largest elevation tangent toward azimuth ``phi`` seen from the points
    ``origin`` (row, column offsets in texels) away from the texels of the rows
    ``rows``, whose relief heights are ``z0`` (-inf where nothing is in range);
    ``flips`` as :func:`_shifted`'s."""
    best = np.full(z0.shape, -np.inf, np.float32)
    cy, cx = math.sin(phi), math.cos(phi)
    oy, ox = origin
    for r, level in zip(dist, levels):
        dz = _shifted(maxima, level, rows, z0.shape[1], margin, oy + r * cy, ox + r * cx, flips)
        dz -= z0
        dz *= np.float32(1.0 / r)
        # A ray at elevation e passes this sample at distance r / cos(e): it is
        # blocked only while that is within the radius, tan(e) <= sqrt(R^2 - r^2) / r.
        np.minimum(dz, np.float32(math.sqrt(max(radius * radius - r * r, 0.0)) / r), out=dz)
        np.maximum(best, dz, out=best)
    return best


def _normals_at(padded, margin, rows, w, oy, ox):
    """The smooth normal at (row + oy, col + ox): the vertex normals mixed bilinearly, unit length."""
    iy, ix = math.floor(oy), math.floor(ox)
    fy, fx = np.float32(oy - iy), np.float32(ox - ix)
    r0, c0 = margin + iy + rows[0], margin + ix
    h = rows[1] - rows[0]
    out = []
    for a in padded:
        top = a[r0:r0 + h, c0:c0 + w] * (1 - fx) + a[r0:r0 + h, c0 + 1:c0 + 1 + w] * fx
        bot = a[r0 + 1:r0 + 1 + h, c0:c0 + w] * (1 - fx) + a[r0 + 1:r0 + 1 + h, c0 + 1:c0 + 1 + w] * fx
        out.append(top * (1 - fy) + bot * fy)
    inv = np.float32(1.0) / np.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2])
    return out[0] * inv, out[1] * inv, out[2] * inv


def _slice_integral(h1, h2, gamma, length):
    """Cosine-weighted visible part of one slice (see the module docstring)."""
    lo = gamma - np.float32(0.5 * math.pi)
    hi = gamma + np.float32(0.5 * math.pi)
    h1 = np.clip(h1, lo, hi)
    h2 = np.clip(h2, lo, hi)
    cg = np.cos(gamma)
    sg = np.sin(gamma)
    a = -np.cos(2.0 * h1 - gamma) - np.cos(2.0 * h2 - gamma)
    a += 2.0 * cg
    a += 2.0 * (h1 + h2) * sg
    a *= 0.25 * length
    return a


def slice_setup(z, radius_texels, wrap):
    """``(distances, levels, margin, maxima, normals)`` for the horizon slices of the relief ``z``
    (texel units): the samples, the margin every read stays within, the padded window maxima and
    the padded vertex normals."""
    dist, levels = sample_distances(radius_texels)
    top = max(levels)
    margin = int(math.ceil(radius_texels)) + (1 << top) + 3
    mode = "wrap" if wrap == "repeat" else "edge"
    normals = [np.pad(a, margin, mode=mode) for a in relief_normals(z, wrap)]
    return dist, levels, margin, window_maxima(z, top, margin, wrap), normals


def check_options(height_scale, texel_size, radius, directions, wrap):
    """Raise BumpKitError naming the first bad option."""
    for name, value in (("height scale", height_scale), ("texel size", texel_size)):
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise BumpKitError(f"{name} must be a finite number (got {value})")
    if texel_size <= 0:
        raise BumpKitError(f"texel size must be positive (got {texel_size})")
    if radius is not None and (not math.isfinite(radius) or radius <= 0):
        raise BumpKitError(f"radius must be a positive finite number (got {radius})")
    if int(directions) != directions or directions < 2 or directions % 2:
        raise BumpKitError(f"directions must be an even number of at least 2 (got {directions})")
    if wrap not in WRAPS:
        raise BumpKitError(f"unknown wrap {wrap!r}; use one of {', '.join(WRAPS)}")


def ambient_occlusion(height, height_scale, texel_size, radius=None, directions=16, wrap="repeat"):
    """Ambient occlusion ``(H, W)`` float32 in [0, 1] (1 = open) of a height map.

    Parameters
    ----------
    height : ndarray (H, W) float, h in [0, 1], file row order.
    height_scale : H, object units of a height difference of 1.
    texel_size : object units one texel spans.
    radius : AO distance in object units (default 16 texels).
    directions : azimuths sampled (even; opposite pairs make one slice).
    wrap : "repeat" | "clamp".
    """
    radius = None if radius is None else float(radius)
    check_options(height_scale, texel_size, radius, directions, wrap)
    height = finite_height(height)
    r_tex = DEFAULT_RADIUS_TEXELS if radius is None else radius / float(texel_size)
    if r_tex < 1.0:
        raise BumpKitError(f"radius {radius} is under one texel ({texel_size}); nothing can occlude")
    z = (np.asarray(height, np.float32) * np.float32(height_scale / texel_size)).astype(np.float32)
    dist, levels, margin, maxima, normals = slice_setup(z, r_tex, wrap)
    total = np.zeros(z.shape, np.float32)
    slices = int(directions) // 2
    # Blocks of rows small enough that every pass of a sample stays in the
    # cache (measured 2.5x faster at 1024^2 than whole-image passes), on the
    # machine's cores.
    step = max(1, _BLOCK_TEXELS // z.shape[1])
    # The points share the slices (measured within 0.2 dB of every point taking every
    # slice, at the cost of one point): point j takes every share-th slice.
    share = math.gcd(slices, len(FOOTPRINT))
    per_point = slices // share

    def block(r0):
        rows = (r0, min(z.shape[0], r0 + step))
        w = z.shape[1]
        acc = np.zeros((rows[1] - rows[0], w), np.float32)
        for j, (oy, ox) in enumerate(FOOTPRINT):
            z0 = _shifted(maxima, 0, rows, w, margin, oy, ox)
            bx, by, bz = _normals_at(normals, margin, rows, w, oy, ox)
            for k in range(per_point):
                phi = math.pi * (k * share + (j % share) + 0.5) / slices
                up = _horizon(maxima, margin, z0, rows, phi, dist, levels, r_tex, (oy, ox))
                down = _horizon(maxima, margin, z0, rows, phi + math.pi, dist, levels, r_tex, (oy, ox))
                # Horizon angles from the zenith: +side h2 = pi/2 - elevation, -side -(pi/2 - elevation).
                h2 = np.float32(0.5 * math.pi) - np.arctan(up)
                h1 = np.arctan(down) - np.float32(0.5 * math.pi)
                nd = bx * np.float32(math.cos(phi)) + by * np.float32(math.sin(phi))
                gamma = np.arctan2(nd, bz)
                length = np.sqrt(nd * nd + bz * bz)
                acc += _slice_integral(h1, h2, gamma, length)
        total[rows[0]:rows[1]] = acc

    in_blocks(block, range(0, z.shape[0], step))
    total *= np.float32(1.0 / (per_point * len(FOOTPRINT)))
    return np.clip(total, 0.0, 1.0).astype(np.float32)
