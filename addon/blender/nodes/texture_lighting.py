# SPDX-License-Identifier: GPL-3.0-or-later
"""Texture-space lighting node group: Blinn-Phong of a normal map lit in (s, t, z).

``"BumpKit Texture-Space Lighting v1"`` moves the light and view vectors into
texture coordinates and lights the map's texture-space normal n' there, with
either the lecture's M_vt (S, T, N as rows: exact only for an orthonormal
frame) or the exact inverse of [S T N]. Definitions and the numpy reference:
:mod:`addon.core.lighting` (docs/user_guide.md, "Texture-space lighting").

Frame: S, T from the CORNER attributes ``bumpkit_tangent`` /
``bumpkit_bitangent`` in TEXTURE space (object space, with their lengths),
taken to world space by the object matrix (type-VECTOR transforms, the same
in both engines), and N the world-space shading normal (Geometry node). The
lighting runs in world space, so rotated and scaled objects are lit with the
world's angles. Front faces only (a back face sees its flipped normal).

Interface
---------
Inputs: ``Color`` (the map, Non-Color), ``Strength``, ``Hybrid Blue``,
``Baked Size`` (as the Normal Map groups, :mod:`.normal_map`: n' is the
texture-space normal that group would use), ``Light Direction`` (VECTOR,
world space, toward the light), ``Shininess`` (FLOAT, Blinn-Phong exponent p),
``Exact`` (FLOAT 0/1: 0 the lecture's rows, 1 the exact inverse; values in
between blend the two results).
Outputs: ``Diffuse`` = max(n^.L^, 0), ``Specular`` = max(n^.H^, 0) ** p (FLOAT).
The view vector is the Geometry node's Incoming (toward the eye).
"""

from . import common
from . import normal_map

GROUP = "BumpKit Texture-Space Lighting v1"
REVISION = 1


def _interface(group):
    normal_map.map_inputs(group, strength_hint="As the Normal Map groups: 0 the mesh's normal, 1 the map's",
                          size_hint="Physical bake: object units the map spanned along s and t; 0: as stored")
    common.add_socket(group, "Light Direction", "INPUT", "VECTOR", default=(0.0, 0.0, 1.0),
                      description="World-space direction toward the light")
    common.add_socket(group, "Shininess", "INPUT", "FLOAT", default=32.0, min_value=0.0, max_value=1000.0,
                      description="Blinn-Phong exponent")
    common.add_socket(group, "Exact", "INPUT", "FLOAT", default=1.0, min_value=0.0, max_value=1.0,
                      description="0: the lecture's M_vt (frame as rows), 1: the exact inverse of [S T N]")
    common.add_socket(group, "Diffuse", "OUTPUT", "FLOAT", description="max(n.L, 0)")
    common.add_socket(group, "Specular", "OUTPUT", "FLOAT", description="max(n.H, 0) ** Shininess")


def _to_world(b, v):
    node = b.node("ShaderNodeVectorTransform", label="object -> world (vector)",
                  vector_type="VECTOR", convert_from="OBJECT", convert_to="WORLD")
    b.link(v, node.inputs["Vector"])
    return node.outputs["Vector"]


def _lit(b, n, l_t, h_t, length, shininess):
    """(max(n.l / length, 0), max(n.h / length, 0) ** p) as sockets."""
    d = b.math("MAXIMUM", b.div(b.dot(n, l_t), length), 0.0)
    s = b.math("POWER", b.math("MAXIMUM", b.div(b.dot(n, h_t), length), 0.0), shininess)
    return d, s


def _rows(b, S, T, N, L, V, n_tex, shininess):
    """The lecture: v_t = normalize(M_vt v) with M_vt's rows S, T, N."""
    def to_texture(v):
        return b.normalize(b.combine(b.dot(S, v), b.dot(T, v), b.dot(N, v)))

    l_t = to_texture(L)
    h_t = b.normalize(b.vadd(l_t, to_texture(V)))
    return _lit(b, b.normalize(n_tex), l_t, h_t, 1.0, shininess)


def _inverse(b, S, T, N, L, V, n_tex, shininess):
    """Exact: v_t = [S T N]^-1 v (cofactors / det) and |n| = |[S T N]^-T n'|."""
    TxN, NxS, SxT = b.cross(T, N), b.cross(N, S), b.cross(S, T)
    det = b.dot(S, TxN)
    inv_det = b.div(1.0, det)

    def to_texture(v):
        return b.vscale(b.combine(b.dot(TxN, v), b.dot(NxS, v), b.dot(SxT, v)), inv_det)

    x, y, z = b.separate(n_tex)
    n_obj = b.vadd(b.vadd(b.vscale(TxN, x), b.vscale(NxS, y)), b.vscale(SxT, z))
    length = b.mul(b.vmath("LENGTH", n_obj), b.math("ABSOLUTE", inv_det))
    h = b.normalize(b.vadd(L, V))
    return _lit(b, n_tex, to_texture(L), to_texture(h), length, shininess)


def _build(group):
    _interface(group)
    b = common.TreeBuilder(group)
    gin = b.node("NodeGroupInput")
    b.next_column()
    x, y, z, _ = normal_map.decode_inputs(b, gin, normal_map.texture_factors)
    n_tex = b.combine(x, y, z)
    b.next_column()
    S = _to_world(b, normal_map.attribute(b, normal_map.TANGENT_ATTR))
    T = _to_world(b, normal_map.attribute(b, normal_map.BITANGENT_ATTR))
    geo = b.node("ShaderNodeNewGeometry")
    N = b.normalize(geo.outputs["Normal"])
    V = b.normalize(geo.outputs["Incoming"])
    L = b.normalize(gin.outputs["Light Direction"])
    shininess = gin.outputs["Shininess"]
    b.next_column()
    d_rows, s_rows = _rows(b, S, T, N, L, V, n_tex, shininess)
    b.next_column()
    d_inv, s_inv = _inverse(b, S, T, N, L, V, n_tex, shininess)
    b.next_column()
    exact = gin.outputs["Exact"]
    gout = b.node("NodeGroupOutput")
    b.link(b.mix_float(exact, d_rows, d_inv), gout.inputs["Diffuse"])
    b.link(b.mix_float(exact, s_rows, s_inv), gout.inputs["Specular"])


def ensure_texture_lighting_group():
    """The texture-space lighting group, built if missing or older."""
    return common.get_or_create(GROUP, REVISION, _build)
