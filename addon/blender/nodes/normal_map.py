# SPDX-License-Identifier: GPL-3.0-or-later
"""Normal-map node groups that shade with BumpKit's stored tangent frames.

Groups
------
``"BumpKit Normal Map v1"`` (tangent space)
    Frame: the CORNER attributes ``bumpkit_tangent`` (t') and
    ``bumpkit_bitangent`` (b' = sign * (N x t')), as written by
    ``bumpkit.compute_tangents`` in TANGENT space (any method, MIKKTSPACE too).
    ``n_obj = x t' + y b' + z N``.
``"BumpKit Normal Map (Texture Space) v1"``
    Frame: S = dP/ds and T = dP/dt with their lengths (TEXTURE space). The map
    is read as the normal of a height field z(s, t) in (s, t, z) coordinates,
    n = (-z_s, -z_t, 1) up to length, whose surface ``P + z N`` has the normal
    ``(S + z_s N) x (T + z_t N) ~ x (T x N) + y (N x S) + z (S x T)``, i.e. the
    inverse transpose of [S T N] applied to n; multiplied by sign(det[S T N]) so
    that mirrored islands face outward. With orthonormal S, T this is exactly
    the tangent-space formula.

Interface (both groups)
-----------------------
Inputs: ``Color`` (COLOR, the map sampled Non-Color), ``Strength`` (FLOAT k,
default 1; Blender's Normal Map node rule, measured in both engines: the frame
coordinates become ``(k x, k y, mix(1, z, min(k, 1)))`` before normalising, so
k < 1 blends toward the mesh normal and k > 1 steepens the slopes),
``Hybrid Blue`` (FLOAT 0/1: 1 reads a 'blue' hybrid map, R and G hold n_x and
n_y, B holds the height, and n_z = sqrt(1 - n_x^2 - n_y^2)).
Outputs: ``Normal`` (VECTOR, world-space shading normal for a BSDF's Normal
input), ``Height`` (FLOAT, the B channel: the height of a 'blue' hybrid map).

Spaces (measured with bpy 5.0.1, tests/test_normal_map_group.py)
------------------------------------------------------------------
The Attribute node delivers the CORNER FLOAT_VECTOR attributes in *object
space* in both Cycles and Eevee: a rotated and non-uniformly scaled object
renders exactly the stored numbers. The Texture Coordinate node's Normal is
the object-space shading normal. The frame algebra therefore runs in object
space, and the result goes to world space by the inverse transpose of the
object matrix M (what Cycles' own Normal Map node does), so a non-uniformly
scaled or mirrored object gets the normal of its scaled surface (tested
against Blender's Normal Map node with negative and non-uniform scale).
The Vector Transform node of type NORMAL cannot do this portably: measured,
Eevee's applies M itself (normalize(M n)), Cycles' applies M^-T. The groups
build M^-T from three type-VECTOR transforms of the axes (M's columns, the
same in both engines) by cofactors (common.object_to_world_normal, which the
marching groups use too).
Back faces: the Texture Coordinate normal is flipped there; like Blender's
Normal Map node (measured in both engines) the groups build the front-face
normal and negate it.
"""

from ...core.constants import BITANGENT_ATTR, TANGENT_ATTR
from . import common

TANGENT_GROUP = "BumpKit Normal Map v1"
TEXTURE_GROUP = "BumpKit Normal Map (Texture Space) v1"
REVISION = 3  # 2: Strength in the frame, as Blender's node; 3: back faces as Blender's node


def _interface(group):
    common.add_socket(group, "Color", "INPUT", "COLOR", default=(0.5, 0.5, 1.0, 1.0),
                      description="Normal map colour, sampled as Non-Color data")
    common.add_socket(group, "Strength", "INPUT", "FLOAT", default=1.0, min_value=0.0, max_value=10.0,
                      description="0: the mesh's normal, 1: the map's normal, above 1: steeper")
    common.add_socket(group, "Hybrid Blue", "INPUT", "FLOAT", default=0.0, min_value=0.0, max_value=1.0,
                      description="1: blue hybrid map (B holds height, n_z rebuilt from R and G)")
    common.add_socket(group, "Normal", "OUTPUT", "VECTOR", description="World-space shading normal")
    common.add_socket(group, "Height", "OUTPUT", "FLOAT", description="The B channel (height of a blue hybrid map)")


def _decode(b, group_in):
    """(x, y, z) of the map's normal and the raw B channel, as sockets."""
    r, g, bl = b.separate(group_in.outputs["Color"])
    x = b.madd(r, 2.0, -1.0)
    y = b.madd(g, 2.0, -1.0)
    z_map = b.madd(bl, 2.0, -1.0)
    rest = b.sub(b.sub(1.0, b.mul(x, x)), b.mul(y, y))
    z_blue = b.math("SQRT", b.math("MAXIMUM", rest, 0.0))
    z = b.mix_float(group_in.outputs["Hybrid Blue"], z_map, z_blue)
    # Strength as Blender's Normal Map node applies it (measured in Cycles and
    # Eevee, bpy 5.0.1): (k x, k y, mix(1, z, min(k, 1))) in the frame, unnormalised.
    k = group_in.outputs["Strength"]
    x = b.mul(x, k)
    y = b.mul(y, k)
    z = b.mix_float(b.math("MINIMUM", k, 1.0), 1.0, z)
    return x, y, z, bl


def _front_normal(b):
    """Object-space shading normal of the front face, and f = +1 front / -1 back.

    The Texture Coordinate normal is flipped on back faces; Blender's Normal Map
    node (both engines, measured) builds the front-face result and negates it
    there, and so do these groups (multiply by f before and after).
    """
    f = b.madd(b.node("ShaderNodeNewGeometry").outputs["Backfacing"], -2.0, 1.0)
    n = b.node("ShaderNodeTexCoord").outputs["Normal"]
    return b.vscale(n, f), f


def _attribute(b, name):
    node = b.node("ShaderNodeAttribute", label=name, attribute_type="GEOMETRY", attribute_name=name)
    return node.outputs["Vector"]


def _finish(b, group_in, group_out, n_obj, height):
    """Object-space normal -> world, outputs."""
    b.next_column()
    b.link(common.object_to_world_normal(b, n_obj), group_out.inputs["Normal"])
    b.link(height, group_out.inputs["Height"])


def _build(group, frame_normal):
    """The shared body: decode the colour, read the frame, ``frame_normal`` -> n_obj, to world."""
    _interface(group)
    b = common.TreeBuilder(group)
    gin = b.node("NodeGroupInput")
    b.next_column()
    x, y, z, height = _decode(b, gin)
    b.next_column()
    S = _attribute(b, TANGENT_ATTR)
    T = _attribute(b, BITANGENT_ATTR)
    n, facing = _front_normal(b)  # object space
    n_obj = frame_normal(b, x, y, z, S, T, n, facing)
    b.next_column()
    gout = b.node("NodeGroupOutput")
    _finish(b, gin, gout, n_obj, height)


def _tangent_normal(b, x, y, z, t, bt, n, facing):
    """Tangent space: x t' + y b' + z N (the attributes hold t' and b')."""
    n_obj = b.vadd(b.vadd(b.vscale(t, x), b.vscale(bt, y)), b.vscale(n, z))
    return b.vscale(n_obj, facing)


def _texture_normal(b, x, y, z, S, T, n, facing):
    """Texture space: the inverse transpose of [S T N] applied to (x, y, z), outward on mirrored islands."""
    N = b.normalize(n)
    TxN = b.cross(T, N)
    NxS = b.cross(N, S)
    SxT = b.cross(S, T)
    handed = b.math("SIGN", b.dot(S, TxN))
    n_obj = b.vadd(b.vadd(b.vscale(TxN, x), b.vscale(NxS, y)), b.vscale(SxT, z))
    return b.vscale(n_obj, b.mul(handed, facing))


def _build_tangent(group):
    _build(group, _tangent_normal)


def _build_texture(group):
    _build(group, _texture_normal)


def ensure_normal_map_group(space="TANGENT"):
    """The normal-map group for ``space`` ('TANGENT' or 'TEXTURE'), built if missing or older."""
    if space == "TANGENT":
        return common.get_or_create(TANGENT_GROUP, REVISION, _build_tangent)
    if space == "TEXTURE":
        return common.get_or_create(TEXTURE_GROUP, REVISION, _build_texture)
    raise ValueError(f"unknown tangent space {space!r}; expected 'TANGENT' or 'TEXTURE'")
