# SPDX-License-Identifier: GPL-3.0-or-later
"""Height maps to normal maps and hybrid maps, as docs/conventions.md defines them.

Arrays are in file row order (row 0 = top of the image, ``t = 1``), so the
texel "above" (``t + 1``) is the *previous* row. Nothing here flips rows.

Slopes are per texel (one texel step = 1), so one strength ``k`` means the same
slope for every method:

- forward: ``b_s = h[s+1] - h[s]``, ``b_t = h[t+1] - h[t]``
- central: ``b_s = (h[s+1] - h[s-1]) / 2``, likewise ``b_t``
- sobel:   3x3 Sobel (1, 2, 1 smoothing) divided by 8
- scharr:  3x3 Scharr (3, 10, 3 smoothing) divided by 32

The normal is ``n = normalize(-k * b_s, -k * b_t, 1)`` (``invert`` flips both
slopes); ``directx`` stores ``-n_y``. Integer files store ``(n + 1) / 2``
rounded to the nearest code; float files store ``n`` as it is.

The bake runs in blocks of rows (64 Ki texels), writing each block straight
into the preallocated output, so that peak memory is the output plus the
input plus a few small block buffers per thread. Large maps are split into
stripes of whole blocks, one thread per core (numpy releases the GIL in its
loops; the result does not depend on it). Per block, forward and central
differences are read straight from the height (no padded copy); the
strength, the sign and the encoding's scale are folded into the
normalisation, ``q = +-half / |(d_s, d_t, 1/a)|``; the last multiply of each
channel writes into its slot of an interleaved block, and one offset-and-cast
pass turns the block into codes. Measured in bench/bench_normal.py: the
passes left are about as few as numpy allows, and the compute step stays
several times a plain copy of the output (see BENCHMARKS.md).

If the normal is computed in float32, a 16-bit code can be one off the
exactly rounded value where that value lies within ~0.005 code of a rounding
boundary (about 0.3 % of random texels), so 16-bit bakes compute their blocks
in float64 by default (``exact``; differences of float32 heights are exact
there); 8-bit codes are practically never affected. Height codes of hybrid
maps are rounded in float64 and are exact.
"""

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .errors import BumpKitError, InvalidImageError, check_choice

METHODS = ("forward", "central", "sobel", "scharr")
WRAPS = ("repeat", "clamp")
CONVENTIONS = ("opengl", "directx")
HYBRIDS = ("none", "alpha", "blue")
BITS = (8, 16, 32)

# Texels per block: 16 rows of a 4096 map; measured best of 2 to 64 rows (fewer
# rows pay numpy's per-call overhead more often than they gain from the cache).
_BLOCK_TEXELS = 1 << 16
# Threads for large maps (one per core, capped), and the size from which they pay.
_MAX_THREADS = 4
_THREAD_TEXELS = 1 << 20


def _stripes(h, rows, w):
    """Row ranges ``[(start, end), ...]`` for the worker threads: whole blocks,
    one stripe per core (at most ``_MAX_THREADS``), one stripe for small maps."""
    workers = min(_MAX_THREADS, os.cpu_count() or 1)
    if h * w < _THREAD_TEXELS or workers < 2:
        return [(0, h)]
    nblocks = -(-h // rows)
    workers = min(workers, nblocks)
    cuts = [(nblocks * i // workers) * rows for i in range(workers)] + [h]
    return [(cuts[i], min(h, cuts[i + 1])) for i in range(workers) if cuts[i] < min(h, cuts[i + 1])]


def strength_from_physical(height_scale, texel_size):
    """Strength ``k = H / texel_size`` that makes the map match the Displace modifier.

    Parameters
    ----------
    height_scale : float
        H, object units for a height difference of 1.
    texel_size : float
        Object units that one texel spans (> 0).
    """
    height_scale = float(height_scale)
    texel_size = float(texel_size)
    if not np.isfinite(height_scale) or not np.isfinite(texel_size) or texel_size <= 0.0:
        raise BumpKitError(
            f"texel size must be a positive finite number (got {texel_size}); "
            f"height scale must be finite (got {height_scale})"
        )
    return height_scale / texel_size


def check_options(method, wrap, convention, hybrid, bits):
    """Raise BumpKitError naming the first unknown option value."""
    for value, allowed, what in ((method, METHODS, "method"), (wrap, WRAPS, "wrap"),
                                 (convention, CONVENTIONS, "convention"), (hybrid, HYBRIDS, "hybrid mode")):
        check_choice(value, allowed, what)
    if bits not in BITS:
        raise BumpKitError(f"unsupported bit depth {bits}; use 8, 16 or 32 (float)")


#: How far a float height may stray from [0, 1] (filtering, rounding) before :func:`range_note` speaks.
RANGE_SLACK = 1e-4


def outside_unit_range(lo, hi):
    """Whether heights ``lo .. hi`` leave [0, 1] by more than RANGE_SLACK."""
    return float(lo) < -RANGE_SLACK or float(hi) > 1.0 + RANGE_SLACK


def range_note(lo, hi, height_scale, midlevel, what="the height"):
    """None when heights ``lo .. hi`` lie in [0, 1] (within RANGE_SLACK), else what the marching
    techniques do with the rest and the settings that show the same surface within [0, 1].

    They march the slab between heights 0 and 1 (conventions.md) and cut the relief outside it,
    where the Displace modifier shows it all. The surface ``(h - m) H`` is unchanged by
    ``h' = (h - lo) / (hi - lo)`` with ``H' = H (hi - lo)`` and ``m' = (m - lo) / (hi - lo)``.
    """
    if not outside_unit_range(lo, hi):
        return None
    lo, hi = float(lo), float(hi)
    span = hi - lo
    return (f"{what} runs from {lo:.4g} to {hi:.4g}, outside [0, 1]: the marching techniques march "
            "heights 0 to 1 only and cut the rest (the Displace modifier shows all of it). For the same "
            f"surface, rescale the image to (h {'-' if lo >= 0 else '+'} {abs(lo):.4g}) / {span:.4g} and set Height Scale "
            f"{height_scale * span:.4g} and Midlevel {(midlevel - lo) / span:.4g}")


def finite_height(height):
    """``height`` as an array, checked: (H, W), non-empty, every texel finite (any dtype kept)."""
    height = np.asarray(height)
    if height.ndim != 2 or 0 in height.shape:
        raise InvalidImageError(f"height must be a non-empty (H, W) array, got shape {height.shape}")
    if not np.all(np.isfinite(height)):
        raise InvalidImageError(f"height has {int(np.count_nonzero(~np.isfinite(height)))} texel(s) "
                                "that are not finite")
    return height


def _check_height(height):
    height = np.asarray(height)
    if height.ndim != 2 or height.shape[0] == 0 or height.shape[1] == 0:
        raise InvalidImageError(f"height must be a non-empty (H, W) array, got shape {height.shape}")
    if not np.issubdtype(height.dtype, np.floating):
        height = height.astype(np.float32)
    # One pass without a temporary: the sum is finite when every texel is
    # (a huge but finite map may overflow it; then the exact count decides).
    if not np.isfinite(np.sum(height, dtype=np.float32)):
        bad = int(np.count_nonzero(~np.isfinite(height)))
        if bad:
            raise InvalidImageError(f"height has {bad} texel(s) that are not finite")
    return height


def _padded_rows(height, r0, r1, wrap, scale, buf):
    """Rows ``r0 - 1 .. r1`` of ``height`` times ``scale``, padded by one column each side.

    ``buf`` is a float32 ``(>= r1 - r0 + 2, W + 2)`` scratch array; returns the
    view ``(r1 - r0 + 2, W + 2)`` of it that was filled.
    """
    h, w = height.shape
    n = r1 - r0 + 2
    block = buf[:n]
    inner = block[:, 1:w + 1]
    # dtype: a float32 height times a scalar would multiply in float32 (and
    # only then widen), which broke the exact rounding of float64 blocks.
    if r0 >= 1 and r1 < h:
        np.multiply(height[r0 - 1:r1 + 1], scale, out=inner, dtype=buf.dtype)
    else:
        rows = np.arange(r0 - 1, r1 + 1)
        rows = np.mod(rows, h) if wrap == "repeat" else np.clip(rows, 0, h - 1)
        np.multiply(height[rows], scale, out=inner, dtype=buf.dtype)
    if wrap == "repeat":
        block[:, 0] = block[:, w]
        block[:, w + 1] = block[:, 1]
    else:
        block[:, 0] = block[:, 1]
        block[:, w + 1] = block[:, w]
    return block


def _gradient(g, method, gx, gy, tmp):
    """Per-texel slopes of a padded block ``g`` (already scaled), into ``gx``, ``gy``.

    ``g`` is ``(n + 2, W + 2)``; ``gx``, ``gy`` are ``(n, W)``; ``tmp`` is scratch
    of at least ``(n + 2, W)``. ``gx`` is the slope toward ``s + 1`` (next
    column), ``gy`` toward ``t + 1`` (previous row).
    """
    if method == "forward":
        np.subtract(g[1:-1, 2:], g[1:-1, 1:-1], out=gx)
        np.subtract(g[:-2, 1:-1], g[1:-1, 1:-1], out=gy)
    elif method == "central":
        # The 1/2 is folded into the scale of g.
        np.subtract(g[1:-1, 2:], g[1:-1, :-2], out=gx)
        np.subtract(g[:-2, 1:-1], g[2:, 1:-1], out=gy)
    else:
        # Separable: difference across, smoothing (1, c, 1) along; the
        # normalisation (8 or 32) is folded into the scale of g.
        c = 2.0 if method == "sobel" else 10.0 / 3.0
        n = gx.shape[0]
        w = gx.shape[1]
        d = np.subtract(g[:, 2:], g[:, :-2], out=tmp[:n + 2, :w])
        np.multiply(d[1:-1], c, out=gx)
        gx += d[:-2]
        gx += d[2:]
        # Previous row minus next row: t + 1 is the row above.
        e = np.subtract(g[:-2, :], g[2:, :], out=tmp[:n, :w + 2])
        np.multiply(e[:, 1:-1], c, out=gy)
        gy += e[:, :-2]
        gy += e[:, 2:]


def _method_scale(method):
    return {"forward": 1.0, "central": 0.5, "sobel": 1.0 / 8.0, "scharr": 3.0 / 32.0}[method]


def normals_from_height(height, strength=1.0, method="central", wrap="repeat", invert=False,
                        convention="opengl"):
    """Unit normals ``(H, W, 3)`` float32 of a height map (no encoding).

    Parameters
    ----------
    height : ndarray (H, W) float, file row order
    strength : float, k
    method : "forward" | "central" | "sobel" | "scharr"
    wrap : "repeat" | "clamp"
    invert : bool, flip both slopes (depth maps)
    convention : "opengl" | "directx" (directx negates n_y)
    """
    return bake_normal_map(height, strength=strength, method=method, wrap=wrap, invert=invert,
                           convention=convention, hybrid="none", bits=32)


def slopes(height, method="central", wrap="repeat"):
    """Per-texel slopes ``(b_s, b_t)``, each float32 ``(H, W)``, as conventions.md defines them."""
    height = _check_height(height)
    check_options(method, wrap, "opengl", "none", 32)
    h, w = height.shape
    buf = np.empty((h + 2, w + 2), np.float32)
    g = _padded_rows(height, 0, h, wrap, np.float32(_method_scale(method)), buf)
    gx = np.empty((h, w), np.float32)
    gy = np.empty((h, w), np.float32)
    tmp = np.empty((h + 2, w + 2), np.float32)
    _gradient(g, method, gx, gy, tmp)
    return gx, gy


def output_channels(hybrid):
    """Channels of a baked map: 3 for a normal map or a 'blue' hybrid, 4 for 'alpha'."""
    return 4 if hybrid == "alpha" else 3


def _neighbour_rows(src, r0, r1, wrap):
    """Rows ``r0 - 1 .. r1`` of ``src`` ``(H, W)``, wrapped or clamped at the edges.

    Returns ``(above, middle, below)``, each ``(r1 - r0, W)``: views of ``src``
    inside the image, small gathered copies for a block at the top or bottom
    edge. "Above" (``t + 1``) is the previous row of the file.
    """
    h = src.shape[0]
    mid = src[r0:r1]
    if r0 >= 1 and r1 < h:
        return src[r0 - 1:r1 - 1], mid, src[r0 + 1:r1 + 1]
    up = np.arange(r0 - 1, r1 - 1)
    down = np.arange(r0 + 1, r1 + 1)
    if wrap == "repeat":
        up, down = np.mod(up, h), np.mod(down, h)
    else:
        up, down = np.clip(up, 0, h - 1), np.clip(down, 0, h - 1)
    return src[up], mid, src[down]


def _direct_slopes(up, mid, down, method, wrap, gx, gy, flip_t=False):
    """Unscaled differences of a block of rows, W >= 3, into ``gx``, ``gy``.

    ``up``, ``mid``, ``down`` are the rows above, at and below the block,
    each ``(n, W)`` with C-contiguous rows (``mid`` wholly contiguous);
    ``gx``, ``gy`` are contiguous ``(n, W)``. Central: ``h[s+1] - h[s-1]`` and
    ``h[t+1] - h[t-1]``; forward: ``h[s+1] - h[s]`` and ``h[t+1] - h[t]``,
    read straight from the rows without a padded copy. ``flip_t`` negates
    ``gy`` (DirectX's green) at no cost.
    """
    # Across: one pass over the block flattened (rows are adjacent in memory),
    # which is wrong only in the first and last column; those are redone below.
    flat = mid.reshape(-1)
    gxf = gx.reshape(-1)
    if method == "central":
        np.subtract(*((down, up) if flip_t else (up, down)), out=gy)
        np.subtract(flat[2:], flat[:-2], out=gxf[1:-1])
        left = mid[:, -1] if wrap == "repeat" else mid[:, 0]
        right = mid[:, 0] if wrap == "repeat" else mid[:, -1]
        np.subtract(mid[:, 1], left, out=gx[:, 0])
        np.subtract(right, mid[:, -2], out=gx[:, -1])
    else:
        np.subtract(*((mid, up) if flip_t else (up, mid)), out=gy)
        np.subtract(flat[1:], flat[:-1], out=gxf[:-1])
        if wrap == "repeat":
            np.subtract(mid[:, 0], mid[:, -1], out=gx[:, -1])
        else:
            gx[:, -1] = 0.0


def _output_codes(out, h, w, nch, bits):
    """The output array (allocated or checked) and the code mapping: code = n * half + offset."""
    dtype = {8: np.uint8, 16: np.uint16, 32: np.float32}[bits]
    if out is None:
        out = np.empty((h, w, nch), dtype)
    elif out.shape != (h, w, nch) or out.dtype != dtype:
        raise BumpKitError(f"output array must be {(h, w, nch)} {np.dtype(dtype)}")
    if bits == 32:
        return out, 1.0, 0.0
    top = 255.0 if bits == 8 else 65535.0
    # code = floor((n + 1) / 2 * top + 0.5) = floor(n * top/2 + top/2 + 0.5); the
    # values are never negative, so truncation in the cast is the floor.
    return out, top / 2.0, top / 2.0 + 0.5


def _slope_plan(method, w, a, half, bits, exact):
    """``(direct, u, qnum, block float type)`` for the slope factor ``a`` (see below)."""
    # float32 blocks are fast, but would put about 0.3 % of 16-bit codes one
    # off the nearest; float64 blocks make them exact.
    ft = np.float64 if (bits == 16 and exact) else np.float32
    # a * (unscaled difference) is the unnormalised normal's x and y. The
    # direct path (forward, central) reads the height itself and never scales it:
    # normalize(a dx, a dy, 1) = sign(a) (dx, dy, u) / |(dx, dy, u)| with u = 1 / a.
    # Otherwise (Sobel, Scharr, maps under 3 texels wide, extreme strengths)
    # the rows are copied scaled by a into a padded block and u = 1.
    u = 1.0 / a if a != 0.0 else np.inf
    # u^2 must stay well inside float32's range (Python floats: no overflow warning).
    direct = method in ("forward", "central") and w >= 3 and 1e-30 < u * u < 1e30
    if direct:
        return True, u, np.copysign(half, a), ft
    if abs(a) > 1e15:
        # Scaled slopes this steep would overflow float32 when squared.
        ft = np.float64
    return False, 1.0, half, ft


def bake_normal_map(height, strength=1.0, method="central", wrap="repeat", invert=False,
                    convention="opengl", hybrid="none", bits=8, out=None, block_rows=None,
                    exact=True):
    """Normal map or hybrid map of a height map, encoded for storage.

    Parameters
    ----------
    height : ndarray (H, W) float in [0, 1] (any finite float is accepted), file row order
    strength : float
        k in ``n = normalize(-k b_s, -k b_t, 1)``; see :func:`strength_from_physical`.
    method, wrap, invert, convention : see the module docstring.
    hybrid : "none" | "alpha" | "blue"
        ``alpha``: RGB normal, A height. ``blue``: R, G = n_x, n_y; B = height.
    bits : 8 | 16 | 32
        8 / 16: uint8 / uint16 codes of ``(n + 1) / 2`` (and of h, clipped to
        [0, 1]) rounded to the nearest code; 32: float32 with ``n`` as is.
    out : optional preallocated output of the right shape and dtype.
    block_rows : rows per block (default: about 64 Ki texels per block).
    exact : for 16-bit codes, compute the blocks in float64 so that every code
        is the nearest one (float32 leaves ~0.3 % of them one off).

    Returns
    -------
    ndarray (H, W, 3 or 4), uint8, uint16 or float32, file row order.
    """
    check_options(method, wrap, convention, hybrid, bits)
    height = _check_height(height)
    strength = float(strength)
    if not np.isfinite(strength):
        raise BumpKitError(f"strength must be finite (got {strength})")
    h, w = height.shape
    nch = output_channels(hybrid)
    out, half, offset = _output_codes(out, h, w, nch, bits)
    a = (1.0 if invert else -1.0) * strength * _method_scale(method)
    direct, u, qnum, ft = _slope_plan(method, w, a, half, bits, exact)
    if direct:
        height = np.ascontiguousarray(height)

    rows = block_rows or max(1, _BLOCK_TEXELS // max(w, 1))
    rows = int(min(rows, h))
    u2 = ft(u * u)
    qnum = ft(qnum)
    uf = ft(u)
    off = ft(offset)
    hc = 2 if hybrid == "blue" else (3 if hybrid == "alpha" else None)
    flip_t = convention == "directx"

    def stripe(s0, s1):
        # Each worker has its own block buffers and writes only rows s0 .. s1.
        gx_b = np.empty((rows, w), ft)
        gy_b = np.empty((rows, w), ft)
        q_b = np.empty((rows, w), ft)
        t_b = np.empty((rows, w), ft)
        cvt = np.empty((rows + 2, w), ft) if direct and height.dtype != ft else None
        if not direct:
            buf = np.empty((rows + 2, w + 2), ft)
            tmp = np.empty((rows + 2, w + 2), ft)
        # zeros: the height channel of a hybrid is written after the cast and
        # must not hold garbage (NaN) when cast.
        f_b = np.zeros((rows, w, nch), ft) if bits != 32 else None
        for r0 in range(s0, s1, rows):
            r1 = min(s1, r0 + rows)
            n = r1 - r0
            gx, gy, q, t = gx_b[:n], gy_b[:n], q_b[:n], t_b[:n]
            if direct and cvt is None:
                _direct_slopes(*_neighbour_rows(height, r0, r1, wrap), method, wrap, gx, gy, flip_t)
            elif direct:
                # float64 blocks: one converting copy of the rows r0 - 1 .. r1
                # (differences of float32 heights are then exact), cheaper than
                # ufuncs that cast their float32 inputs on the fly.
                blk = cvt[:n + 2]
                if r0 >= 1 and r1 < h:
                    np.copyto(blk, height[r0 - 1:r1 + 1])
                else:
                    idx = np.arange(r0 - 1, r1 + 1)
                    idx = np.mod(idx, h) if wrap == "repeat" else np.clip(idx, 0, h - 1)
                    np.copyto(blk, height[idx])
                _direct_slopes(blk[:-2], blk[1:-1], blk[2:], method, wrap, gx, gy, flip_t)
            else:
                g = _padded_rows(height, r0, r1, wrap, ft(a), buf)
                _gradient(g, method, gx, gy, tmp)
                if flip_t:
                    np.negative(gy, out=gy)
            # q = +-half / |(gx, gy, u)|: the encoding's scale and the sign
            # folded into the normalisation.
            np.square(gx, out=q)
            np.square(gy, out=t)
            q += t
            q += u2
            np.sqrt(q, out=q)
            np.divide(qnum, q, out=q)
            # The last multiply of each channel writes straight into its
            # strided slot of an interleaved block (the interleave costs about
            # as much as a pass, and this way it rides on one); then a single
            # contiguous offset-and-cast pass writes the block of codes.
            dst = out[r0:r1] if bits == 32 else f_b[:n]
            np.multiply(gx, q, out=dst[:, :, 0])
            np.multiply(gy, q, out=dst[:, :, 1])
            if hybrid != "blue":
                np.multiply(q, uf, out=dst[:, :, 2])
            if bits != 32:
                np.add(dst, off, out=out[r0:r1], casting="unsafe")
            if hc is None:
                continue
            if bits == 32:
                out[r0:r1, :, hc] = height[r0:r1]
            else:
                # Height codes in float64: h = code / top from a file comes back
                # as exactly that code, and rounding is to the nearest code.
                hcodes = np.clip(height[r0:r1], 0.0, 1.0).astype(np.float64)
                hcodes *= 2.0 * half
                hcodes += 0.5
                np.copyto(out[r0:r1, :, hc], hcodes, casting="unsafe")

    # numpy releases the GIL inside its loops, so stripes of rows run in
    # parallel threads on a multi-core machine (no effect on the result).
    stripes = _stripes(h, rows, w)
    if len(stripes) == 1:
        stripe(*stripes[0])
    else:
        with ThreadPoolExecutor(len(stripes)) as pool:
            for done in [pool.submit(stripe, *s) for s in stripes]:
                done.result()
    return out


def _to_unit(pixels, biased):
    """Integer codes or floats to floats; ``biased`` says whether values are (n + 1) / 2."""
    pixels = np.asarray(pixels)
    if pixels.ndim != 3 or pixels.shape[2] < 3:
        raise InvalidImageError(f"a normal map needs (H, W, >=3) pixels, got shape {pixels.shape}")
    if pixels.dtype == np.uint8:
        values, default = pixels.astype(np.float32) / np.float32(255.0), True
    elif pixels.dtype == np.uint16:
        values, default = pixels.astype(np.float32) / np.float32(65535.0), True
    elif np.issubdtype(pixels.dtype, np.floating):
        values, default = pixels.astype(np.float32), False
    else:
        raise InvalidImageError(f"unsupported pixel type {pixels.dtype}")
    return values, (default if biased is None else bool(biased))


def _signed(values, count, biased, convention):
    """The first ``count`` channels of ``values`` as signed components (OpenGL orientation), a new array."""
    n = values[:, :, :count].copy()
    if biased:
        n *= 2.0
        n -= 1.0
    if convention == "directx":
        n[:, :, 1] *= -1.0
    return n


def decode_normal_map(pixels, convention="opengl", biased=None, normalize=True):
    """Normals ``(H, W, 3)`` float32 (OpenGL orientation) from stored pixels.

    Parameters
    ----------
    pixels : ndarray (H, W, C>=3), uint8 / uint16 codes or float
    convention : the convention the map was stored in ("directx" negates G back).
    biased : None: integer codes are ``(n + 1) / 2``, floats are ``n``;
        True / False forces it (a Blender image gives floats in [0, 1]: True).
    normalize : renormalise (undoes quantisation's length error).
    """
    values, biased = _to_unit(pixels, biased)
    n = _signed(values, 3, biased, convention)
    if normalize:
        length = np.sqrt(np.einsum("ijk,ijk->ij", n, n))
        n /= np.maximum(length, np.float32(1e-12))[:, :, None]
    return n


def decode_hybrid(pixels, mode="alpha", convention="opengl", biased=None):
    """``(normal (H, W, 3) float32, height (H, W) float32)`` of a hybrid map.

    ``alpha``: RGB normal, A height. ``blue``: R, G = n_x, n_y, B = height and
    ``n_z = sqrt(1 - n_x^2 - n_y^2)`` (clamped at 0). Integer heights are
    codes / max; float heights as stored.
    """
    values, biased = _to_unit(pixels, biased)
    if mode == "alpha":
        if values.shape[2] < 4:
            raise InvalidImageError("an 'alpha' hybrid map needs 4 channels")
        normal = decode_normal_map(values, convention, biased=biased)
        return normal, np.ascontiguousarray(values[:, :, 3])
    if mode != "blue":
        raise BumpKitError(f"unknown hybrid mode {mode!r}; use 'alpha' or 'blue'")
    xy = _signed(values, 2, biased, convention)
    nz = np.sqrt(np.maximum(0.0, 1.0 - xy[:, :, 0] ** 2 - xy[:, :, 1] ** 2))
    normal = np.concatenate([xy, nz[:, :, None]], axis=2).astype(np.float32)
    return normal, np.ascontiguousarray(values[:, :, 2])
