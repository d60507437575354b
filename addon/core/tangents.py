# SPDX-License-Identifier: GPL-3.0-or-later
"""Tangent frames from UVs: LENGYEL, APPROXIMATE and CHEAT (numpy only).

Conventions (shared/conventions.md, "Tangent frames"):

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
# small vector helpers


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def _norm(a):
    return np.sqrt(_dot(a, a))


def _cross(a, b):
    """Row-wise cross product of (L, 3) arrays (np.cross is several times slower)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def _normalize(a, fallback=None):
    """Rows of ``a`` scaled to unit length; zero rows become ``fallback`` rows (or stay zero)."""
    n = _norm(a)
    out = a * (1.0 / np.maximum(n, _TINY))[:, None]
    if fallback is not None:
        bad = n <= _TINY
        if bad.any():
            out[bad] = fallback[bad]
    return out


def _bincount3(index, values, size):
    """``(size, 3)`` sums of ``values`` rows per ``index`` (faster than np.add.at)."""
    return np.stack([np.bincount(index, weights=values[:, k], minlength=size) for k in range(3)], axis=1)


def _group_ids(columns):
    """Dense group id per row of integer ``columns`` (list of (L,) int64 arrays).

    A 64-bit hash is sorted (fast); the groups are verified against the full
    keys and recomputed exactly with lexsort in the unlikely case of a collision.
    """
    mult = np.array(
        [0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9, 0xD6E8FEB86659FD93,
         0xFF51AFD7ED558CCD, 0xC4CEB9FE1A85EC53, 0x94D049BB133111EB, 0xBF58476D1CE4E5B9],
        dtype=np.uint64,
    )
    h = np.zeros(columns[0].size, dtype=np.uint64)
    with np.errstate(over="ignore"):
        for i, col in enumerate(columns):
            h = (h ^ col.astype(np.uint64)) * mult[i % mult.size]
            h ^= h >> np.uint64(29)
    _, first, inv = np.unique(h, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    if all(np.array_equal(col[first][inv], col) for col in columns):
        return inv
    order = np.lexsort(columns[::-1])
    diff = np.zeros(order.size, dtype=bool)
    for col in columns:
        c = col[order]
        diff[1:] |= c[1:] != c[:-1]
    ids = np.empty(order.size, dtype=np.int64)
    ids[order] = np.cumsum(diff)
    return ids


# ---------------------------------------------------------------------------
# frames


def cheat_frames(normals):
    """CHEAT frame: ``s = x X n / |x X n|``, ``t = n X s`` (y instead of x where n ~ x).

    Parameters
    ----------
    normals : ndarray (L, 3)

    Returns
    -------
    s, t : ndarray (L, 3) float64, unit and orthogonal to n
    """
    n = _normalize(np.asarray(normals, dtype=np.float64), fallback=np.tile([0.0, 0.0, 1.0], (len(normals), 1)))
    s = _cross(np.array([1.0, 0.0, 0.0]), n)
    bad = _norm(s) < 1e-4
    if bad.any():
        s[bad] = _cross(np.array([0.0, 1.0, 0.0]), n[bad])
    s = _normalize(s)
    return s, _cross(n, s)


def _lengyel_corners(pos, uv, poly_sizes, n_corners):
    """Angle-weighted sums of per-triangle S, T at each corner.

    Returns ``(sum_w_S (L,3), sum_w_T (L,3), sum_w (L,))``.
    """
    tri = fan_triangles(poly_sizes)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    p0, p1, p2 = pos[a], pos[b], pos[c]
    e1, e2 = p1 - p0, p2 - p0
    d1, d2 = uv[b] - uv[a], uv[c] - uv[a]
    det = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    scale = np.hypot(d1[:, 0], d1[:, 1]) * np.hypot(d2[:, 0], d2[:, 1])
    valid = (np.abs(det) > DET_EPS * scale) & (scale > 0.0)
    r = np.where(valid, 1.0 / np.where(valid, det, 1.0), 0.0)
    S = (d2[:, 1:2] * e1 - d1[:, 1:2] * e2) * r[:, None]
    T = (d1[:, 0:1] * e2 - d2[:, 0:1] * e1) * r[:, None]

    # Interior angle of the triangle at each of its corners (3D).
    e3 = p2 - p1

    def angle(u, v):
        return np.arctan2(_norm(_cross(u, v)), _dot(u, v))

    w = np.stack([angle(e1, e2), angle(-e1, e3), angle(-e2, -e3)], axis=1)
    w *= valid[:, None]
    idx = tri.reshape(-1)
    wf = w.reshape(-1)
    Sr = np.repeat(S, 3, axis=0) * wf[:, None]
    Tr = np.repeat(T, 3, axis=0) * wf[:, None]
    return _bincount3(idx, Sr, n_corners), _bincount3(idx, Tr, n_corners), np.bincount(idx, weights=wf, minlength=n_corners)


def _approximate_corners(pos, uv, poly_sizes):
    """Per-corner sums over the two polygon sides at the corner.

    Returns ``(vec_S, vec_T (L,3), num_S, den_S, num_T, den_T (L,))``.
    """
    prev, nxt = corner_neighbours(poly_sizes)
    sides = []
    for i0, i1 in ((prev, None), (None, nxt)):
        a = np.arange(pos.shape[0]) if i0 is None else i0
        b = np.arange(pos.shape[0]) if i1 is None else i1
        e = pos[b] - pos[a]
        sides.append((_normalize(e), _norm(e), uv[b] - uv[a]))
    vec_S = sum(u * d[:, 0:1] for u, _, d in sides)
    vec_T = sum(u * d[:, 1:2] for u, _, d in sides)
    num_S = sum(l * np.abs(d[:, 0]) for _, l, d in sides)
    num_T = sum(l * np.abs(d[:, 1]) for _, l, d in sides)
    den_S = sum(d[:, 0] ** 2 for _, _, d in sides)
    den_T = sum(d[:, 1] ** 2 for _, _, d in sides)
    return vec_S, vec_T, num_S, den_S, num_T, den_T


def _validate(positions, corner_verts, poly_sizes, uvs, normals):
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
    uv = np.asarray(uvs, dtype=np.float64).reshape(-1, 2)
    nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    if uv.shape[0] != n_corners:
        raise MeshError(f"{uv.shape[0]} UVs for {n_corners} corners")
    if nrm.shape[0] != n_corners:
        raise MeshError(f"{nrm.shape[0]} normals for {n_corners} corners")
    for name, arr in (("positions", pos), ("UVs", uv), ("normals", nrm)):
        if not np.isfinite(arr).all():
            raise MeshError(f"mesh {name} contain NaN or infinite values")
    return pos, cv, sizes, uv, nrm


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
    pos_v, cv, sizes, uv, nrm = _validate(positions, corner_verts, poly_sizes, uvs, normals)
    L = cv.size
    up = np.tile([0.0, 0.0, 1.0], (L, 1))
    n = _normalize(nrm, fallback=up)
    cheat_s, cheat_t = cheat_frames(n)

    if method == "CHEAT":
        S, T = cheat_s, cheat_t
    else:
        pos = pos_v[cv]
        if method == "LENGYEL":
            cS, cT, cw = _lengyel_corners(pos, uv, sizes, L)
            has = cw > 0.0
        else:
            vS, vT, nS, dS, nT, dT = _approximate_corners(pos, uv, sizes)
            cS, cT = vS, vT
            has = (dS > 0.0) & (dT > 0.0) & (_norm(vS) > _TINY) & (_norm(vT) > _TINY)
        handed = np.sign(_dot(_cross(n, cS), cT)).astype(np.int64) * has

        # Position identity: quantised coordinates, so split vertices at one place merge.
        pos_id = _group_ids(list(_quantize(pos_v, POSITION_QUANTUM).T))[cv]
        keys = [pos_id, *_quantize(uv, UV_QUANTUM).T, *_quantize(n, NORMAL_QUANTUM).T, handed]
        gid = _group_ids(keys)
        G = int(gid.max()) + 1
        if method == "LENGYEL":
            gw = np.bincount(gid, weights=cw, minlength=G)
            gS = _bincount3(gid, cS, G)
            gT = _bincount3(gid, cT, G)
            inv_w = np.where(gw > 0, 1.0 / np.where(gw > 0, gw, 1.0), 0.0)
            S = (gS * inv_w[:, None])[gid]
            T = (gT * inv_w[:, None])[gid]
            ok = (gw > 0)[gid]
        else:
            w = has.astype(np.float64)
            gvS = _bincount3(gid, vS * w[:, None], G)
            gvT = _bincount3(gid, vT * w[:, None], G)
            lenS = np.bincount(gid, weights=nS * w, minlength=G) / np.maximum(np.bincount(gid, weights=dS * w, minlength=G), _TINY)
            lenT = np.bincount(gid, weights=nT * w, minlength=G) / np.maximum(np.bincount(gid, weights=dT * w, minlength=G), _TINY)
            S = (_normalize(gvS) * lenS[:, None])[gid]
            T = (_normalize(gvT) * lenT[:, None])[gid]
            ok = (np.bincount(gid, weights=w, minlength=G) > 0)[gid] & (_norm(S) > _TINY) & (_norm(T) > _TINY)

        if not ok.all():
            S, T = _fill_missing(S, T, ok, sizes, pos_id, cheat_s, cheat_t)

    sign = np.sign(_dot(_cross(n, S), T))
    sign[sign == 0] = 1.0
    if space == "TEXTURE":
        return TangentFrames(S, T, sign)

    # Gram-Schmidt against the corner normal; where S is (nearly) along N,
    # rebuild the tangent from T (t' ~ sign * T x N), else the cheat frame.
    Sp = S - n * _dot(n, S)[:, None]
    ok = _norm(Sp) > 1e-9 * np.maximum(_norm(S), _TINY)
    t = _normalize(np.where(ok[:, None], Sp, sign[:, None] * _cross(T, n)))
    bad = _norm(t) < 0.5
    if bad.any():
        t[bad] = cheat_s[bad]
    b = sign[:, None] * _cross(n, t)
    return TangentFrames(t, b, sign)


def _fill_missing(S, T, ok, sizes, pos_id, cheat_s, cheat_t):
    """Frames for corners without contribution: polygon mean, position mean, cheat."""
    S = S.copy()
    T = T.copy()
    w = ok.astype(np.float64)
    for group in (corner_polygons(sizes), pos_id):
        if ok.all():
            break
        G = int(group.max()) + 1
        cnt = np.bincount(group, weights=w, minlength=G)
        mS = _bincount3(group, S * w[:, None], G)
        mT = _bincount3(group, T * w[:, None], G)
        take = (~ok) & (cnt[group] > 0)
        c = cnt[group][take][:, None]
        S[take] = mS[group][take] / c
        T[take] = mT[group][take] / c
        good = (_norm(S) > _TINY) & (_norm(T) > _TINY)
        ok = ok | (take & good)
        w = ok.astype(np.float64)
    if not ok.all():
        S[~ok] = cheat_s[~ok]
        T[~ok] = cheat_t[~ok]
    return S, T
