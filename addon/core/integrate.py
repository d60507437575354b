# SPDX-License-Identifier: GPL-3.0-or-later
"""Normal maps back to heights: the least-squares inverse of :mod:`addon.core.heightmap`.

A tangent-space normal ``n`` (OpenGL orientation after decoding) gives the
per-texel slopes that bake-normal put into it, ``b_s = -n_x / (k n_z)`` and
``b_t = -n_y / (k n_z)`` (``invert`` flips both), where ``k`` is the strength
(``H / texel_size`` from physical sizes). The slopes are the output of a
known linear operator ``D`` on the height: the method's discrete derivative
(forward, central, Sobel / 8, Scharr / 32) with its edges (repeat or clamp).
The height is the least-squares solution of ``D h = b``,

    h = argmin |D_s h - b_s|^2 + |D_t h - b_t|^2,  i.e.  D^T D h = D^T b,

which exists for any slopes, integrable or not (noise, quantisation, hand
edits): the non-integrable part is simply dropped (Frankot and Chellappa
1988 for repeating maps; with free edges, the Neumann Poisson problem).

- ``repeat``: ``D`` is shift invariant on the torus, so the Fourier transform
  diagonalises ``D^T D``; the solve is one division by its transfer function
  ``|D_s(w)|^2 + |D_t(w)|^2``, exact for the operator bake-normal used.
- ``clamp``: bake-normal's clamped edge equals the half-sample symmetric
  extension of the height, on which ``D^T D`` is again shift invariant; the
  extension's cosine basis (DCT-II) diagonalises it with the same transfer
  function at ``w = pi k / N``. The slopes are extended with the matching
  symmetry (odd across the derivative, even along it), so the solve is exact
  for clamped maps too and needs no padded copy (free, Neumann, edges).

Frequencies the operator cannot see (the mean; for central differences also
the checkerboards at Nyquist, for Sobel the Nyquist row and column) are set to
zero. The DCT is computed with one real FFT per axis (Makhoul 1980).

The result is defined up to a constant. :func:`fit_height` turns it into a
height in [0, 1]: ``offset`` (default) shifts the lowest texel to 0 and keeps
the scale, so that the height baked with the same strength returns (up to its
constant); only when the range exceeds 1 is it divided by the range (the
depth then says so); ``stretch`` always maps the lowest texel to 0 and the
highest to 1. The depth ``height_scale * range`` is the relief's depth (object
units with a height scale, texels with a bare strength).
"""

import numpy as np

from .errors import BumpKitError, InvalidImageError
from .heightmap import CONVENTIONS, HYBRIDS, METHODS, WRAPS, decode_hybrid, decode_normal_map
from .parallel import in_blocks

FITS = ("offset", "stretch")
# Tikhonov damping per method, relative to the squared transfer function of
# forward differences (about w^4 near the mean, so low frequencies are
# untouched). Sobel's smoothing (1, 2, 1) is blind along the whole Nyquist row
# and column, so quantisation noise there would be amplified without bound;
# the other kernels lose only isolated frequencies and need none.
DAMPING = {"forward": 0.0, "central": 0.0, "sobel": 1e-5, "scharr": 0.0}
# Smallest n_z taken: normals at or below the horizon carry no usable slope.
_MIN_NZ = 1e-3

# Smoothing across the derivative for the 3x3 kernels: (1, c, 1) / (2 + c).
_SMOOTH = {"sobel": 2.0, "scharr": 10.0 / 3.0}


def check_options(method, wrap, convention="opengl", hybrid="none", fit="offset"):
    """Raise BumpKitError naming the first unknown option value."""
    for value, allowed, what in ((method, METHODS, "method"), (wrap, WRAPS, "wrap"),
                                 (convention, CONVENTIONS, "convention"), (hybrid, HYBRIDS, "hybrid mode"),
                                 (fit, FITS, "fit")):
        if value not in allowed:
            raise BumpKitError(f"unknown {what} {value!r}; use one of {', '.join(allowed)}")


def slopes_from_normals(normals, strength=1.0, invert=False):
    """Per-texel slopes ``(b_s, b_t)`` (float32 ``(H, W)``) of unit normals ``(H, W, 3)``.

    ``n_z`` is taken as at least 1e-3 (a normal on or below the horizon has no
    finite slope).
    """
    strength = float(strength)
    if not np.isfinite(strength) or strength == 0.0:
        raise BumpKitError(f"strength must be finite and non-zero (got {strength})")
    normals = np.asarray(normals)
    if normals.ndim != 3 or normals.shape[2] < 3 or 0 in normals.shape[:2]:
        raise InvalidImageError(f"normals must be (H, W, 3), got shape {normals.shape}")
    scale = (1.0 if invert else -1.0) / strength
    q = np.maximum(normals[:, :, 2], np.float32(_MIN_NZ), dtype=np.float32)
    np.divide(np.float32(scale), q, out=q)
    if not np.all(np.isfinite(normals[:, :, :2])):
        bad = int(np.count_nonzero(~np.isfinite(normals[:, :, :2]).all(axis=2)))
        raise InvalidImageError(f"normal map has {bad} texel(s) that are not finite")
    return normals[:, :, 0] * q, normals[:, :, 1] * q


def slopes_from_codes(codes, strength=1.0, invert=False, convention="opengl"):
    """Slopes ``(b_s, b_t)`` float32 straight from integer codes ``(H, W, >=3)``.

    The same as decoding then :func:`slopes_from_normals`, in fewer passes: a
    slope is a ratio ``-n_x / (k n_z)``, so neither the decode's scale nor the
    normalisation is needed: ``n ~ code - top / 2``. The code that holds
    ``n = 0`` (128, 32768) is read as exactly 0 in x and y, as in
    :func:`decode_normals`; ``n_z`` is taken as at least 1e-3 of unit length.
    """
    strength = float(strength)
    if not np.isfinite(strength) or strength == 0.0:
        raise BumpKitError(f"strength must be finite and non-zero (got {strength})")
    top = 255.0 if codes.dtype == np.uint8 else 65535.0
    zero = 128 if codes.dtype == np.uint8 else 32768
    half = np.float32(top / 2.0)
    q = np.subtract(codes[:, :, 2], half, dtype=np.float32)
    np.maximum(q, np.float32(_MIN_NZ * top / 2.0), out=q)
    scale = (1.0 if invert else -1.0) / strength
    np.divide(np.float32(scale), q, out=q)
    out = []
    for ch, sign in ((0, 1.0), (1, -1.0 if convention == "directx" else 1.0)):
        c = codes[:, :, ch]
        b = np.subtract(c, half, dtype=np.float32)
        b[c == zero] = 0.0
        b *= q if sign > 0 else -q
        out.append(b)
    return out[0], out[1]


def _pad(a, wrap, odd_axis, method):
    """``a`` padded by one texel each side, as the slope's extension demands.

    repeat: periodic. clamp: the half-sample symmetric extension of the height
    makes a derivative odd across ``odd_axis`` and even along the other axis;
    forward differences sit at half texels, so their reflection point is a
    sample that is zero by symmetry (the caller zeroes it) and the padding
    across is that zero.
    """
    if wrap == "repeat":
        return np.pad(a, 1, mode="wrap")
    p = np.pad(a, 1, mode="symmetric")
    if method == "forward":
        # forward s: samples at c + 1/2; the one before column 0 is the zero at -1/2.
        # forward t: h[r-1] - h[r] at r - 1/2; the one after the last row is the zero at N - 1/2.
        if odd_axis == 1:
            p[:, 0] = 0.0
        else:
            p[-1, :] = 0.0
        return p
    if odd_axis == 1:
        p[:, 0] *= -1.0
        p[:, -1] *= -1.0
    else:
        p[0, :] *= -1.0
        p[-1, :] *= -1.0
    return p


def divergence(bs, bt, method="central", wrap="repeat"):
    """``D^T b``: the adjoint of bake-normal's slope operator applied to the slopes.

    Parameters
    ----------
    bs, bt : ndarray (H, W) float, slopes toward s + 1 (next column) and
        t + 1 (previous row), as :func:`addon.core.heightmap.slopes` gives them.
    method, wrap : as bake-normal.

    Returns
    -------
    ndarray (H, W) float32.
    """
    bs = np.asarray(bs, np.float32)
    bt = np.asarray(bt, np.float32)
    if method == "forward" and wrap == "clamp":
        # The samples on the reflection points are zero for every clamped height.
        bs = bs.copy()
        bt = bt.copy()
        bs[:, -1] = 0.0
        bt[0, :] = 0.0
    p = _pad(bs, wrap, 1, method)
    q = _pad(bt, wrap, 0, method)
    if method == "forward":
        # D_s h = h[c+1] - h[c]  ->  D_s^T p = p[c-1] - p[c];
        # D_t h = h[r-1] - h[r]  ->  D_t^T q = q[r+1] - q[r].
        div = p[1:-1, :-2] - p[1:-1, 1:-1]
        div += q[2:, 1:-1]
        div -= q[1:-1, 1:-1]
        return div
    # Antisymmetric kernels: the adjoint is minus the kernel itself.
    dx = p[:, :-2] - p[:, 2:]      # -(p[c+1] - p[c-1])
    dy = q[2:, :] - q[:-2, :]      # -(q[r-1] - q[r+1])
    if method == "central":
        div = dx[1:-1]
        div += dy[:, 1:-1]
        div *= np.float32(0.5)
        return div
    c = _SMOOTH[method]
    norm = 1.0 / (2.0 * (2.0 + c))
    div = dx[:-2] + dx[2:]
    div += np.float32(c) * dx[1:-1]
    div += dy[:, :-2]
    div += dy[:, 2:]
    div += np.float32(c) * dy[:, 1:-1]
    div *= np.float32(norm)
    return div


def transfer(method, omega_t, omega_s):
    """``|D_s(w)|^2 + |D_t(w)|^2`` on the grid of ``omega_t`` (rows) x ``omega_s`` (columns)."""
    wy = np.asarray(omega_t, np.float64)[:, None]
    wx = np.asarray(omega_s, np.float64)[None, :]
    if method == "forward":
        return 4.0 * np.sin(wx / 2.0) ** 2 + 4.0 * np.sin(wy / 2.0) ** 2
    if method == "central":
        return np.sin(wx) ** 2 + np.sin(wy) ** 2
    c = _SMOOTH[method]
    sx = (c + 2.0 * np.cos(wx)) / (c + 2.0)
    sy = (c + 2.0 * np.cos(wy)) / (c + 2.0)
    return np.sin(wx) ** 2 * sy ** 2 + np.sin(wy) ** 2 * sx ** 2


def _along(axis, index):
    """An index tuple that applies ``index`` along ``axis`` of a 2-D array."""
    return (index, slice(None)) if axis == 0 else (slice(None), index)


def _twiddle(n, count, axis):
    """cos and sin of ``pi k / (2 n)``, k < count, shaped to broadcast along ``axis``."""
    theta = 0.5 * np.pi * np.arange(count) / n
    shape = (count, 1) if axis == 0 else (1, count)
    return np.cos(theta).reshape(shape), np.sin(theta).reshape(shape)


def _dct(x, axis):
    """Unnormalised DCT-II of a 2-D array along ``axis`` (Makhoul 1980: one real
    FFT of a reordering, then a real twiddle), float64. No transposed copies:
    the reordering and the twiddles broadcast along either axis."""
    n = x.shape[axis]
    m = (n + 1) // 2
    v = np.empty(x.shape, np.float64)
    v[_along(axis, slice(None, m))] = x[_along(axis, slice(None, None, 2))]
    v[_along(axis, slice(m, None))] = x[_along(axis, slice(1, None, 2))][_along(axis, slice(None, None, -1))]
    spec = np.fft.rfft(v, axis=axis)
    del v
    half = spec.shape[axis]
    cos, sin = _twiddle(n, n, axis)
    out = np.empty(x.shape, np.float64)
    re, im = spec.real, spec.imag
    low = _along(axis, slice(None, half))
    np.multiply(re, cos[low], out=out[low])
    out[low] += im * sin[low]
    if n > half:
        # V[k] = conj(V[n - k]) for the upper half.
        up = _along(axis, slice(half, None))
        mirror = _along(axis, slice(n - half, 0, -1))
        np.multiply(re[mirror], cos[up], out=out[up])
        out[up] -= im[mirror] * sin[up]
    return out


def _idct(coef, axis):
    """Inverse of :func:`_dct` along ``axis``, float64."""
    n = coef.shape[axis]
    half = n // 2 + 1
    cos, sin = _twiddle(n, half, axis)
    a = coef[_along(axis, slice(None, half))]
    b = np.zeros(a.shape, np.float64)
    # b[k] = X[n - k], with X[n] = 0.
    b[_along(axis, slice(1, None))] = coef[_along(axis, slice(n - 1, n - half, -1))]
    spec = np.empty(a.shape, np.complex128)
    # (a - i b) (cos + i sin)
    spec.real = a * cos + b * sin
    spec.imag = a * sin - b * cos
    del b
    v = np.fft.irfft(spec, n=n, axis=axis)
    del spec
    x = np.empty(v.shape, np.float64)
    m = (n + 1) // 2
    x[_along(axis, slice(None, None, 2))] = v[_along(axis, slice(None, m))]
    x[_along(axis, slice(1, None, 2))] = v[_along(axis, slice(m, None))][_along(axis, slice(None, None, -1))]
    return x


def _inverse_transfer(method, wy, wx, damping):
    """``1 / (|D(w)|^2 + damping * |D_forward(w)|^4)``, and 0 where the operator is blind.

    Blind: the mean, and where the kernel's response is under 1e-3 of a plain
    difference's (``|D|^2 < 1e-6 |D_forward|^2``): those frequencies carry
    nothing but rounding (float32 slopes), which would be amplified.
    """
    lam = transfer(method, wy, wx)
    ref = transfer("forward", wy, wx)
    blind = lam <= 1e-6 * ref
    blind |= ref == 0.0
    if damping:
        ref *= ref
        ref *= damping
        lam += ref
    del ref
    lam[blind] = np.inf
    return np.reciprocal(lam, out=lam)


# Row blocks of about this many elements: a block's temporaries stay small
# (no 100 MB intermediate arrays, no page faults on fresh memory) and the
# blocks go to worker threads (core/parallel.py).
_BLOCK_ELEMENTS = 1 << 19


def _row_blocks(rows, cols):
    step = max(1, _BLOCK_ELEMENTS // max(cols, 1))
    return [slice(i, min(i + step, rows)) for i in range(0, rows, step)]


def _rowwise(transform, x, out=None):
    """``transform(x[rows], 1)`` (:func:`_dct` or :func:`_idct` along each row) block by
    block, into ``out`` (a new float64 array by default; ``x`` itself works: each block
    is read whole before it is written)."""
    if out is None:
        out = np.empty(x.shape, np.float64)

    def job(rows):
        out[rows] = transform(x[rows], 1)

    in_blocks(job, _row_blocks(*x.shape))
    return out


def _transposed(x, out=None):
    """A C-contiguous copy of ``x.T`` (into ``out``, of ``x.size`` elements, when given), in column stripes."""
    out = np.empty(x.shape[::-1], x.dtype) if out is None else out.reshape(x.shape[::-1])

    def job(cols):
        out[cols] = x[:, cols].T

    in_blocks(job, _row_blocks(x.shape[1], x.shape[0]))
    return out


def _solve_clamped(div, method, damping):
    """The Neumann solve: 2-D DCT-II of ``div``, division by the transfer function, inverse.

    Every transform runs along contiguous rows: the DCT over rows, a blocked
    transpose, the DCT over the former columns, the division (the transfer
    function is symmetric in s and t, so the transposed layout takes it with
    its arguments in row, column order), and back the same way. Two full-size
    float64 buffers in all (fresh memory costs page faults: a cold 4096^2 solve
    took 3.1 s with a new array per pass, against 1.1 s warm).
    """
    h, w = div.shape
    rows = _rowwise(_dct, div)                      # (h, w)
    coef = _transposed(rows)                        # (w, h): rows are s frequencies
    _rowwise(_dct, coef, out=coef)
    ws = np.pi * np.arange(w) / w
    wt = np.pi * np.arange(h) / h

    def divide(block):
        coef[block] *= _inverse_transfer(method, ws[block], wt, damping)

    in_blocks(divide, _row_blocks(w, h))
    _rowwise(_idct, coef, out=coef)
    height = _transposed(coef, out=rows)            # back to (h, w), in the first buffer
    del coef
    return _rowwise(_idct, height, out=height)


def integrate_slopes(bs, bt, method="central", wrap="repeat", damping=None):
    """Least-squares height ``(H, W)`` float64 (mean zero) of per-texel slopes.

    Exact inverse of :func:`addon.core.heightmap.slopes` with the same method
    and wrap, up to the constant and the frequencies the operator cannot see
    (``damping`` 0; the default is :data:`DAMPING` of the method).
    """
    check_options(method, wrap)
    bs = np.asarray(bs)
    bt = np.asarray(bt)
    if bs.shape != bt.shape or bs.ndim != 2 or 0 in bs.shape:
        raise InvalidImageError(f"slopes must be two (H, W) arrays of one shape, got {bs.shape}, {bt.shape}")
    h, w = bs.shape
    damping = DAMPING[method] if damping is None else float(damping)
    div = divergence(bs, bt, method, wrap)
    if wrap == "repeat":
        spec = np.fft.rfft(div, axis=1)
        del div
        spec = np.fft.fft(spec, axis=0)
        spec *= _inverse_transfer(method, 2.0 * np.pi * np.fft.fftfreq(h),
                                  2.0 * np.pi * np.fft.rfftfreq(w), damping)
        spec = np.fft.ifft(spec, axis=0)
        height = np.fft.irfft(spec, n=w, axis=1)
    else:
        height = _solve_clamped(div, method, damping)
        del div
    # The mean's frequency is 0 above: the result has mean zero already.
    return height


def fit_height(height, fit="offset"):
    """``(h in [0, 1] float32, scale, range)``: the stored height and how it maps back.

    ``offset``: ``h = g - min(g)``, scale 1, unless the range exceeds 1, then
    ``h = (g - min) / range`` (scale = range). ``stretch``: always divided by
    the range. A flat result (range 0) gives zeros. The relief in the input's
    height units is ``scale * h`` plus a constant.
    """
    if fit not in FITS:
        raise BumpKitError(f"unknown fit {fit!r}; use one of {', '.join(FITS)}")
    lo = float(height.min())
    span = float(height.max()) - lo
    # Straight to float32 (what is stored): the difference is exact to float32 rounding.
    out = np.subtract(height, lo, dtype=np.float32)
    scale = 1.0
    if span > 0.0 and (fit == "stretch" or span > 1.0):
        scale = span
        out /= out.max()  # the float32 span: the highest texel lands on exactly 1
    np.clip(out, 0.0, 1.0, out=out)
    return out, scale, span


def decode_normals(pixels, convention="opengl", hybrid="none"):
    """Unit normals ``(H, W, 3)`` float32 of stored normal-map or hybrid pixels
    (codes or floats), with :mod:`addon.core.heightmap`'s decoders.

    The encoding rounds ``(n + 1) / 2`` to the nearest code, which puts
    ``n = 0`` on the boundary between two codes (127.5 of 255): a flat texel is
    stored as 128 and decodes to +1/255. Integrated over a clamped map, that
    half-code bias of every flat texel becomes a ramp (an 8-bit map of 256
    texels with flat plateaus tilts by 5 % of its range). Integer codes
    128 / 32768 in x and y are therefore read as exactly 0, the flat slope that
    the code was made from.
    """
    pixels = np.asarray(pixels)
    if hybrid == "none":
        normal = decode_normal_map(pixels, convention, normalize=False)
    else:
        normal, _height = decode_hybrid(pixels, hybrid, convention)
    if pixels.dtype in (np.uint8, np.uint16):
        zero = 128 if pixels.dtype == np.uint8 else 32768
        for ch in (0, 1):
            normal[:, :, ch][pixels[:, :, ch] == zero] = 0.0
    if hybrid == "none" or pixels.dtype in (np.uint8, np.uint16):
        length = np.sqrt(np.einsum("ijk,ijk->ij", normal, normal))
        normal /= np.maximum(length, np.float32(1e-12))[:, :, None]
    return normal


def height_from_normals(pixels, strength=1.0, method="central", wrap="repeat", invert=False,
                        convention="opengl", hybrid="none", fit="offset"):
    """Integrate a stored normal map into a height.

    Parameters
    ----------
    pixels : ndarray (H, W, C>=3), uint8 / uint16 codes ((n + 1) / 2) or float
        normals as stored (file row order).
    strength : k of the bake (``H / texel_size`` for physical sizes).
    method, wrap, invert, convention : the options the map was baked with.
    hybrid : "none" | "alpha" | "blue": which channels hold the normal.
    fit : "offset" | "stretch", see :func:`fit_height`.

    Returns
    -------
    dict: ``height`` (H, W) float32 in [0, 1]; ``scale`` (the stored height
    times ``scale`` is the relief in the bake's height units); ``range`` (the
    relief's extent in those units).
    """
    check_options(method, wrap, convention, hybrid, fit)
    pixels = np.asarray(pixels)
    if hybrid != "blue" and pixels.dtype in (np.uint8, np.uint16) and pixels.ndim == 3 and pixels.shape[2] >= 3:
        bs, bt = slopes_from_codes(pixels, strength, invert, convention)
    else:
        normals = decode_normals(pixels, convention, hybrid)
        bs, bt = slopes_from_normals(normals, strength, invert)
        del normals
    g = integrate_slopes(bs, bt, method, wrap)
    del bs, bt
    height, scale, span = fit_height(g, fit)
    return {"height": height, "scale": scale, "range": span}
