# SPDX-License-Identifier: GPL-3.0-or-later
"""Texture-space lighting: the reference of the lighting node group and shader.

Texture space at a surface point has the basis S = dP/ds, T = dP/dt and the
unit normal N (docs/conventions.md). A texture-space normal map gives the
normal n' of the height field z(s, t) in (s, t, z) coordinates,
n' = (-z_s, -z_t, 1) up to length (z_s per UV unit). Lighting "in texture
space" moves the light vector L and the view vector V (unit, toward the light
and toward the eye) into those coordinates and dots them with n'.

Two ways to move a vector into texture coordinates:

``ROWS`` (the lecture's M_vt)
    M_vt has S, T, N as its rows: L_t = normalize(M_vt L) = normalize((S.L,
    T.L, N.L)), likewise V_t, and H_t = normalize(L_t + V_t). Exact only where
    S, T, N are orthonormal: then M_vt is the inverse of [S T N].

``INVERSE`` (exact)
    L_t = [S T N]^-1 L, the coordinates of L in the basis S, T, N. n' is a
    normal (a covector): its object-space vector is n = [S T N]^-T n', so
    n.L = n'.L_t exactly, and |n| = |[S T N]^-T n'| gives the length to divide
    by. H = normalize(L + V) is formed before the transform. The result is the
    object-space Blinn-Phong of the texture-space normal map, for any frame.

Blinn-Phong as used here: diffuse = max(n^.L^, 0), specular =
max(n^.H^, 0) ** p with H^ = normalize(L^ + V^) and the shininess p; no
Fresnel, no energy normalisation, no masking of the specular by the diffuse.

All functions take arrays of shape (..., 3) and broadcast.
"""

import numpy as np

FORMS = ("ROWS", "INVERSE")


def _normalize(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _dot(a, b):
    return np.sum(a * b, axis=-1)


def decode_normal(color, strength=1.0, hybrid_blue=0.0, baked_size=(0.0, 0.0)):
    """The texture-space normal n' (unnormalised) the lighting and Normal Map groups take from a map colour.

    color (..., 3) in [0, 1]: x, y, z = 2 c - 1 (a 'blue' hybrid map rebuilds
    z = sqrt(1 - x^2 - y^2), blended by ``hybrid_blue``); a physical bake's
    Baked Size (B_s, B_t) multiplies x and y (0: 1); then Blender's Normal Map
    strength rule ``(k x, k y, mix(1, z, min(k, 1)))``.
    """
    c = np.asarray(color, dtype=np.float64)
    x, y, z_map = 2 * c[..., 0] - 1, 2 * c[..., 1] - 1, 2 * c[..., 2] - 1
    z_blue = np.sqrt(np.maximum(1 - x * x - y * y, 0.0))
    z = z_map + hybrid_blue * (z_blue - z_map)
    fs, ft = (1.0 if b == 0 else float(b) for b in baked_size[:2])
    k = float(strength)
    w = min(k, 1.0)
    return np.stack([k * fs * x, k * ft * y, (1 - w) + w * z], axis=-1)


def frame_columns(S, T, N):
    """[S T N] (..., 3, 3) with S, T, N as columns."""
    return np.stack(np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (S, T, N))), axis=-1)


def to_texture_rows(v, S, T, N):
    """normalize(M_vt v), M_vt = rows S, T, N (the lecture's transform)."""
    return _normalize(np.stack([_dot(S, v), _dot(T, v), _dot(N, v)], axis=-1))


def _solve(M, v):
    """M^-1 v for (..., 3, 3) M and (..., 3) v, broadcast together."""
    v = np.asarray(v, dtype=np.float64)
    lead = np.broadcast_shapes(M.shape[:-2], v.shape[:-1])
    M = np.broadcast_to(M, lead + (3, 3))
    v = np.broadcast_to(v, lead + (3,))
    return np.linalg.solve(M, v[..., None])[..., 0]


def to_texture_inverse(v, S, T, N):
    """[S T N]^-1 v: the coordinates of v in the basis S, T, N (not normalised)."""
    return _solve(frame_columns(S, T, N), v)


def texture_normal_to_object(n_tex, S, T, N):
    """Unit object-space normal [S T N]^-T n' of a texture-space normal n'."""
    M = frame_columns(S, T, N)
    return _normalize(_solve(np.swapaxes(M, -1, -2), n_tex))


def blinn_phong(n, L, V, shininess):
    """``(diffuse, specular)`` of unit-length-agnostic n, L, V (all normalised here)."""
    n, L, V = _normalize(n), _normalize(L), _normalize(V)
    H = _normalize(L + V)
    return np.maximum(_dot(n, L), 0.0), np.maximum(_dot(n, H), 0.0) ** shininess


def texture_space_lighting(n_tex, S, T, N, L, V, shininess=32.0, form="INVERSE"):
    """Diffuse and specular of the texture-space normal ``n_tex`` lit in texture space.

    Parameters
    ----------
    n_tex : (..., 3) the texture-space normal n' (any length, z > 0)
    S, T, N : (..., 3) the frame, in the same space as L and V (N unit)
    L, V : (..., 3) toward the light and toward the eye (any length)
    shininess : Blinn-Phong exponent p
    form : 'ROWS' (the lecture's M_vt) or 'INVERSE' (exact)

    Returns
    -------
    (diffuse, specular) : arrays of shape (...)
    """
    if form not in FORMS:
        raise ValueError(f"unknown form {form!r}; expected one of {FORMS}")
    L, V = _normalize(L), _normalize(V)
    if form == "ROWS":
        Lt = to_texture_rows(L, S, T, N)
        Vt = to_texture_rows(V, S, T, N)
        return blinn_phong(n_tex, Lt, Vt, shininess)
    M = frame_columns(S, T, N)
    n_tex = np.asarray(n_tex, dtype=np.float64)
    length = np.linalg.norm(_solve(np.swapaxes(M, -1, -2), n_tex), axis=-1)
    Lt = to_texture_inverse(L, S, T, N)
    Ht = to_texture_inverse(_normalize(L + V), S, T, N)
    diffuse = np.maximum(_dot(n_tex, Lt) / length, 0.0)
    specular = np.maximum(_dot(n_tex, Ht) / length, 0.0) ** shininess
    return diffuse, specular


def object_space_lighting(n_tex, S, T, N, L, V, shininess=32.0):
    """The same Blinn-Phong with the texture-space normal map's object-space normal (the truth)."""
    return blinn_phong(texture_normal_to_object(n_tex, S, T, N), L, V, shininess)


def hemisphere(n_theta=9, n_phi=24, max_deg=80.0):
    """Unit directions (K, 3) over the upper hemisphere up to ``max_deg`` from +z (pole included)."""
    th = np.radians(np.linspace(0.0, max_deg, n_theta))[1:]
    ph = np.linspace(0.0, 2 * np.pi, n_phi, endpoint=False)
    th, ph = np.meshgrid(th, ph, indexing="ij")
    d = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1).reshape(-1, 3)
    return np.concatenate([[[0.0, 0.0, 1.0]], d])


def rows_error(S, T, N=(0.0, 0.0, 1.0), max_tilt_deg=45.0, max_light_deg=80.0):
    """Largest and mean |n.l| error of the ROWS form against the truth for one frame.

    Normals n' tilted up to ``max_tilt_deg`` and lights up to ``max_light_deg``
    from N, both sampled over the hemisphere (the texture-space normal is
    taken as given in (s, t, z) coordinates, as a map stores it).

    Returns ``(max_error, mean_error)`` of the diffuse term.
    """
    normals = hemisphere(7, 16, max_tilt_deg)
    lights = hemisphere(9, 24, max_light_deg)
    n = normals[:, None, :]
    L = lights[None, :, :]
    V = np.array([0.0, 0.0, 1.0])
    S, T, N = (np.asarray(v, dtype=np.float64) for v in (S, T, N))
    d_rows, _ = texture_space_lighting(n, S, T, N, L, V, form="ROWS")
    d_true, _ = object_space_lighting(n, S, T, N, L, V)
    err = np.abs(d_rows - d_true)
    return float(err.max()), float(err.mean())
