# SPDX-License-Identifier: GPL-3.0-or-later
"""Bilinear image sampling in shader nodes that is exact in Eevee as well as Cycles.

Why: in Eevee (bpy 5.0.1) an Image Texture node with *Linear* interpolation is
mipmapped whatever the anisotropic-filter preference, so at oblique views and
at parallax-shifted UVs it is not the bilinear sample that the numpy
reference (:func:`addon.core.texture.sample_bilinear`) and Cycles compute
(height errors of 0.07 to 0.36 measured on a 4x tiled 32 px map at 20 degrees;
tests/test_sampling_nodes.py measures it again). *Closest* reads the finest
level exactly in both engines, so the ``"EXACT"`` mode reads the four texels
around the sample point with Closest and weights them in Math nodes.

Formula (Blender's texel coordinates, rows counted bottom-up as Blender stores
them; the same sample as ``sample_bilinear``, which counts rows top-down)::

    x = s * W - 0.5,      y = t * H - 0.5
    i = floor(x),         j = floor(y)
    fx = x - i,           fy = y - j
    c(i, j) = ((i + 0.5) / W, (j + 0.5) / H)          # texel centres
    value = lerp(fy, lerp(fx, c00, c10), lerp(fx, c01, c11))

The four reads are taken at texel *centres*: Closest picks ``floor(u * W)``,
which is ambiguous only on texel borders, half a texel away from every point
read here. Wrapping is left to the Image Texture node's extension: a centre
outside [0, 1] (``i = -1`` or ``i = W``) is the neighbour texel under REPEAT
and the edge texel under EXTEND, exactly ``sample_bilinear``'s 'repeat' and
'clamp'.

Modes
-----
``"LINEAR"``
    One Image Texture read with Linear interpolation: the cheapest, exact in
    Cycles, mipmapped (wrong) in Eevee.
``"EXACT"``
    Four Closest reads and the weights: exact in both engines (4 texture
    reads and 15 more nodes per sample). In Cycles it gives the same values
    as LINEAR, so it is the safe choice for a material that serves both.

Channels
--------
``"LUMINANCE"`` (default height: Rec.709 luminance of RGB, which is the grey
value itself for a single-channel file since Blender spreads it to RGB),
``"R"``, ``"G"``, ``"B"``, ``"A"``, or ``"COLOR"`` (RGB as a vector and alpha,
both bilinear). The image must be Non-Color when it holds data (heights,
normals): this module does not change the user's image.

Measured with bpy 5.0.1 (tests/test_sampling_nodes.py, bench/bench_sampling.py)
---------------------------------------------------------------------------------
* EXACT in Eevee: within 4e-5 of ``sample_bilinear`` (float32 image), LINEAR
  up to 0.5 off (random 24 x 20 map, 3 x 3 tiles, 20 degrees). Cycles: both
  within 5e-6.
* A float image's ``use_half_precision`` is True by default, also for a
  32-bit EXR; Eevee then samples a half-float texture (errors up to 2.4e-4),
  Cycles does not. Set it to False on float height images for exactness.
* Cycles' SVM stack: a repeat zone of group reads compiles up to 16 EXACT or
  64 LINEAR reads (a shader too big renders black), and EXACT costs ~4x the
  render time of LINEAR there. Eevee's cost was the same within the noise.
* A material may carry two Material Output nodes with targets EEVEE and
  CYCLES: each engine compiles only its own, so EXACT groups under the EEVEE
  output never reach Cycles' SVM.

Public interface
----------------
:func:`sample_bilinear` emits the nodes into a tree (inline);
:func:`ensure_bilinear_group` gives a reusable node group per image, wrap,
mode and channel, "BumpKit Bilinear v1 [height.png]" (tags " clamp",
" linear", " R" ... before the image tag for non-default options), with input
"UV" (VECTOR) and output "Height" (FLOAT), or outputs "Color" (COLOR) and
"Alpha" (FLOAT) for channel COLOR; :func:`add_bilinear_node` puts such a group
node into a tree and links its UV. :func:`mode_for_engine` picks the cheapest
exact mode of an engine.
"""

import hashlib

import bpy

from ...core.errors import ImageReadError, InvalidImageError, check_choice
from . import common
from .common import TreeBuilder, add_socket
from ...core.constants import MAX_NAME_BYTES, REC709 as _REC709

VERSION = 1
REVISION = 1
MODES = ("EXACT", "LINEAR")
WRAPS = ("REPEAT", "CLAMP")
CHANNELS = ("LUMINANCE", "R", "G", "B", "A", "COLOR")
#: Rec.709 luma weights (conventions.md; the same as addon.core.image.REC709).
REC709 = _REC709
_EXTENSION = {"REPEAT": "REPEAT", "CLAMP": "EXTEND"}
# Blender's datablock names hold at most 255 bytes (bpy 5.0.1), 63 on 4.x; a
# longer group name would be cut and could then collide with another image's
# group, so names fit the smaller limit (common.MAX_NAME_BYTES).
_MAX_NAME_BYTES = MAX_NAME_BYTES


def _check(image, wrap, mode, channel):
    """Normalise and validate the options; returns ``(wrap, mode, channel)`` upper-cased."""
    wrap = str(wrap).upper()
    mode = str(mode).upper()
    # None is the conventions' default height (the --channel option unset).
    channel = "LUMINANCE" if channel is None else str(channel).upper()
    for value, allowed, what in ((wrap, WRAPS, "wrap"), (mode, MODES, "sampling mode"), (channel, CHANNELS, "channel")):
        check_choice(value, allowed, what, ValueError)
    if image is None:
        raise InvalidImageError("no image to sample (None)")
    if not isinstance(image, bpy.types.Image):
        raise InvalidImageError(f"expected a bpy.types.Image, got {type(image).__name__}")
    if image.source == "TILED":
        # The texel-centre arithmetic assumes one tile in [0, 1]^2.
        raise InvalidImageError(f"image {image.name!r} is a UDIM tiled image; exact sampling needs a single tile")
    w, h = image.size
    if w == 0 or h == 0:
        source = image.filepath_raw or image.name
        raise ImageReadError(f"image {image.name!r} has no pixels (file {source!r} missing or unreadable)")
    return wrap, mode, channel


def mode_for_engine(engine):
    """``"LINEAR"`` for Cycles (its Linear is the exact bilinear), ``"EXACT"`` for any other engine."""
    return "LINEAR" if engine == "CYCLES" else "EXACT"


def _builder(tree):
    if isinstance(tree, TreeBuilder):
        return tree
    if isinstance(tree, bpy.types.NodeTree):
        return TreeBuilder(tree)
    raise TypeError(f"expected a TreeBuilder or a node tree, got {type(tree).__name__}")


def _read(b, image, uv, interpolation, wrap):
    """One Image Texture node reading ``image`` at ``uv``; returns the node."""
    tex = b.node("ShaderNodeTexImage", interpolation=interpolation, extension=_EXTENSION[wrap])
    tex.image = image
    b.set_input(tex.inputs["Vector"], uv)
    return tex


def _extract(b, tex, channel):
    """The wanted value of one read: a FLOAT socket, or ``(rgb, alpha)`` for COLOR."""
    if channel == "LUMINANCE":
        return b.dot(tex.outputs["Color"], REC709)
    if channel == "A":
        return tex.outputs["Alpha"]
    if channel == "COLOR":
        return tex.outputs["Color"], tex.outputs["Alpha"]
    # A dot product with the channel's unit vector (exact for finite colours) rather than a
    # Separate Color node: it compiles like the luminance read, and a march reading B through
    # Separate Color overflowed Cycles' SVM stack (POM, 32 steps, bpy 5.0.1) where luminance fits.
    unit = tuple(1.0 if c == channel else 0.0 for c in "RGB")
    return b.dot(tex.outputs["Color"], unit)


def _weigh(b, fx, fy, v00, v10, v01, v11, vector=False):
    """Bilinear weights: lerp(fy, lerp(fx, v00, v10), lerp(fx, v01, v11))."""
    mix = b.mix_vector if vector else b.mix_float
    lower = mix(fx, v00, v10)
    upper = mix(fx, v01, v11)
    return mix(fy, lower, upper)


def sample_bilinear(tree, image, uv, *, wrap="REPEAT", mode="EXACT", channel="LUMINANCE"):
    """Emit nodes that sample ``image`` bilinearly at ``uv``; returns the output socket(s).

    Parameters
    ----------
    tree : TreeBuilder or bpy.types.NodeTree (a material's tree or a group)
    image : bpy.types.Image
        Referenced by the Image Texture node(s) made here (Non-Color for data).
    uv : NodeSocket (VECTOR) or a constant ``(s, t, 0)``
        Blender texture coordinates; z is ignored.
    wrap : {"REPEAT", "CLAMP"}
        ``sample_bilinear``'s 'repeat' / 'clamp' (Blender's REPEAT / EXTEND).
    mode : {"EXACT", "LINEAR"}
        EXACT: four Closest reads weighted in Math nodes (exact in Eevee and
        Cycles); LINEAR: one Linear read (exact in Cycles only).
    channel : {"LUMINANCE", "R", "G", "B", "A", "COLOR"} or None (= LUMINANCE)

    Returns
    -------
    NodeSocket (FLOAT) for a scalar channel; for "COLOR" a tuple
    ``(rgb, alpha)``: rgb a VECTOR socket (link it into a Color input
    directly), alpha a FLOAT socket.
    """
    wrap, mode, channel = _check(image, wrap, mode, channel)
    b = _builder(tree)
    if mode == "LINEAR":
        return _extract(b, _read(b, image, uv, "Linear", wrap), channel)

    w, h = (float(v) for v in image.size)
    # Texel coordinates, rows bottom-up (Blender's); z is zeroed so that a
    # UV with z != 0 does not leak into the centres.
    xy = b.vmath("MULTIPLY_ADD", uv, (w, h, 0.0), (-0.5, -0.5, 0.0))
    ij = b.vmath("FLOOR", xy)
    fx, fy, _ = b.separate(b.vsub(xy, ij))
    c00 = b.vmath("MULTIPLY_ADD", ij, (1.0 / w, 1.0 / h, 0.0), (0.5 / w, 0.5 / h, 0.0))
    c10 = b.vadd(c00, (1.0 / w, 0.0, 0.0))
    c01 = b.vadd(c00, (0.0, 1.0 / h, 0.0))
    c11 = b.vadd(c00, (1.0 / w, 1.0 / h, 0.0))
    b.next_column()
    values = [_extract(b, _read(b, image, c, "Closest", wrap), channel) for c in (c00, c10, c01, c11)]
    b.next_column()
    if channel == "COLOR":
        rgb = _weigh(b, fx, fy, *(v[0] for v in values), vector=True)
        alpha = _weigh(b, fx, fy, *(v[1] for v in values))
        return rgb, alpha
    return _weigh(b, fx, fy, *values)


def group_name(image, *, wrap="REPEAT", mode="EXACT", channel="LUMINANCE"):
    """Name of the group :func:`ensure_bilinear_group` makes for these options."""
    wrap, mode, channel = _check(image, wrap, mode, channel)
    tags = ""
    if wrap != "REPEAT":
        tags += " clamp"
    if mode != "EXACT":
        tags += " linear"
    if channel != "LUMINANCE":
        tags += f" {channel}"
    name = f"BumpKit Bilinear v{VERSION}{tags} [{image.name}]"
    if len(name.encode("utf-8")) > _MAX_NAME_BYTES:
        digest = hashlib.sha1(image.name.encode("utf-8")).hexdigest()[:10]
        name = f"BumpKit Bilinear v{VERSION}{tags} [#{digest}]"
    return name


def ensure_bilinear_group(image, *, wrap="REPEAT", mode="EXACT", channel="LUMINANCE"):
    """The group "BumpKit Bilinear v1[ tags] [image]" (made or reused); see the module docstring.

    Interface: input "UV" (VECTOR); output "Height" (FLOAT) for a scalar
    channel, or "Color" (COLOR) and "Alpha" (FLOAT) for ``channel="COLOR"``.
    A drop-in for a "UV -> Height" sampler group (one group node per read).
    """
    wrap, mode, channel = _check(image, wrap, mode, channel)
    name = group_name(image, wrap=wrap, mode=mode, channel=channel)

    def build(g):
        add_socket(g, "UV", "INPUT", "VECTOR", description="Texture coordinates (s, t); z is ignored")
        if channel == "COLOR":
            add_socket(g, "Color", "OUTPUT", "COLOR", description="Bilinear RGB")
            add_socket(g, "Alpha", "OUTPUT", "FLOAT", description="Bilinear alpha")
        else:
            add_socket(g, "Height", "OUTPUT", "FLOAT", description=f"Bilinear {channel.lower()}")
        b = TreeBuilder(g)
        gi = b.node("NodeGroupInput")
        b.next_column()
        out = sample_bilinear(b, image, gi.outputs["UV"], wrap=wrap, mode=mode, channel=channel)
        b.next_column()
        go = b.node("NodeGroupOutput")
        if channel == "COLOR":
            b.link(out[0], go.inputs["Color"])
            b.link(out[1], go.inputs["Alpha"])
        else:
            b.link(out, go.inputs["Height"])
        g["bumpkit_image"] = image.name
        g["bumpkit_size"] = tuple(image.size)
        g["bumpkit_sampling"] = f"{mode} {wrap} {channel}"

    # A group of this name may reference another image (the images were
    # renamed since it was built): never re-point it, since other materials
    # use it; take the next free or matching suffixed name instead.
    base, k = name, 1
    while not _serves(bpy.data.node_groups.get(name), image):
        k += 1
        name = common.fit_name(f"{base} #{k}")
    group = bpy.data.node_groups.get(name)
    if group is not None and tuple(group.get("bumpkit_size", ())) != tuple(image.size):
        # The image was resized or reloaded: the texel constants are stale.
        # Rebuilt in place, so every material using the group follows.
        group[common.REVISION_KEY] = -1
    return common.get_or_create(name, REVISION, build)


def _serves(group, image):
    """True if ``group`` is missing (free name) or samples ``image`` only."""
    if group is None:
        return True
    texs = [n for n in group.nodes if n.bl_idname == "ShaderNodeTexImage"]
    return bool(texs) and all(n.image == image for n in texs)


def add_bilinear_node(tree, image, uv, *, wrap="REPEAT", mode="EXACT", channel="LUMINANCE"):
    """A group node of :func:`ensure_bilinear_group` in ``tree``, ``uv`` linked.

    Returns the node's output socket: "Height" (FLOAT) for a scalar channel, or
    the tuple ``(Color, Alpha)`` for "COLOR" (the same shape of result as
    :func:`sample_bilinear`).
    """
    b = _builder(tree)
    group = ensure_bilinear_group(image, wrap=wrap, mode=mode, channel=channel)
    node = b.node("ShaderNodeGroup")
    node.node_tree = group
    b.set_input(node.inputs["UV"], uv)
    if channel is not None and str(channel).upper() == "COLOR":
        return node.outputs["Color"], node.outputs["Alpha"]
    return node.outputs["Height"]
