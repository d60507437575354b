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
n_y, B holds the height, and n_z = sqrt(1 - n_x^2 - n_y^2)), ``Baked Size``
(VECTOR: for a map baked with physical strength k = H / texel_size, the object
units the whole map spanned at bake along s and t, texel_size * (width,
height), see :func:`baked_size`; 0, the default, uses the stored slopes as
they are).

Physical slopes
---------------
A physical bake stores slopes per texel scaled to object units at the baker's
texel size: x / z = -H dh/ds / (texel_size * width). The Displace modifier
with strength H shows z = H h(s, t), whose slope per UV unit is H dh/ds. So
with Baked Size B = (B_s, B_t):

- texture space: x and y are multiplied by B_s and B_t (slopes per UV unit,
  which the texture-space frame S, T turns into object units exactly);
- tangent space: by B_s / |S| and B_t / |T|, with |S|, |T| (object units per
  UV unit) from the CORNER attribute ``bumpkit_uv_scale`` that the tangent
  operator writes beside the frames (exact where S and T are orthogonal; a
  tangent-space map cannot hold the cross terms of skewed UVs). Where that
  attribute is missing (0), the stored slopes are used.

Without this, a map baked for the 2 x 2 plane at its own texel size shades
with half the tilt through the texture-space group (slope per UV unit read as
slope per object unit).
``Alpha`` (FLOAT, link the Image Texture's Alpha of an 'alpha' hybrid map, alpha
mode Channel Packed: its height).
Outputs: ``Normal`` (VECTOR, world-space shading normal for a BSDF's Normal
input), ``Height`` (FLOAT: the B channel with Hybrid Blue = 1, the height of a
'blue' hybrid map; else the Alpha input, the height of an 'alpha' hybrid map).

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
same in both engines) by cofactors.
Back faces: the Texture Coordinate normal is flipped there; like Blender's
Normal Map node (measured in both engines) the groups build the front-face
normal and negate it.
"""

from ...core.constants import BITANGENT_ATTR, TANGENT_ATTR, UV_SCALE_ATTR  # noqa: F401 - the attribute names
from . import common

TANGENT_GROUP = "BumpKit Normal Map v1"
TEXTURE_GROUP = "BumpKit Normal Map (Texture Space) v1"
# 2: Strength in the frame, as Blender's node; 3: back faces as Blender's node;
# 4: Baked Size (physical slopes); 5: Alpha input, Height of alpha hybrids
REVISION = 5


def map_inputs(group, strength_hint="0: the mesh's normal, 1: the map's normal, above 1: steeper",
               size_hint="Physical bake: object units the whole map spanned along s and t "
                         "(texel size times width and height); 0: slopes as stored"):
    """The inputs ``Color``, ``Strength``, ``Hybrid Blue`` and ``Baked Size`` that
    :func:`decode_inputs` reads (also the first inputs of the lighting group)."""
    common.add_socket(group, "Color", "INPUT", "COLOR", default=(0.5, 0.5, 1.0, 1.0),
                      description="Normal map colour, sampled as Non-Color data")
    common.add_socket(group, "Strength", "INPUT", "FLOAT", default=1.0, min_value=0.0, max_value=10.0,
                      description=strength_hint)
    common.add_socket(group, "Hybrid Blue", "INPUT", "FLOAT", default=0.0, min_value=0.0, max_value=1.0,
                      description="1: blue hybrid map (B holds height, n_z rebuilt from R and G)")
    common.add_socket(group, "Baked Size", "INPUT", "VECTOR", default=(0.0, 0.0, 0.0), description=size_hint)


def _interface(group):
    map_inputs(group)
    common.add_socket(group, "Alpha", "INPUT", "FLOAT", default=1.0, min_value=0.0, max_value=1.0,
                      description="Alpha of an alpha hybrid map (Channel Packed): its height")
    common.add_socket(group, "Normal", "OUTPUT", "VECTOR", description="World-space shading normal")
    common.add_socket(group, "Height", "OUTPUT", "FLOAT",
                      description="Height of a hybrid map: B with Hybrid Blue, else the Alpha input")


def decode_map(b, color, strength, hybrid_blue, factor_s=None, factor_t=None):
    """(x, y, z) of a map's normal in its frame and the raw B channel, as sockets.

    ``factor_s`` / ``factor_t`` (sockets or None) multiply the slopes x / z and
    y / z before the Strength rule (the physical rescaling). Shared by the
    lighting group (:mod:`.texture_lighting`).
    """
    r, g, bl = b.separate(color)
    x = b.madd(r, 2.0, -1.0)
    y = b.madd(g, 2.0, -1.0)
    z_map = b.madd(bl, 2.0, -1.0)
    rest = b.sub(b.sub(1.0, b.mul(x, x)), b.mul(y, y))
    z_blue = b.math("SQRT", b.math("MAXIMUM", rest, 0.0))
    z = b.mix_float(hybrid_blue, z_map, z_blue)
    if factor_s is not None:
        x = b.mul(x, factor_s)
    if factor_t is not None:
        y = b.mul(y, factor_t)
    # Strength as Blender's Normal Map node applies it (measured in Cycles and
    # Eevee, bpy 5.0.1): (k x, k y, mix(1, z, min(k, 1))) in the frame, unnormalised.
    k = strength
    x = b.mul(x, k)
    y = b.mul(y, k)
    z = b.mix_float(b.math("MINIMUM", k, 1.0), 1.0, z)
    return x, y, z, bl


def texture_factors(b, baked_size):
    """Texture space: (B_s, B_t), each 1 where 0 (no physical bake)."""
    bs, bt, _ = b.separate(baked_size)
    return tuple(b.add(v, b.math("COMPARE", v, 0.0, 0.0)) for v in (bs, bt))


def _tangent_factors(b, baked_size):
    """Tangent space: (B_s / |S|, B_t / |T|), each 1 where B or the UV scale is 0."""
    bs, bt, _ = b.separate(baked_size)
    ls, lt, _ = b.separate(attribute(b, UV_SCALE_ATTR))
    out = []
    for B, length in ((bs, ls), (bt, lt)):
        valid = b.mul(b.math("GREATER_THAN", B, 0.0), b.math("GREATER_THAN", length, 0.0))
        out.append(b.mix_float(valid, 1.0, b.div(B, length)))
    return tuple(out)


def decode_inputs(b, gin, factors):
    """:func:`decode_map` of a group input with :func:`map_inputs`, the slopes
    rescaled by ``factors(b, baked_size)`` (:func:`texture_factors` or the
    tangent-space ones); returns (x, y, z, B) as sockets."""
    scale = factors(b, gin.outputs["Baked Size"])
    return decode_map(b, gin.outputs["Color"], gin.outputs["Strength"], gin.outputs["Hybrid Blue"], *scale)


def _front_normal(b):
    """Object-space shading normal of the front face, and f = +1 front / -1 back.

    The Texture Coordinate normal is flipped on back faces; Blender's Normal Map
    node (both engines, measured) builds the front-face result and negates it
    there, and so do these groups (multiply by f before and after).
    """
    f = b.madd(b.node("ShaderNodeNewGeometry").outputs["Backfacing"], -2.0, 1.0)
    n = b.node("ShaderNodeTexCoord").outputs["Normal"]
    return b.vscale(n, f), f


def attribute(b, name):
    """An Attribute node's Vector output (GEOMETRY; object space in both engines)."""
    node = b.node("ShaderNodeAttribute", label=name, attribute_type="GEOMETRY", attribute_name=name)
    return node.outputs["Vector"]


#: The inverse-transpose normal transform (shared with the marching groups).
object_to_world_normal = common.object_to_world_normal


def _finish(b, group_in, group_out, n_obj, height):
    """Object-space normal -> world, outputs."""
    b.next_column()
    b.link(common.object_to_world_normal(b, n_obj), group_out.inputs["Normal"])
    b.link(height, group_out.inputs["Height"])


def _build(group, factors, frame_normal):
    """The shared body: decode the colour with the physical ``factors``, read the
    frame, ``frame_normal`` -> n_obj, to world."""
    _interface(group)
    b = common.TreeBuilder(group)
    gin = b.node("NodeGroupInput")
    b.next_column()
    x, y, z, blue = decode_inputs(b, gin, factors)
    height = b.mix_float(gin.outputs["Hybrid Blue"], gin.outputs["Alpha"], blue)
    b.next_column()
    S = attribute(b, TANGENT_ATTR)
    T = attribute(b, BITANGENT_ATTR)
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
    _build(group, _tangent_factors, _tangent_normal)


def _build_texture(group):
    _build(group, texture_factors, _texture_normal)


def ensure_normal_map_group(space="TANGENT"):
    """The normal-map group for ``space`` ('TANGENT' or 'TEXTURE'), built if missing or older."""
    if space == "TANGENT":
        return common.get_or_create(TANGENT_GROUP, REVISION, _build_tangent)
    if space == "TEXTURE":
        return common.get_or_create(TEXTURE_GROUP, REVISION, _build_texture)
    raise ValueError(f"unknown tangent space {space!r}; expected 'TANGENT' or 'TEXTURE'")


def baked_size(image):
    """The ``Baked Size`` of a physically baked map: texel_size * (width, height), or (0, 0, 0).

    Read from the image's custom properties (``bumpkit_texel_size``, written by
    ``bumpkit.bake_normal_map``), else from its file's header
    (``bumpkit:texel_size``, written by the bake command) when the image comes
    from a readable file. A map baked with a plain strength gives (0, 0, 0).
    """
    import os

    import bpy

    from ...io import bake as io_bake
    from ...io import imageio

    w, h = image.size
    found = io_bake.physical_from_metadata(dict(image.items()), (w, h), name=f"image '{image.name}'")
    if found is None and image.source == "FILE" and image.packed_file is None:
        path = bpy.path.abspath(image.filepath_raw or image.filepath)
        if path and os.path.isfile(path) and os.path.splitext(path)[1].lower() in imageio.READ_EXTENSIONS:
            data = imageio.read_image(path)
            found = io_bake.physical_from_metadata(data.metadata, (data.width, data.height), name=path)
    if found is None:
        return (0.0, 0.0, 0.0)
    return (found[2][0], found[2][1], 0.0)
