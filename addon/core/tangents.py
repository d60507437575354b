# SPDX-License-Identifier: GPL-3.0-or-later
"""Tangent frames from UVs: LENGYEL, APPROXIMATE and CHEAT (numpy only).

Conventions (docs/conventions.md, "Tangent frames"):

* Texture space at a corner: ``S ~ dP/ds`` and ``T ~ dP/dt`` in object space,
  not normalised (object units per UV unit).
* Tangent space: ``t' = normalize(S - N (N.S))``, ``sign = sign((N x S) . T)``,
  ``b' = sign * (N x t')`` (Blender's MikkTSpace convention).

Methods
-------
LENGYEL
    Per triangle, ``r = 1 / (ds1*dt2 - dt1*ds2)``, ``S = (dt2*e1 - dt1*e2) * r``,
    ``T = (ds1*e2 - ds2*e1) * r`` (Lengyel 2001, "Computing tangent space basis
    vectors for an arbitrary mesh"). Every polygon is split as a *fan* from its
    first corner; each triangle adds its S, T to its three corners weighted by
    the triangle's angle at that corner (as MikkTSpace does), so the total weight
    of a corner is its interior angle however the polygon is split, and for a
    planar polygon with affine UVs every fan triangle yields the same S, T (the
    solve does not depend on the triangle's orientation), which keeps fans of
    concave n-gons correct. Corners are then averaged over groups that share
    position, UV, normal and handedness, so UV seams and mirrored halves with
    continuous UVs stay apart.
APPROXIMATE
    Each polygon side at a corner contributes its unit direction times its
    change in s (resp. t); the sums give the directions. The lengths (texture
    space) are estimated as ``sum(|dP| |ds|) / sum(ds^2)`` over the same sides,
    exact for sides that run along s. Averaged over the same groups as LENGYEL.
CHEAT
    ``s = x X n / |x X n|``, ``t = n X s`` with the y axis instead of x where n
    is (nearly) parallel to x. No UVs involved; unit length in texture space.

Degenerate input: a triangle with zero UV area contributes nothing. A corner
whose group received no contribution takes the mean frame of the other corners
of its polygon, else of the corners at the same position, else the cheat frame.
The result never holds NaN, and in tangent space never a zero vector.

All arrays are float64 on output; no Python loop runs per corner or per polygon.

Speed (LENGYEL, bench/bench_tangents.py: faster than Blender's C++ MikkTSpace on
1M corners, operator included). What matters, measured with numpy 1.26:

* Grouping without a full sort: each corner is compared with one representative
  corner of its position (raw values first, quantised keys only where those
  differ); only corners that agree with no representative after a few rounds
  are hashed and sorted (:func:`_corner_groups`). Whether any two vertices
  coincide is decided by hashing, sorting only the vertices whose hashes share
  a bucket (:func:`_position_ids`).
* The output frame is finished once per group at the representative's normal
  and copied to the corners whose normal is bitwise the same; the others are
  finished on their own (:func:`_grouped_frames`).
* Elementwise stages run in column blocks of :data:`BLOCK`, so that their
  temporaries stay in cache (1.8x on the per-triangle solve).
* ``np.take`` instead of fancy indexing (about 3x faster along axis 1); all-quad
  and all-triangle meshes gather straight from the vertex positions.
* Angle weights: ``pi/2 - arctan(cos / sin)`` and the angle sum (one-argument
  arctan is 2.4x faster than arctan2). With the changes above the results agree
  with the straightforward implementation to ~2e-14 relative (same groups, same
  signs); the tests' 1e-12 bounds hold.
"""

from typing import NamedTuple

import numpy as np

from .errors import MeshError

METHODS = ("LENGYEL", "APPROXIMATE", "CHEAT")
SPACES = ("TEXTURE", "TANGENT")

# Quantisation of the grouping keys: corners closer than this share a frame.
POSITION_QUANTUM = 1e-6  # object units
UV_QUANTUM = 1e-6  # UV units
NORMAL_QUANTUM = 1e-4  # unit-vector components

# A UV triangle is degenerate when |det| <= DET_EPS * |uv1| * |uv2|
# (sine of the UV angle below 1e-9).
DET_EPS = 1e-9
_TINY = 1e-30

# Columns per block in the elementwise stages (_lengyel_quads, _finish_rows):
# their dozens of (3, block) float64 temporaries then stay in cache. Measured
# best near 16384 (1.8x faster than one block for 250k quads on a 1 MiB L2 /
# 8 MiB L3 machine); the per-block numpy call overhead is small beside that.
BLOCK = 16384


class TangentFrames(NamedTuple):
    """Per-corner frame.

    tangent, bitangent : ndarray (L, 3) float64
        Texture space: S and T (object units per UV unit). Tangent space: unit
        t' and b'.
    sign : ndarray (L,) float64
        Handedness, +1 or -1 (``sign((N x S) . T)``).
    """

    tangent: np.ndarray
    bitangent: np.ndarray
    sign: np.ndarray


# ---------------------------------------------------------------------------
# topology helpers


def polygon_starts(poly_sizes):
    """First corner index of every polygon, ``(P,) int64``."""
    sizes = np.asarray(poly_sizes, dtype=np.int64)
    return np.cumsum(sizes) - sizes


def corner_polygons(poly_sizes):
    """Polygon index of every corner, ``(L,) int64``."""
    sizes = np.asarray(poly_sizes, dtype=np.int64)
    return np.repeat(np.arange(sizes.size, dtype=np.int64), sizes)


def corner_neighbours(poly_sizes):
    """``(prev, next)`` corner indices of every corner within its polygon, each ``(L,) int64``."""
    sizes = np.asarray(poly_sizes, dtype=np.int64)
    start = np.repeat(polygon_starts(sizes), sizes)
    size = np.repeat(sizes, sizes)
    local = np.arange(start.size, dtype=np.int64) - start
    return start + (local - 1) % size, start + (local + 1) % size


def fan_triangles(poly_sizes):
    """Fan triangulation from each polygon's first corner.

    Returns
    -------
    ndarray (F, 3) int64
        Corner indices ``(first, first + k + 1, first + k + 2)``, ``k = 0..n-3``,
        ``F = sum(n - 2)``, in polygon order.
    """
    sizes = np.asarray(poly_sizes, dtype=np.int64)
    ntri = sizes - 2
    first = np.repeat(polygon_starts(sizes), ntri)
    tri_start = np.cumsum(ntri) - ntri
    k = np.arange(int(ntri.sum()), dtype=np.int64) - np.repeat(tri_start, ntri)
    return np.stack([first, first + k + 1, first + k + 2], axis=1)


# ---------------------------------------------------------------------------
# small vector helpers: vectors are held as (3, n) arrays internally, so that
# every component is contiguous (row-wise ops on (n, 3) arrays run strided and
# were the largest cost on a million corners).


def _triple(a, b, c):
    """``(a x b) . c`` of (3, n) arrays, without the cross product's temporary."""
    return (a[1] * b[2] - a[2] * b[1]) * c[0] + (a[2] * b[0] - a[0] * b[2]) * c[1] + (a[0] * b[1] - a[1] * b[0]) * c[2]


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _norm(a):
    return np.sqrt(_dot(a, a))


def _cross(a, b):
    """Cross product of (3, n) arrays (a or b may be a constant (3, 1))."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _normalize(a):
    """Columns of (3, n) ``a`` scaled to unit length; zero columns stay zero."""
    return a * (1.0 / np.maximum(_norm(a), _TINY))


def _bincount3(index, values, size, weights=None):
    """``(3, size)`` sums of the (3, n) ``values`` (times ``weights``) per ``index``."""
    if weights is not None:
        values = values * weights
    out = np.empty((3, size))
    for k in range(3):
        out[k] = np.bincount(index, weights=values[k], minlength=size)
    return out


_HASH_MULT = np.array(
    [0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9, 0xD6E8FEB86659FD93,
     0xFF51AFD7ED558CCD, 0xC4CEB9FE1A85EC53, 0x94D049BB133111EB, 0xBF58476D1CE4E5B9],
    dtype=np.uint64,
)


def _hash(columns):
    """64-bit hash (L,) uint64 of rows of integer ``columns`` (list of (L,) int64 arrays)."""
    h = np.zeros(columns[0].size, dtype=np.uint64)
    with np.errstate(over="ignore"):
        for i, col in enumerate(columns):
            h ^= col.astype(np.uint64)
            h *= _HASH_MULT[i % _HASH_MULT.size]
            h ^= h >> np.uint64(29)
    return h


def _group_ids(columns, h=None):
    """Dense group id per row of integer ``columns`` (list of (L,) int64 arrays).

    A 64-bit hash is sorted (fast); the groups are verified against the full
    keys and recomputed exactly with lexsort in the unlikely case of a collision.
    """
    if h is None:
        h = _hash(columns)
    # np.unique(return_index=True) sorts stably (mergesort); any order will do here.
    order = np.argsort(h)
    hs = np.take(h, order)
    new_group = np.empty(hs.size, dtype=bool)
    new_group[:1] = True
    np.not_equal(hs[1:], hs[:-1], out=new_group[1:])
    inv = np.empty(hs.size, dtype=np.int64)
    inv[order] = np.cumsum(new_group) - 1
    first = order[new_group]
    if all(np.array_equal(np.take(np.take(col, first), inv), col) for col in columns):
        return inv
    order = np.lexsort(columns[::-1])
    diff = np.zeros(order.size, dtype=bool)
    for col in columns:
        c = col[order]
        diff[1:] |= c[1:] != c[:-1]
    ids = np.empty(order.size, dtype=np.int64)
    ids[order] = np.cumsum(diff)
    return ids


def _position_ids(pos):
    """Id per vertex of its quantised position (V,) int64: equal ids for coincident vertices.

    Usually no two vertices coincide; then the hashes are all distinct, which
    proves the positions distinct, and each vertex is its own id: None is
    returned for that case (the caller uses the vertex indices as they are).
    Otherwise :func:`_group_ids`.
    """
    columns = list(_quantize(pos, POSITION_QUANTUM).T)
    h = _hash(columns)
    # Equal hashes can only be in one bucket of the top bits, so only the
    # vertices that share a bucket (a few percent) need sorting.
    bits = max(10, min(26, int(h.size).bit_length() + 3))
    bucket = (h >> np.uint64(64 - bits)).astype(np.int64)
    shared = np.take(np.bincount(bucket, minlength=1 << bits), bucket) > 1
    hs = np.sort(h[shared])
    if hs.size < 2 or (hs[1:] != hs[:-1]).all():
        return None
    return _group_ids(columns, h)


def _quantized_keys(uvT, n, handed):
    """Integer grouping keys of corners: quantised u, v and a packed normal + handedness.

    uvT (2, k), n (3, k), handed (k,) int8 in {-1, 0, 1}. The normal components
    (|q| <= 1 / NORMAL_QUANTUM < 2^15) take 16 bits each, handedness 2 bits.
    """
    nq = _quantize(n, NORMAL_QUANTUM) + (1 << 15)
    nkey = (((handed.astype(np.int64) + 1) << 48) | (nq[0] << 32)) | ((nq[1] << 16) | nq[2])
    return [*_quantize(uvT, UV_QUANTUM), nkey]


def _corner_groups(pos_id, uvT, n, handed, rounds=6):
    """Group of every corner: corners at one position with equal quantised UV, normal and handedness.

    pos_id (L,) int64 position ids (need not be dense), uvT (2, L), n (3, L),
    handed (L,) int8 in {-1, 0, 1}.

    Returns
    -------
    gid : (L,) int64
        Group ids, not necessarily dense (unused ids are empty groups). Ids
        below ``rep.size`` are groups with a representative corner.
    rep : (R,) int64
        A corner of each such group (arbitrary for empty ones).
    exact : (L,) bool
        The corner's group has a representative and the corner's normal is
        bitwise the representative's.

    Each round compares every corner still without a group with one
    representative corner of its position, first by raw values (equal raw
    values are equal keys, no quantisation needed), then by quantised keys
    where the raw values differ; the corners that agree form the position's
    group of that round. Smooth meshes finish in one round; a flat-shaded
    quad grid (four normals per vertex) in four. Corners left after ``rounds``
    rounds are hashed and sorted. The partition is the one a full sort over
    all keys gives: a group of a round holds every remaining corner with its
    representative's keys.
    """
    L = pos_id.size
    G = int(pos_id.max()) + 1
    gid = np.empty(L, dtype=np.int64)
    exact = np.zeros(L, dtype=bool)
    reps = []
    base = 0
    rem = None  # corners still without a group (None: all of them)
    keys = None  # quantised keys of all corners, once needed widely
    for it in range(rounds):
        pid, un, uu, hh = (pos_id, n, uvT, handed) if rem is None else (
            np.take(pos_id, rem), np.take(n, rem, axis=1), np.take(uvT, rem, axis=1), np.take(handed, rem))
        k = pid.size
        rep = np.zeros(G, dtype=np.int64)
        rep[pid] = np.arange(k, dtype=np.int64)  # any corner of the position will do
        r = np.take(rep, pid)
        ex = un[0] == np.take(un[0], r)
        for a in (un[1], un[2]):
            ex &= a == np.take(a, r)
        if keys is None:
            same = ex & (hh == np.take(hh, r))
            for a in uu:
                same &= a == np.take(a, r)
            if it == 0 and same.all():
                return pos_id, rep, ex
            check = np.flatnonzero(~same)
            if check.size > k // 8:
                # Many differ (hard edges everywhere): quantise every key once
                # and compare only the integer keys from here on.
                keys = _quantized_keys(uvT, n, handed)
            elif check.size:
                rc = np.take(r, check)
                kc = _quantized_keys(np.take(uu, check, axis=1), np.take(un, check, axis=1), np.take(hh, check))
                kr = _quantized_keys(np.take(uu, rc, axis=1), np.take(un, rc, axis=1), np.take(hh, rc))
                agree = kc[0] == kr[0]
                for x, y in zip(kc[1:], kr[1:]):
                    agree &= x == y
                same[check[agree]] = True
        if keys is not None:  # equal raw values have equal keys: one comparison decides
            kk = keys if rem is None else [np.take(key, rem) for key in keys]
            same = kk[0] == np.take(kk[0], r)
            for key in kk[1:]:
                same &= key == np.take(key, r)
        members = np.flatnonzero(same)
        glob = members if rem is None else np.take(rem, members)
        if it == 0:  # ids are the position ids themselves
            gid[glob] = np.take(pid, members)
            reps.append(rep)
            base = G
        else:  # dense ids for the positions of this round
            present = np.zeros(G, dtype=bool)
            present[pid] = True
            dense = np.cumsum(present) - 1
            gid[glob] = base + np.take(dense, np.take(pid, members))
            local = rep[present]
            reps.append(local if rem is None else np.take(rem, local))
            base += local.size
        exact[glob] = np.take(ex, members)
        rest = np.flatnonzero(~same)
        if rest.size == 0:
            rem = None
            break
        rem = rest if rem is None else np.take(rem, rest)
    if rem is not None:
        kc = (_quantized_keys(np.take(uvT, rem, axis=1), np.take(n, rem, axis=1), np.take(handed, rem))
              if keys is None else [np.take(key, rem) for key in keys])
        gid[rem] = base + _group_ids([np.take(pos_id, rem)] + kc)
    return gid, np.concatenate(reps), exact


# ---------------------------------------------------------------------------
# frames

_X = np.array([[1.0], [0.0], [0.0]])
_Y = np.array([[0.0], [1.0], [0.0]])


def _cheat(n):
    """CHEAT frame of unit (3, n) normals: (s, t), each (3, n)."""
    s = _cross(_X, n)
    bad = _norm(s) < 1e-4
    if bad.any():
        s[:, bad] = _cross(_Y, n[:, bad])
    s = _normalize(s)
    return s, _cross(n, s)


def cheat_frames(normals):
    """CHEAT frame: ``s = x X n / |x X n|``, ``t = n X s`` (y instead of x where n ~ x).

    Parameters
    ----------
    normals : ndarray (L, 3)

    Returns
    -------
    s, t : ndarray (L, 3) float64, unit and orthogonal to n
    """
    n = _unit_normals(np.asarray(normals, dtype=np.float64).reshape(-1, 3).T)
    s, t = _cheat(n)
    return s.T.copy(), t.T.copy()


def _unit_normals_from_rows(rows, block=BLOCK):
    """:func:`_unit_normals` of (L, 3) ``rows`` (any float dtype), as (3, L) float64.

    Cast, transpose and normalisation in one blocked pass.
    """
    L = rows.shape[0]
    n = np.empty((3, L))
    for lo in range(0, L, block):
        hi = min(L, lo + block)
        n[:, lo:hi] = _unit_normals(np.ascontiguousarray(rows[lo:hi].T, dtype=np.float64))
    return n


def _unit_normals(nrm):
    """Unit (3, L) normals; zero, tiny or overflowing ones become +z."""
    length = _norm(nrm)
    n = nrm * (1.0 / np.maximum(length, _TINY))
    # |n| < 0.5 exactly where length < TINY / 2, or where length overflowed
    # (then n = 0): decided on the lengths, without normalising twice.
    bad = ~((length >= 0.5 * _TINY) & (length < np.inf))
    if bad.any():
        n[:, bad] = _Z
    return n


_Z = np.array([[0.0], [0.0], [1.0]])


def _solve(e1, e2, d1, d2, h1, h2, d11, d22):
    """Lengyel's S, T and the corner angle weights of triangles from their edges.

    e1, e2 (3, F) edges from the first corner, d1, d2 (2, F) their UV changes,
    h1, h2 (F,) = |d1|, |d2|, d11, d22 (F,) = e1.e1, e2.e2 (shared between the
    two triangles of a quad). Returns ``S, T (3, F)``, ``w (3, F)``.
    """
    det = d1[0] * d2[1] - d1[1] * d2[0]
    scale = h1 * h2
    valid = (np.abs(det) > DET_EPS * scale) & (scale > 0.0)
    all_valid = bool(valid.all())
    # (with every triangle valid, the masked forms reduce to exactly these values)
    r = 1.0 / det if all_valid else np.where(valid, 1.0 / np.where(valid, det, 1.0), 0.0)
    S = d2[1] * e1
    S -= d1[1] * e2
    S *= r
    T = d1[0] * e2
    T -= d2[0] * e1
    T *= r
    cx = e1[1] * e2[2] - e1[2] * e2[1]
    cy = e1[2] * e2[0] - e1[0] * e2[2]
    cz = e1[0] * e2[1] - e1[1] * e2[0]
    area2 = np.sqrt(cx * cx + cy * cy + cz * cz)
    d12 = _dot(e1, e2)
    # Angle at a corner: atan2(|e1 x e2|, cos part). With |e1 x e2| > 0 that is
    # pi/2 - atan(cos part / |e1 x e2|), and one-argument arctan is 2.4x faster
    # than arctan2 here (absolute error ~2e-16 either way). The angles add up
    # to pi, so the third needs none. Triangles without (or with denormal) area
    # use arctan2.
    w = np.empty((3, det.size))
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_a = 1.0 / area2
        np.subtract(np.pi / 2, np.arctan(d12 * inv_a), out=w[0])
        np.subtract(np.pi / 2, np.arctan((d11 - d12) * inv_a), out=w[1])
    np.subtract(np.pi - w[0], w[1], out=w[2])
    flat = np.flatnonzero(~(inv_a < np.inf))  # no area, or so little that 1 / area overflows
    if flat.size:
        a0, c12 = np.take(d11, flat), np.take(d12, flat)
        w[0, flat] = np.arctan2(0.0, c12)
        w[1, flat] = np.arctan2(0.0, a0 - c12)
        w[2, flat] = np.arctan2(0.0, np.take(d22, flat) - c12)
    if not all_valid:
        w *= valid
    return S, T, w


def _corner_sums(count, n):
    """Empty ``(sum_S (3, count, n), sum_T (3, count, n), sum_w (count, n))`` for polygons of ``n`` corners."""
    return np.empty((3, count, n)), np.empty((3, count, n)), np.empty((count, n))


def _polygon_blocks(pos_v, cv, uv, n, block):
    """Blocks of an all-``n``-gon mesh: ``(lo, hi, e, d, h)`` per block of polygons ``lo:hi``.

    ``e[k - 1]`` = p_k - p0 (3, B), ``d[k - 1]`` = uv_k - uv0 (2, B) and
    ``h[k - 1]`` = |d[k - 1]| (B,) for the corners k = 1 .. n - 1.
    """
    count = cv.size // n
    # np.take is about 3x faster than fancy indexing along axis 1 (numpy 1.26).
    cq = cv.reshape(count, n).T.copy()
    uq = uv.reshape(2, count, n)
    for lo in range(0, count, block):
        hi = min(count, lo + block)
        c = cq[:, lo:hi]
        p0 = np.take(pos_v, c[0], axis=1)
        e = [np.take(pos_v, c[k], axis=1) - p0 for k in range(1, n)]
        u = uq[:, lo:hi]
        u0 = u[:, :, 0]
        d = [u[:, :, k] - u0 for k in range(1, n)]
        # |d| only enters the degeneracy threshold: sqrt(x^2 + y^2) is about 3x
        # faster than hypot and differs from it by an ulp at most.
        yield lo, hi, e, d, [np.sqrt(x[0] * x[0] + x[1] * x[1]) for x in d]


def _lengyel_quads(pos_v, cv, uv, block=BLOCK):
    """:func:`_lengyel_corners` for an all-quad mesh, from vertex positions.

    pos_v (3, V), cv (L,), uv (2, L). The two fan triangles (0, 1, 2) and
    (0, 2, 3) share the diagonal p2 - p0, so its UV change, length and
    UV length are computed once. Sums are added in the order the general
    path adds them. Works through the polygons in blocks (elementwise, so
    the result does not depend on the block size).
    """
    L = cv.size
    sum_S, sum_T, sum_w = _corner_sums(L // 4, 4)
    for lo, hi, e, d, h in _polygon_blocks(pos_v, cv, uv, 4, block):
        dd = [_dot(x, x) for x in e]
        S0, T0, w0 = _solve(e[0], e[1], d[0], d[1], h[0], h[1], dd[0], dd[1])
        S1, T1, w1 = _solve(e[1], e[2], d[1], d[2], h[1], h[2], dd[1], dd[2])
        # corner 0: both triangles' first corner; 1: tri 0's second; 2: tri 1's
        # second plus tri 0's third; 3: tri 1's third.
        sw = sum_w[lo:hi]
        np.add(w0[0], w1[0], out=sw[:, 0])
        sw[:, 1] = w0[1]
        np.add(w1[1], w0[2], out=sw[:, 2])
        sw[:, 3] = w1[2]
        for acc, V0, V1 in ((sum_S[:, lo:hi], S0, S1), (sum_T[:, lo:hi], T0, T1)):
            np.add(V0 * w0[0], V1 * w1[0], out=acc[:, :, 0])
            np.multiply(V0, w0[1], out=acc[:, :, 1])
            np.add(V1 * w1[1], V0 * w0[2], out=acc[:, :, 2])
            np.multiply(V1, w1[2], out=acc[:, :, 3])
    return sum_S.reshape(3, L), sum_T.reshape(3, L), sum_w.reshape(L)


def _lengyel_tris(pos_v, cv, uv, block=BLOCK):
    """:func:`_lengyel_corners` for an all-triangle mesh, from vertex positions, in blocks.

    pos_v (3, V), cv (L,), uv (2, L). Returns ``(sum_w_S (3, L), sum_w_T (3, L), sum_w (L,))``.
    """
    L = cv.size
    sum_S, sum_T, sum_w = _corner_sums(L // 3, 3)
    for lo, hi, e, d, h in _polygon_blocks(pos_v, cv, uv, 3, block):
        S, T, w = _solve(e[0], e[1], d[0], d[1], h[0], h[1], _dot(e[0], e[0]), _dot(e[1], e[1]))
        sum_w[lo:hi] = w.T
        for acc, V in ((sum_S[:, lo:hi], S), (sum_T[:, lo:hi], T)):
            for k in range(3):
                np.multiply(V, w[k], out=acc[:, :, k])
    return sum_S.reshape(3, L), sum_T.reshape(3, L), sum_w.reshape(L)


def _lengyel_corners(pos, uv, poly_sizes, n_corners):
    """Angle-weighted sums of per-triangle S, T at each corner.

    pos (3, L) corner positions, uv (2, L). Returns ``(sum_w_S (3, L), sum_w_T (3, L), sum_w (L,))``.
    """
    sizes = np.asarray(poly_sizes, dtype=np.int64)
    tri = fan_triangles(sizes)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    p0 = np.take(pos, a, axis=1)
    e1 = np.take(pos, b, axis=1) - p0
    e2 = np.take(pos, c, axis=1) - p0
    u0 = np.take(uv, a, axis=1)
    d1 = np.take(uv, b, axis=1) - u0
    d2 = np.take(uv, c, axis=1) - u0
    h1 = np.sqrt(d1[0] * d1[0] + d1[1] * d1[1])
    h2 = np.sqrt(d2[0] * d2[0] + d2[1] * d2[1])
    S, T, w = _solve(e1, e2, d1, d2, h1, h2, _dot(e1, e1), _dot(e2, e2))
    # Fan structure: the second and third corners of the triangles are distinct
    # within each slot, so a plain indexed add is exact there; the first corner
    # repeats over a polygon's consecutive triangles and is summed with reduceat.
    ntri = sizes - 2
    seg = np.cumsum(ntri) - ntri
    first = polygon_starts(sizes)
    sum_S = np.zeros((3, n_corners))
    sum_T = np.zeros((3, n_corners))
    sum_w = np.zeros(n_corners)
    sum_w[b] = w[1]
    sum_w[c] += w[2]
    for j in range(3):  # the three components (1-D indexing is faster than [:, idx])
        sum_S[j][b] = S[j] * w[1]
        sum_S[j][c] += S[j] * w[2]
        sum_T[j][b] = T[j] * w[1]
        sum_T[j][c] += T[j] * w[2]
    sum_w[first] += np.add.reduceat(w[0], seg)
    sum_S[:, first] += np.add.reduceat(S * w[0], seg, axis=1)
    sum_T[:, first] += np.add.reduceat(T * w[0], seg, axis=1)
    return sum_S, sum_T, sum_w


def _approximate_corners(pos, uv, poly_sizes):
    """Per-corner sums over the two polygon sides at the corner.

    pos (3, L), uv (2, L). Returns ``(vec_S, vec_T (3, L), num_S, den_S, num_T, den_T (L,))``.
    """
    prev, nxt = corner_neighbours(poly_sizes)
    sides = []
    for e, d in ((pos - pos[:, prev], uv - uv[:, prev]), (pos[:, nxt] - pos, uv[:, nxt] - uv)):
        sides.append((_normalize(e), _norm(e), d))
    vec_S = sum(u * d[0] for u, _, d in sides)
    vec_T = sum(u * d[1] for u, _, d in sides)
    num_S = sum(l * np.abs(d[0]) for _, l, d in sides)
    num_T = sum(l * np.abs(d[1]) for _, l, d in sides)
    den_S = sum(d[0] ** 2 for _, _, d in sides)
    den_T = sum(d[1] ** 2 for _, _, d in sides)
    return vec_S, vec_T, num_S, den_S, num_T, den_T


def _handedness(n, S, T, has, block=BLOCK):
    """``sign((n x S) . T)`` where ``has``, else 0: (L,) int8 in {-1, 0, 1}, in blocks."""
    L = has.size
    out = np.empty(L, dtype=np.int8)
    for lo in range(0, L, block):
        hi = min(L, lo + block)
        out[lo:hi] = np.sign(_triple(n[:, lo:hi], S[:, lo:hi], T[:, lo:hi])) * has[lo:hi]
    return out


def _all_finite(a):
    # checked in the caller's dtype (float32 from Blender), before the cast
    return bool(np.isfinite(a).all())


def _validate(positions, corner_verts, poly_sizes, uvs, normals):
    """Checked arrays: ``pos (V, 3), cv (L,), sizes (P,), uvT (2, L), n (3, L)``.

    uvT and n are float64 and component-major (see the vector helpers); the
    cast and the transpose are one copy of the caller's (float32) arrays, and
    the normals are made unit length in the same pass.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    cv = np.asarray(corner_verts, dtype=np.int64).reshape(-1)
    sizes = np.asarray(poly_sizes, dtype=np.int64).reshape(-1)
    n_corners = cv.size
    if sizes.size == 0 or n_corners == 0:
        raise MeshError("mesh has no faces: tangent frames need polygons")
    if (sizes < 3).any():
        raise MeshError(f"{int((sizes < 3).sum())} polygon(s) with fewer than 3 corners")
    if int(sizes.sum()) != n_corners:
        raise MeshError(f"polygon sizes add up to {int(sizes.sum())} corners, the mesh has {n_corners}")
    if cv.min() < 0 or cv.max() >= pos.shape[0]:
        raise MeshError("corner vertex index out of range")
    uv = np.asarray(uvs).reshape(-1, 2)
    nrm = np.asarray(normals).reshape(-1, 3)
    if uv.shape[0] != n_corners:
        raise MeshError(f"{uv.shape[0]} UVs for {n_corners} corners")
    if nrm.shape[0] != n_corners:
        raise MeshError(f"{nrm.shape[0]} normals for {n_corners} corners")
    for name, arr in (("positions", pos), ("UVs", uv), ("normals", nrm)):
        if not _all_finite(arr):
            raise MeshError(f"mesh {name} contain NaN or infinite values")
    uvT = np.ascontiguousarray(uv.T, dtype=np.float64)
    return pos, cv, sizes, uvT, _unit_normals_from_rows(nrm)


def _quantize(a, q):
    return np.round(a / q).astype(np.int64)


def compute_tangents(positions, corner_verts, poly_sizes, uvs, normals, method="LENGYEL", space="TANGENT"):
    """Per-corner tangent frames.

    Parameters
    ----------
    positions : array_like (V, 3)
        Vertex positions, object space.
    corner_verts : array_like (L,) int
        Vertex index of every corner (Blender's ``corner_verts``).
    poly_sizes : array_like (P,) int
        Corners per polygon (any count >= 3), corners stored polygon after polygon.
    uvs : array_like (L, 2)
        Corner UVs.
    normals : array_like (L, 3)
        Corner normals (unit; normalised here).
    method : {"LENGYEL", "APPROXIMATE", "CHEAT"}
    space : {"TEXTURE", "TANGENT"}

    Returns
    -------
    TangentFrames
        ``tangent``, ``bitangent`` (L, 3) and ``sign`` (L,).

    Raises
    ------
    MeshError
        No faces, polygons with fewer than 3 corners, mismatched or non-finite arrays.
    ValueError
        Unknown method or space.
    """
    if method not in METHODS:
        raise ValueError(f"unknown tangent method {method!r}; expected one of {METHODS}")
    if space not in SPACES:
        raise ValueError(f"unknown tangent space {space!r}; expected one of {SPACES}")
    pos_v, cv, sizes, uvT, n = _validate(positions, corner_verts, poly_sizes, uvs, normals)
    L = cv.size

    if method == "CHEAT":
        S, T = _cheat(n)
    else:
        posT = np.ascontiguousarray(pos_v.T)
        if method == "LENGYEL" and sizes[0] in (3, 4) and (sizes == sizes[0]).all():
            # fast paths for all-quad and all-triangle meshes
            cS, cT, cw = (_lengyel_quads if sizes[0] == 4 else _lengyel_tris)(posT, cv, uvT)
            has = cw > 0.0
        elif method == "LENGYEL":
            cS, cT, cw = _lengyel_corners(np.take(posT, cv, axis=1), uvT, sizes, L)
            has = cw > 0.0
        else:
            vS, vT, nS, dS, nT, dT = _approximate_corners(np.take(posT, cv, axis=1), uvT, sizes)
            cS, cT = vS, vT
            has = (dS > 0.0) & (dT > 0.0) & (_norm(vS) > _TINY) & (_norm(vT) > _TINY)
        handed = _handedness(n, cS, cT, has)

        # Position identity: quantised coordinates, so split vertices at one place merge.
        vid = _position_ids(pos_v)
        pos_id = cv if vid is None else np.take(vid, cv)
        gid, rep, exact = _corner_groups(pos_id, uvT, n, handed)
        G = int(gid.max()) + 1
        if method == "LENGYEL":
            gw = np.bincount(gid, weights=cw, minlength=G)
            inv_w = np.where(gw > 0, 1.0 / np.where(gw > 0, gw, 1.0), 0.0)
            gS = _bincount3(gid, cS, G) * inv_w
            gT = _bincount3(gid, cT, G) * inv_w
            # every corner with a contribution makes its group's weight positive
            ok = has if has.all() else np.take(gw > 0, gid)
            if ok.all():
                return _grouped_frames(gS, gT, gid, rep, exact, n, space)
            S = gS[:, gid]
            T = gT[:, gid]
        else:
            w = has.astype(np.float64)
            gvS = _bincount3(gid, vS, G, w)
            gvT = _bincount3(gid, vT, G, w)
            lenS = np.bincount(gid, weights=nS * w, minlength=G) / np.maximum(np.bincount(gid, weights=dS * w, minlength=G), _TINY)
            lenT = np.bincount(gid, weights=nT * w, minlength=G) / np.maximum(np.bincount(gid, weights=dT * w, minlength=G), _TINY)
            S = (_normalize(gvS) * lenS)[:, gid]
            T = (_normalize(gvT) * lenT)[:, gid]
            ok = (np.bincount(gid, weights=w, minlength=G) > 0)[gid] & (_norm(S) > _TINY) & (_norm(T) > _TINY)

        if not ok.all():
            S, T = _fill_missing(S, T, ok, sizes, pos_id, n)

    return TangentFrames(*_finish_rows(S, T, n, space))


def _finish(S, T, n, space):
    """Output frame from texture-space S, T and unit normals n, all (3, k).

    Returns ``(t, b (3, k), sign (k,))``: S, T themselves in TEXTURE space,
    unit t', b' in TANGENT space. Purely column-wise: a column's result depends
    on that column alone (the per-group path relies on it).
    """
    sign = np.sign(_triple(n, S, T))
    sign[sign == 0] = 1.0
    if space == "TEXTURE":
        return S, T, sign

    # Gram-Schmidt against the corner normal; where S is (nearly) along N,
    # rebuild the tangent from T (t' ~ sign * T x N), else the cheat frame.
    Sp = S - n * _dot(n, S)
    lp = _norm(Sp)
    ok = lp > 1e-9 * np.maximum(_norm(S), _TINY)
    t = Sp * (1.0 / np.maximum(lp, _TINY))  # _normalize(Sp), reusing |Sp|
    if not ok.all():
        t[:, ~ok] = _normalize(sign[~ok] * _cross(T[:, ~ok], n[:, ~ok]))
        bad = _norm(t) < 0.5
        if bad.any():
            t[:, bad] = _cheat(n[:, bad])[0]
    b = sign * _cross(n, t)
    return t, b, sign


def _finish_rows(S, T, n, space, block=BLOCK):
    """:func:`_finish` in column blocks, returned as rows: ``t, b (k, 3), sign (k,)``."""
    k = S.shape[1]
    t = np.empty((k, 3))
    b = np.empty((k, 3))
    sign = np.empty(k)
    for lo in range(0, k, block):
        hi = min(k, lo + block)
        tb, bb, sb = _finish(S[:, lo:hi], T[:, lo:hi], n[:, lo:hi], space)
        t[lo:hi] = tb.T
        b[lo:hi] = bb.T
        sign[lo:hi] = sb
    return t, b, sign


def _grouped_frames(gS, gT, gid, rep, exact, n, space):
    """Frames of corners whose S, T are the group values ``gS[:, gid]``, ``gT[:, gid]``.

    gS, gT (3, G), gid (L,), rep and exact from :func:`_corner_groups`, n (3, L).
    Away from hard edges every corner of a group has exactly the same normal,
    so the frame is finished once per position group (at its representative's
    normal) and copied to the corners whose normal is bitwise that one; the
    others are finished on their own. As :func:`_finish` is column-wise, the
    result is bitwise the one of finishing every corner.
    """
    Gp = rep.size
    t, b, sign = _finish_rows(gS[:, :Gp], gT[:, :Gp], np.take(n, rep, axis=1), space)
    # Row gathers with np.take: about 3x faster than fancy indexing. Ids of
    # corners outside the main groups are clipped; those corners are redone.
    t = np.take(t, gid, axis=0, mode="clip")
    b = np.take(b, gid, axis=0, mode="clip")
    sign = np.take(sign, gid, mode="clip")
    if not exact.all():
        odd = np.flatnonzero(~exact)
        go = np.take(gid, odd)
        to, bo, so = _finish(np.take(gS, go, axis=1), np.take(gT, go, axis=1), np.take(n, odd, axis=1), space)
        t[odd] = to.T
        b[odd] = bo.T
        sign[odd] = so
    return TangentFrames(t, b, sign)


def _fill_missing(S, T, ok, sizes, pos_id, n):
    """Frames (3, L) for corners without contribution: polygon mean, position mean, cheat."""
    S = S.copy()
    T = T.copy()
    for group in (corner_polygons(sizes), pos_id):
        if ok.all():
            break
        w = ok.astype(np.float64)
        G = int(group.max()) + 1
        cnt = np.bincount(group, weights=w, minlength=G)
        take = (~ok) & (cnt[group] > 0)
        c = cnt[group][take]
        S[:, take] = _bincount3(group, S, G, w)[:, group[take]] / c
        T[:, take] = _bincount3(group, T, G, w)[:, group[take]] / c
        ok = ok | (take & (_norm(S) > _TINY) & (_norm(T) > _TINY))
    if not ok.all():
        S[:, ~ok], T[:, ~ok] = _cheat(n[:, ~ok])
    return S, T
