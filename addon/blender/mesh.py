# SPDX-License-Identifier: GPL-3.0-or-later
"""Mesh arrays in and tangent attributes out (bpy glue for core/tangents.py).

Everything moves with ``foreach_get`` / ``foreach_set`` into typed numpy
buffers. Frames are written as CORNER-domain FLOAT_VECTOR attributes
``bumpkit_tangent`` and ``bumpkit_bitangent`` in object space.

Edit Mode: a mesh in Edit Mode keeps its edits in the BMesh, and attributes
written to ``Mesh`` data would be overwritten when Edit Mode is left.
:func:`object_mode` leaves Edit Mode for the duration (which writes the edits
into the mesh first) and goes back afterwards.
"""

import contextlib

import bpy
import numpy as np

from ..core import tangents as core_tangents
from ..core.errors import MeshError
from . import compat
from ..core import constants
from ..core.constants import BITANGENT_ATTR, TANGENT_ATTR  # noqa: F401 - the attribute names

#: CORNER FLOAT_VECTOR (|S|, |T|, 0): object units per UV unit along s and t
#: (LENGYEL's texture-space lengths), written with every frame so that a
#: tangent-space normal map baked for a physical height can be rescaled.
UV_SCALE_ATTR = constants.UV_SCALE_ATTR
METHODS = core_tangents.METHODS + ("MIKKTSPACE",)
SPACES = core_tangents.SPACES


def uv_map_name(mesh, uv_map=None):
    """Name of the UV map to use: ``uv_map`` if given, else the active render UV map.

    Raises MeshError when the mesh has no UV map or not the one asked for.
    """
    layers = mesh.uv_layers
    if len(layers) == 0:
        raise MeshError(f"mesh '{mesh.name}' has no UV map: add one (UV > Unwrap) before computing tangents")
    if uv_map:
        if uv_map not in layers:
            names = ", ".join(layer.name for layer in layers)
            raise MeshError(f"mesh '{mesh.name}' has no UV map '{uv_map}' (it has: {names})")
        return uv_map
    for layer in layers:
        if layer.active_render:
            return layer.name
    return layers.active.name if layers.active else layers[0].name


def _polygon_sizes(mesh, L, P):
    """Corners per polygon, ``(P,) int32``.

    ``polygons.foreach_get("loop_total")`` goes through RNA per polygon (24 ms
    for 250,000 quads, measured on 5.0.1, most of the mesh reading). Blender's
    cached triangulation is read in bulk instead (0.1 ms): a polygon of n
    corners has n - 2 triangles. Should the counts not add up (a polygon with
    fewer than 3 corners), the slow path gives the true sizes.
    """
    tri_polys = compat.loop_triangle_polygons(mesh)
    if tri_polys is not None:
        tp = np.empty(len(tri_polys), dtype=np.int32)
        tri_polys.foreach_get("value", tp)
        sizes = np.bincount(tp, minlength=P).astype(np.int32) + 2
        if sizes.size == P and int(sizes.sum()) == L:
            return sizes
    sizes = np.empty(P, dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    return sizes


def read_arrays(mesh, uv_map=None):
    """Arrays for :func:`core.tangents.compute_tangents`.

    Returns
    -------
    dict with ``positions`` (V, 3) float32, ``corner_verts`` (L,) int32,
    ``poly_sizes`` (P,) int32, ``uvs`` (L, 2) float32, ``normals`` (L, 3) float32,
    ``uv_map`` (str).

    Raises MeshError for a mesh without faces or UVs.
    """
    if len(mesh.polygons) == 0:
        raise MeshError(f"mesh '{mesh.name}' has no faces: tangent frames need polygons")
    name = uv_map_name(mesh, uv_map)
    V, L, P = len(mesh.vertices), len(mesh.loops), len(mesh.polygons)
    # The generic attributes are read in bulk, about 100 times faster than the
    # per-element vertices["co"] / loops["vertex_index"] paths (measured, 5.0.1).
    positions = np.empty(V * 3, dtype=np.float32)
    attr = mesh.attributes.get("position")
    if attr is not None and attr.domain == "POINT" and attr.data_type == "FLOAT_VECTOR":
        attr.data.foreach_get("vector", positions)
    else:  # pragma: no cover - older Blender
        mesh.vertices.foreach_get("co", positions)
    corner_verts = np.empty(L, dtype=np.int32)
    attr = mesh.attributes.get(".corner_vert")
    if attr is not None and attr.domain == "CORNER" and attr.data_type == "INT":
        attr.data.foreach_get("value", corner_verts)
    else:  # pragma: no cover - older Blender
        mesh.loops.foreach_get("vertex_index", corner_verts)
    poly_sizes = _polygon_sizes(mesh, L, P)
    uvs = np.empty(L * 2, dtype=np.float32)
    mesh.uv_layers[name].uv.foreach_get("vector", uvs)
    normals = np.empty(L * 3, dtype=np.float32)
    compat.corner_normals(mesh, normals)
    return {
        "positions": positions.reshape(V, 3),
        "corner_verts": corner_verts,
        "poly_sizes": poly_sizes,
        "uvs": uvs.reshape(L, 2),
        "normals": normals.reshape(L, 3),
        "uv_map": name,
    }


def _corner_vector_attribute(mesh, name):
    attr = mesh.attributes.get(name)
    if attr is not None and (attr.domain != "CORNER" or attr.data_type != "FLOAT_VECTOR"):
        mesh.attributes.remove(attr)
        attr = None
    if attr is None:
        attr = mesh.attributes.new(name, "FLOAT_VECTOR", "CORNER")
    return attr


def write_frames(mesh, tangent, bitangent):
    """Store ``(L, 3)`` arrays as the CORNER attributes ``bumpkit_tangent`` / ``bumpkit_bitangent``."""
    L = len(mesh.loops)
    for name, data in ((TANGENT_ATTR, tangent), (BITANGENT_ATTR, bitangent)):
        data = np.ascontiguousarray(data, dtype=np.float32).reshape(-1)
        if data.size != L * 3:
            raise MeshError(f"{data.size // 3} frame vectors for {L} corners of mesh '{mesh.name}'")
        # Look the attribute up again after each creation: adding an attribute
        # can reallocate the collection and invalidate earlier references.
        _corner_vector_attribute(mesh, name)
        mesh.attributes[name].data.foreach_set("vector", data)
    # Tag for the depsgraph only: Mesh.update() would also throw away the cached
    # normals and triangulation, which new attributes leave valid, and the next
    # read (ours, or Blender's calc_tangents) would pay ~40 ms per 1M corners
    # to rebuild them (measured, 5.0.1).
    mesh.update_tag()


def read_frames(mesh):
    """``(tangent, bitangent)`` as stored, each ``(L, 3)`` float32 (KeyError if missing)."""
    L = len(mesh.loops)
    out = []
    for name in (TANGENT_ATTR, BITANGENT_ATTR):
        buf = np.empty(L * 3, dtype=np.float32)
        mesh.attributes[name].data.foreach_get("vector", buf)
        out.append(buf.reshape(L, 3))
    return tuple(out)


def mikktspace_frames(mesh, uv_map=None):
    """Blender's MikkTSpace: ``(tangent, bitangent, sign)`` with ``b = sign * (N x t)``.

    Raises MeshError where Blender refuses the mesh (n-gons, no UVs, no faces).
    """
    if len(mesh.polygons) == 0:
        raise MeshError(f"mesh '{mesh.name}' has no faces: tangent frames need polygons")
    name = uv_map_name(mesh, uv_map)
    sizes = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    if (sizes > 4).any():
        raise MeshError(
            f"mesh '{mesh.name}' has {int((sizes > 4).sum())} n-gon(s): Blender's MikkTSpace accepts only "
            "triangles and quads; triangulate, or use LENGYEL, APPROXIMATE or CHEAT, which accept n-gons"
        )
    try:
        mesh.calc_tangents(uvmap=name)
    except RuntimeError as exc:
        raise MeshError(f"Blender's MikkTSpace refused mesh '{mesh.name}': {exc}") from None
    L = len(mesh.loops)
    t = np.empty(L * 3, dtype=np.float32)
    s = np.empty(L, dtype=np.float32)
    n = np.empty(L * 3, dtype=np.float32)
    mesh.loops.foreach_get("tangent", t)
    mesh.loops.foreach_get("bitangent_sign", s)
    # corner_normals: the same values as loops "normal", read in bulk
    # (1.7 ms vs 75 ms for 1M corners, measured on 5.0.1)
    compat.corner_normals(mesh, n)
    mesh.free_tangents()
    t = t.reshape(L, 3).astype(np.float64)
    n = n.reshape(L, 3).astype(np.float64)
    s = s.astype(np.float64)
    return t, s[:, None] * np.cross(n, t), s


def compute_frames(mesh, method="LENGYEL", space="TANGENT", uv_map=None):
    """Frames of ``mesh`` (Object Mode data) without writing them.

    MIKKTSPACE in TEXTURE space keeps Blender's directions and gives them the
    lengths of LENGYEL's S and T (Blender does not expose MikkTSpace's magnitudes).

    Returns ``(TangentFrames, uv_map_name)``.
    """
    if method not in METHODS:
        raise MeshError(f"unknown tangent method {method!r}; expected one of {METHODS}")
    if space not in SPACES:
        raise MeshError(f"unknown tangent space {space!r}; expected one of {SPACES}")
    arrays = read_arrays(mesh, uv_map)
    name = arrays.pop("uv_map")
    if method != "MIKKTSPACE":
        return core_tangents.compute_tangents(method=method, space=space, **arrays), name
    t, b, s = mikktspace_frames(mesh, name)
    if space == "TEXTURE":
        ref = core_tangents.compute_tangents(method="LENGYEL", space="TEXTURE", **arrays)
        t = t * np.linalg.norm(ref.tangent, axis=1)[:, None]
        b = b * np.linalg.norm(ref.bitangent, axis=1)[:, None]
    return core_tangents.TangentFrames(t, b, s), name


def uv_scale(mesh, uv_map=None):
    """``(L, 3)`` float: (|S|, |T|, 0) per corner, LENGYEL's texture-space lengths."""
    arrays = read_arrays(mesh, uv_map)
    arrays.pop("uv_map")
    ref = core_tangents.compute_tangents(method="LENGYEL", space="TEXTURE", **arrays)
    out = np.zeros((len(mesh.loops), 3))
    out[:, 0] = np.linalg.norm(ref.tangent, axis=1)
    out[:, 1] = np.linalg.norm(ref.bitangent, axis=1)
    return out


def write_uv_scale(mesh, scale):
    """Store ``(L, 3)`` (|S|, |T|, 0) as the CORNER attribute ``bumpkit_uv_scale``."""
    data = np.ascontiguousarray(scale, dtype=np.float32).reshape(-1)
    if data.size != len(mesh.loops) * 3:
        raise MeshError(f"{data.size // 3} UV scales for {len(mesh.loops)} corners of mesh '{mesh.name}'")
    _corner_vector_attribute(mesh, UV_SCALE_ATTR)
    mesh.attributes[UV_SCALE_ATTR].data.foreach_set("vector", data)
    mesh.update_tag()


def store_tangents(mesh, method="LENGYEL", space="TANGENT", uv_map=None):
    """Compute and write the frames of ``mesh`` and its UV scale; returns the UV map name used."""
    frames, name = compute_frames(mesh, method, space, uv_map)
    write_frames(mesh, frames.tangent, frames.bitangent)
    if method == "LENGYEL" and space == "TEXTURE":
        scale = np.zeros((len(mesh.loops), 3))
        scale[:, 0] = np.linalg.norm(frames.tangent, axis=1)
        scale[:, 1] = np.linalg.norm(frames.bitangent, axis=1)
    else:
        scale = uv_scale(mesh, name)
    write_uv_scale(mesh, scale)
    return name


@contextlib.contextmanager
def object_mode(context=None):
    """Leave Edit Mode (all objects in it) for the block and return to it afterwards.

    Only the objects that were in Edit Mode go back into it: entering Edit Mode
    takes every selected mesh along, so the others are deselected for that
    moment and their selection restored.
    """
    context = context or bpy.context
    was_edit = context.mode == "EDIT_MESH"
    in_mode = [o.name for o in context.objects_in_mode] if was_edit else []
    if was_edit:
        bpy.ops.object.mode_set(mode="OBJECT")
    try:
        yield was_edit
    finally:
        if was_edit:
            layer = context.view_layer
            selected = [o for o in layer.objects if o.select_get()]
            for o in selected:
                if o.name not in in_mode:
                    o.select_set(False)
            for name in in_mode:
                obj = layer.objects.get(name)
                if obj is not None:
                    obj.select_set(True)
            bpy.ops.object.mode_set(mode="EDIT")
            for o in selected:
                o.select_set(True)


def new_mesh(name, positions, corner_verts, poly_sizes, uvs=None, smooth=True, validate=True):
    """A new mesh datablock from arrays (``foreach_set``, no per-element Python loop).

    positions (V, 3), corner_verts (L,), poly_sizes (P,), optional uvs (L, 2)
    stored as the UV map "UVMap". Used by benchmarks, tests and :func:`quad_grid`
    (``validate=False``: arrays known to be a valid mesh).
    """
    pos = np.ascontiguousarray(positions, dtype=np.float32).reshape(-1, 3)
    cv = np.ascontiguousarray(corner_verts, dtype=np.int32).reshape(-1)
    sizes = np.ascontiguousarray(poly_sizes, dtype=np.int32).reshape(-1)
    me = bpy.data.meshes.new(name)
    me.vertices.add(len(pos))
    me.loops.add(len(cv))
    me.polygons.add(len(sizes))
    me.vertices.foreach_set("co", pos.ravel())
    me.loops.foreach_set("vertex_index", cv)
    me.polygons.foreach_set("loop_start", (np.cumsum(sizes) - sizes).astype(np.int32))
    me.update(calc_edges=True)
    if uvs is not None:
        layer = me.uv_layers.new(name="UVMap")
        layer.uv.foreach_set("vector", np.ascontiguousarray(uvs, dtype=np.float32).ravel())
    if smooth:
        compat.shade_smooth(me)
    if validate:
        me.validate()
    return me


def quad_grid(mesh, cells, name):
    """A new mesh: the single quad of ``mesh`` cut into ``cells = (nx, ny)`` quads along its UVs.

    Positions and UVs are the quad's bilinear interpolation at ``(i / nx, j / ny)``; every new
    quad keeps the winding of the source and starts at its corner of smallest ``s + t``, so
    Blender's tessellation of an unfolded quad (first corner to third) takes its UV diagonal
    ``(s0, t0)-(s1, t1)``, as on the simple-subdivided plane. ``nx`` runs along the source's
    first side, where ``s`` changes. Face shading, UV map name and materials are kept.
    """
    if len(mesh.polygons) != 1 or len(mesh.loops) != 4:
        raise MeshError(f"mesh '{mesh.name}' is not a single quad")
    nx, ny = int(cells[0]), int(cells[1])
    if nx < 1 or ny < 1:
        raise MeshError(f"a quad grid needs at least one cell each way, got {cells}")
    uv_map = uv_map_name(mesh)
    corner_verts = np.empty(4, np.int64)
    mesh.loops.foreach_get("vertex_index", corner_verts)
    co = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)[corner_verts]
    uv = np.empty(8)
    mesh.uv_layers[uv_map].data.foreach_get("uv", uv)
    uv = uv.reshape(4, 2)
    k0 = int(np.argmin(uv.sum(axis=1)))
    order = (np.arange(4) + k0) % 4
    co, uv = co[order], uv[order]
    if abs(uv[1, 0] - uv[0, 0]) < abs(uv[3, 0] - uv[0, 0]):
        # s changes along the last side: walk the other way round so nx follows s (winding kept
        # by reading the corners 0, 3, 2, 1 and writing each quad's loops back in reverse).
        co, uv, flip = co[[0, 3, 2, 1]], uv[[0, 3, 2, 1]], True
    else:
        flip = False
    a = (np.arange(nx + 1) / nx)[None, :, None]
    b = (np.arange(ny + 1) / ny)[:, None, None]

    def bilinear(c):  # c[0] + a (c[1] - c[0]) + b (c[3] - c[0]) + a b (c[0] - c[1] + c[2] - c[3])
        return (c[0] + a * (c[1] - c[0]) + b * (c[3] - c[0]) + (a * b) * (c[0] - c[1] + c[2] - c[3])).reshape(-1, c.shape[1])

    positions, vert_uv = bilinear(co).astype(np.float32), bilinear(uv).astype(np.float32)
    idx = np.arange((nx + 1) * (ny + 1), dtype=np.int32).reshape(ny + 1, nx + 1)
    quads = np.empty((ny, nx, 4), dtype=np.int32)
    quads[..., 0], quads[..., 2] = idx[:-1, :-1], idx[1:, 1:]
    quads[..., 1], quads[..., 3] = (idx[1:, :-1], idx[:-1, 1:]) if flip else (idx[:-1, 1:], idx[1:, :-1])
    corner = quads.reshape(-1)
    # Built whole here (every quad valid, no duplicate), so Blender's validation is skipped.
    me = new_mesh(name, positions, corner, np.full(nx * ny, 4, dtype=np.int32), uvs=vert_uv[corner],
                  smooth=bool(mesh.polygons[0].use_smooth), validate=False)
    if uv_map != "UVMap":
        me.uv_layers["UVMap"].name = uv_map
    for mat in mesh.materials:
        me.materials.append(mat)
    return me
