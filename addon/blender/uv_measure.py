# SPDX-License-Identifier: GPL-3.0-or-later
"""Mesh measurements the materials need: the UV map, object units per UV unit
and per texel (area-weighted over the mesh's triangles, foreach_get only).

UV Size: the parallax groups scale unit tangent frames by the object units
per UV unit along s and t. :func:`uv_size` measures it on the mesh (the
area-weighted mean of |dP/ds| and |dP/dt| over its triangles); it is exact
for UV maps with a uniform scale (planes, cylinders, boxes) and an average
elsewhere (a UV sphere's |dP/ds| shrinks toward the poles). Texture-space
attributes (``tangent_source='ATTRIBUTE'`` after the tangent operator's
texture-space mode) carry the exact per-corner lengths and use (1, 1).
"""

import math

import numpy as np

from ..core.constants import BITANGENT_ATTR, TANGENT_ATTR
from ..core.errors import BumpKitError, MeshError


def uv_name(mesh):
    layers = mesh.uv_layers
    if len(layers) == 0:
        raise MeshError(f"mesh '{mesh.name}' has no UV map: add one (UV > Unwrap) first")
    for layer in layers:
        if layer.active_render:
            return layer.name
    return layers.active.name if layers.active else layers[0].name


def triangles(mesh, uv_map):
    """Positions (n, 3, 3) and UVs (n, 3, 2) of the mesh's loop triangles."""
    mesh.calc_loop_triangles()
    nt = len(mesh.loop_triangles)
    if nt == 0:
        raise MeshError(f"mesh '{mesh.name}' has no faces")
    loops = np.empty(nt * 3, np.int32)
    mesh.loop_triangles.foreach_get("loops", loops)
    verts = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", verts)
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    mesh.uv_layers[uv_map].data.foreach_get("uv", uv)
    p = co.reshape(-1, 3)[verts[loops]].reshape(nt, 3, 3).astype(np.float64)
    t = uv.reshape(-1, 2)[loops].reshape(nt, 3, 2).astype(np.float64)
    return p, t


def _triangle_frames(mesh, uv_map=None):
    """``(S, T, cross)`` per loop triangle with a UV area: ``dP = S ds + T dt`` on two edges
    (Lengyel 2001) and the cross product of those edges (twice the area, along the normal)."""
    p, t = triangles(mesh, uv_map or uv_name(mesh))
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    det = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    ok = np.abs(det) > 1e-12
    r = 1.0 / det[ok]
    S = (e1[ok] * d2[ok, 1:2] - e2[ok] * d1[ok, 1:2]) * r[:, None]
    T = (e2[ok] * d1[ok, 0:1] - e1[ok] * d2[ok, 0:1]) * r[:, None]
    return S, T, np.cross(e1[ok], e2[ok])


def uv_size(mesh, uv_map=None):
    """Object units per UV unit along s and t: ``(|S|, |T|)`` area-weighted means.

    Per triangle, S and T solve ``dP = S ds + T dt`` on two edges (Lengyel
    2001); triangles with a degenerate UV area are left out.
    """
    S, T, cross = _triangle_frames(mesh, uv_map)
    if S.shape[0] == 0:
        raise MeshError(f"mesh '{mesh.name}': every face has a zero UV area")
    area = 0.5 * np.linalg.norm(cross, axis=1)
    w = area / area.sum() if area.sum() > 0 else np.full(area.shape, 1.0 / area.size)
    return float(np.sum(np.linalg.norm(S, axis=1) * w)), float(np.sum(np.linalg.norm(T, axis=1) * w))


def attribute_lengths(mesh):
    """Mean lengths of the stored tangent attributes, or None when missing."""
    out = []
    for name in (TANGENT_ATTR, BITANGENT_ATTR):
        attr = mesh.attributes.get(name)
        if attr is None or attr.domain != "CORNER" or attr.data_type != "FLOAT_VECTOR":
            return None
        buf = np.empty(len(mesh.loops) * 3, np.float32)
        attr.data.foreach_get("vector", buf)
        out.append(float(np.linalg.norm(buf.reshape(-1, 3), axis=1).mean()))
    return out


def frame_uv_size(mesh, uv_map, tangent_source):
    if tangent_source == "ATTRIBUTE":
        lengths = attribute_lengths(mesh)
        if lengths is None:
            raise MeshError(
                f"mesh '{mesh.name}' has no '{TANGENT_ATTR}' / '{BITANGENT_ATTR}' corner attributes: "
                "run BumpKit > Compute Tangents first, or use the MikkTSpace tangent source")
        su, sv = uv_size(mesh, uv_map)
        # Unit vectors are the tangent-space mode: scale them like MikkTSpace's.
        if abs(lengths[0] - 1.0) < 1e-3 and abs(lengths[1] - 1.0) < 1e-3:
            return su, sv
        return 1.0, 1.0
    return uv_size(mesh, uv_map)


def texel_size(mesh, image, uv_map=None):
    """Object units one texel of ``image`` spans: sqrt(|S|/W * |T|/H) (one number for k = H / texel)."""
    su, sv = uv_size(mesh, uv_map)
    w, h = image.size
    if w == 0 or h == 0:
        raise BumpKitError(f"image {image.name!r} has no pixels")
    return math.sqrt((su / w) * (sv / h))


def planar_frame(mesh, uv_map=None, tolerance_deg=1.0):
    """``(S, T, N)`` object space, area-weighted means over the triangles, when the mesh is one flat
    plane mapped with one linear UV frame (every triangle's S, T and normal within ``tolerance_deg``
    of the means); None otherwise (curved, folded or unevenly mapped)."""
    S, T, cross = _triangle_frames(mesh, uv_map)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    ok = area > 0.0
    if not ok.any():
        return None
    S, T = S[ok], T[ok]
    N = cross[ok] / (2.0 * area[ok, None])
    w = area[ok] / area[ok].sum()
    cos_tol = math.cos(math.radians(tolerance_deg))
    means = []
    for v in (S, T, N):
        m = (v * w[:, None]).sum(axis=0)
        norm = np.linalg.norm(m)
        if norm == 0.0:
            return None
        lengths = np.linalg.norm(v, axis=1)
        if np.any((v @ (m / norm)) < cos_tol * lengths) or np.any(np.abs(lengths - norm) > 0.02 * norm):
            return None
        means.append(m)
    return tuple(means)
