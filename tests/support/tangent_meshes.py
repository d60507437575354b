# SPDX-License-Identifier: GPL-3.0-or-later
"""Analytic test surfaces for the tangent tests: arrays in core/tangents.py's layout.

Every builder returns a dict with positions (V, 3), corner_verts (L,),
poly_sizes (P,), uvs (L, 2), normals (L, 3) and the analytic S = dP/ds,
T = dP/dt at every corner (L, 3), from the parametrisation itself.
"""

import numpy as np


def grid(nu, nv, s0=0.0, s1=1.0, t0=0.0, t1=1.0):
    """Parameter grid: ``st`` (V, 2) vertex parameters, quads ``corner_verts`` (4 nu nv,), ``sizes``."""
    s = np.linspace(s0, s1, nu + 1)
    t = np.linspace(t0, t1, nv + 1)
    S, T = np.meshgrid(s, t, indexing="xy")
    st = np.stack([S.ravel(), T.ravel()], 1)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="xy")
    v0 = (j * (nu + 1) + i).ravel()
    cv = np.stack([v0, v0 + 1, v0 + nu + 2, v0 + nu + 1], 1).ravel()
    return st, cv, np.full(nu * nv, 4)


def plane(A, size=(3.0, 2.0), n=(4, 3), offset=(0.1, -0.2)):
    """Plane z = 0 of ``size`` with UV = A @ (x, y) + offset; S, T = columns of A^-1."""
    st, cv, sizes = grid(*n)
    xy = st * np.asarray(size)
    pos = np.c_[xy, np.zeros(len(xy))]
    A = np.asarray(A, dtype=np.float64)
    uv = (xy @ A.T + np.asarray(offset))[cv]
    inv = np.linalg.inv(A)
    L = cv.size
    S = np.tile([inv[0, 0], inv[1, 0], 0.0], (L, 1))
    T = np.tile([inv[0, 1], inv[1, 1], 0.0], (L, 1))
    return dict(positions=pos, corner_verts=cv, poly_sizes=sizes, uvs=uv,
                normals=np.tile([0.0, 0.0, 1.0], (L, 1)), S=S, T=T)


def sphere_zone(nu=48, nv=24, radius=1.5, t0=0.1, t1=0.9):
    """UV sphere between latitudes t0..t1 (poles left out); theta = 2 pi s, phi = pi t.

    P = R (sin(phi) cos(theta), sin(phi) sin(theta), -cos(phi)); the seam at s = 0 / 1
    has duplicated vertices at one position (as an unwrapped sphere has UV seams).
    """
    st, cv, sizes = grid(nu, nv, t0=t0, t1=t1)
    th = 2 * np.pi * st[:, 0]
    ph = np.pi * st[:, 1]
    pos = radius * np.stack([np.sin(ph) * np.cos(th), np.sin(ph) * np.sin(th), -np.cos(ph)], 1)
    uv = st[cv]
    th, ph = th[cv], ph[cv]
    N = np.stack([np.sin(ph) * np.cos(th), np.sin(ph) * np.sin(th), -np.cos(ph)], 1)
    S = 2 * np.pi * radius * np.stack([-np.sin(ph) * np.sin(th), np.sin(ph) * np.cos(th), 0 * th], 1)
    T = np.pi * radius * np.stack([np.cos(ph) * np.cos(th), np.cos(ph) * np.sin(th), np.sin(ph)], 1)
    return dict(positions=pos, corner_verts=cv, poly_sizes=sizes, uvs=uv, normals=N, S=S, T=T)


def cylinder(nu=32, nv=4, radius=0.7, height=2.0):
    """Cylinder P = (R cos 2 pi s, R sin 2 pi s, height t)."""
    st, cv, sizes = grid(nu, nv)
    th = 2 * np.pi * st[:, 0]
    pos = np.stack([radius * np.cos(th), radius * np.sin(th), height * st[:, 1]], 1)
    uv = st[cv]
    th = th[cv]
    N = np.stack([np.cos(th), np.sin(th), 0 * th], 1)
    S = 2 * np.pi * radius * np.stack([-np.sin(th), np.cos(th), 0 * th], 1)
    T = np.tile([0.0, 0.0, height], (cv.size, 1))
    return dict(positions=pos, corner_verts=cv, poly_sizes=sizes, uvs=uv, normals=N, S=S, T=T)


def mesh_args(m):
    return {k: m[k] for k in ("positions", "corner_verts", "poly_sizes", "uvs", "normals")}


def angle_deg(a, b):
    """Angle between rows of a and b in degrees, (L,)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c = np.einsum("ij,ij->i", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def tangent_space_reference(S, T, N):
    """Conventions' orthonormalisation of analytic S, T: (t', b', sign)."""
    t = S - N * np.einsum("ij,ij->i", N, S)[:, None]
    t /= np.linalg.norm(t, axis=1)[:, None]
    sign = np.sign(np.einsum("ij,ij->i", np.cross(N, S), T))
    return t, sign[:, None] * np.cross(N, t), sign
