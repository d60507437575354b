# SPDX-License-Identifier: GPL-3.0-or-later
"""Operator ``bumpkit.bake_normal_map``: a height image to a new normal or hybrid image.

The result is a NEW Non-Color image datablock (hybrid 'alpha' maps get the
alpha mode Channel Packed, as alpha is data). With ``filepath`` the encoded
map is also written to a file through :mod:`addon.imageio`, and the image
then reads that file. An existing image or file is never replaced unless
``overwrite`` is set.

The height is read from the image's file when the image comes unchanged from
a file on disk (exact codes, whatever its colour space); otherwise from its
pixels, which Blender may have colour-managed unless the image is Non-Color.
"""


import bpy
import numpy as np

from ..io import imageio
from ..blender import compat, images
from ..io.bake import bake_arrays, default_suffix, file_metadata, resolve_strength
from ..core.errors import BumpKitError
from ..ui.items import HYBRIDS, NORMAL_METHODS

_WRAPS = [("repeat", "Repeat", "The image tiles"), ("clamp", "Clamp", "The edge texel is repeated")]
_CONVENTIONS = [("opengl", "OpenGL", "Blender's convention (Y up)"),
                ("directx", "DirectX", "Green flipped (Y down)")]
_BITS = [("8", "8 bit", "8-bit integer codes"), ("16", "16 bit", "16-bit integer codes"),
         ("32", "32 bit float", "Float normals as they are")]
_CHANNELS = [("AUTO", "Auto", "Single channel as is, otherwise Rec.709 luminance of RGB"),
             ("R", "R", "Red"), ("G", "G", "Green"), ("B", "B", "Blue"), ("A", "A", "Alpha")]

# "//" (blend-relative) paths are resolved with bpy.path.abspath; Blender 4.5+
# wants that declared.
_PATH_OPTIONS = compat.PATH_OPTIONS

# The output properties of every image bake operator.
SAVE_TO = bpy.props.StringProperty(name="Save To", subtype="FILE_PATH", default="", options=_PATH_OPTIONS,
                                   description="Also write the map to this file (optional)")
OVERWRITE = bpy.props.BoolProperty(name="Overwrite", default=False,
                                   description="Replace an existing image of that name and an existing file")


def _stem(name):
    """An image name without its file extension."""
    return name.rsplit(".", 1)[0] if "." in name else name


class ImageBake:
    """What every image bake operator shares: invoke, execute and the refusals before any work.

    A subclass has ``output_name``, ``bits``, ``filepath`` and ``overwrite``
    properties, names the property of its source image in ``source_prop``, and
    implements ``_run()`` (returns the report's message, raises BumpKitError
    to refuse).
    """

    bl_options = {"REGISTER", "UNDO"}
    # the source image's property; "no <what> named ..."; "the output image ... would replace <role>"
    source_prop, source_what, source_role = "source_image", "image", "its source"

    def invoke(self, context, event):
        if not getattr(self, self.source_prop):
            space = getattr(context, "space_data", None)
            image = getattr(space, "image", None) if space is not None else None
            if image is not None:
                setattr(self, self.source_prop, image.name)
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        try:
            message = self._run()
        except BumpKitError as exc:
            # A warning, not an error: a refused input is reported and the
            # operator returns CANCELLED (an ERROR report raises in scripts).
            self.report({"WARNING"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, message)
        return {"FINISHED"}

    def _plan(self, suffix):
        """``(source image, output image name, absolute file path or "")``, refused before any work."""
        wanted = getattr(self, self.source_prop)
        source = bpy.data.images.get(wanted) if wanted else None
        if source is None:
            raise BumpKitError(f"no {self.source_what} named {wanted!r} in this file")
        name = self.output_name or _stem(source.name) + suffix
        if name == source.name:
            raise BumpKitError(f"the output image {name!r} would replace {self.source_role}")
        if name in bpy.data.images and not self.overwrite:
            raise BumpKitError(f"image {name!r} already exists; refusing to replace it (enable Overwrite)")
        path = bpy.path.abspath(self.filepath) if self.filepath else ""
        if path:
            imageio.check_bits(path, int(self.bits))
            imageio.check_writable(path, self.overwrite)
        return source, name, path


class BUMPKIT_OT_bake_normal_map(ImageBake, bpy.types.Operator):
    """Bake a normal map (or a hybrid map) from a height image into a new Non-Color image"""

    bl_idname = "bumpkit.bake_normal_map"
    bl_label = "Bake Normal Map from Height"
    source_prop, source_what, source_role = "height_image", "height image", "the height image"

    height_image: bpy.props.StringProperty(name="Height Image", description="Height image in this file")
    output_name: bpy.props.StringProperty(
        name="Output Name", description="Name of the new image (default: <height>_normal or _hybrid)")
    method: bpy.props.EnumProperty(name="Method", items=NORMAL_METHODS, default="central")
    strength: bpy.props.FloatProperty(name="Strength", default=1.0, description="k in normalize(-k b_s, -k b_t, 1)")
    use_physical: bpy.props.BoolProperty(
        name="Physical Size", default=False,
        description="Derive the strength from height scale / texel size (matches the Displace modifier)")
    height_scale: bpy.props.FloatProperty(name="Height Scale", default=0.05, unit="LENGTH",
                                          description="Object units of a height difference of 1")
    texel_size: bpy.props.FloatProperty(name="Texel Size", default=0.001, min=0.0, unit="LENGTH",
                                        description="Object units one texel spans")
    wrap: bpy.props.EnumProperty(name="Edges", items=_WRAPS, default="repeat")
    invert: bpy.props.BoolProperty(name="Invert", default=False, description="Depth map: flip the slopes")
    convention: bpy.props.EnumProperty(name="Convention", items=_CONVENTIONS, default="opengl")
    hybrid: bpy.props.EnumProperty(name="Map", items=HYBRIDS, default="none")
    bits: bpy.props.EnumProperty(name="Bits", items=_BITS, default="8")
    channel: bpy.props.EnumProperty(name="Height Channel", items=_CHANNELS, default="AUTO")
    filepath: SAVE_TO
    overwrite: OVERWRITE

    def draw(self, context):
        layout = self.layout
        layout.prop_search(self, "height_image", bpy.data, "images")
        layout.prop(self, "output_name")
        layout.prop(self, "hybrid")
        layout.prop(self, "method")
        layout.prop(self, "use_physical")
        if self.use_physical:
            layout.prop(self, "height_scale")
            layout.prop(self, "texel_size")
        else:
            layout.prop(self, "strength")
        layout.prop(self, "wrap")
        layout.prop(self, "invert")
        layout.prop(self, "convention")
        layout.prop(self, "channel")
        layout.prop(self, "bits")
        layout.prop(self, "filepath")
        layout.prop(self, "overwrite")

    def _run(self):
        source, name, path = self._plan(default_suffix(self.hybrid))
        bits = int(self.bits)
        if self.use_physical:
            kwargs = dict(height_scale=self.height_scale, texel_size=self.texel_size)
        else:
            kwargs = dict(strength=self.strength)
        # refuses what the command line refuses, before reading
        opts = dict(method=self.method, wrap=self.wrap, invert=self.invert,
                    convention=self.convention, hybrid=self.hybrid)
        meta = file_metadata(resolve_strength(**kwargs), opts, kwargs.get("height_scale"),
                             kwargs.get("texel_size"))
        channel = None if self.channel == "AUTO" else self.channel
        height, read_from = images.height_of_image(source, channel)
        encoded = bake_arrays(height, method=self.method, wrap=self.wrap, invert=self.invert,
                              convention=self.convention, hybrid=self.hybrid, bits=bits, **kwargs)
        if path:
            imageio.write_image(path, encoded, bits=bits, overwrite=self.overwrite, metadata=meta,
                                unassociated_alpha=(self.hybrid == "alpha"))
        image = images.array_to_image(
            name, _as_image_values(encoded, bits, self.hybrid), float_buffer=(bits != 8),
            alpha_mode=("CHANNEL_PACKED" if self.hybrid == "alpha" else None),
            overwrite=self.overwrite)
        _record_metadata(image, meta)
        if path and bits != 32:
            # The image now stands for that file (same codes); a float file
            # holds unbiased n, so a float image is not linked to it.
            image.filepath_raw = path
        w, h = height.shape[1], height.shape[0]
        kind = "hybrid map" if self.hybrid != "none" else "normal map"
        saved = f", saved to {path}" if path else ""
        return (f"Baked {kind} {image.name!r} ({w}x{h}, {self.method}, {bits}-bit) "
                f"from {source.name!r} (height from its {read_from}){saved}")


def _record_metadata(image, meta):
    """The file header's ``bumpkit:`` keys as the image's custom properties ``bumpkit_<key>``.

    The Normal Map groups' Baked Size is read from them
    (:func:`addon.blender.nodes.normal_map.baked_size`).
    """
    numbers = ("strength", "height_scale", "texel_size")
    for key, value in meta.items():
        if key.startswith("bumpkit:"):
            key = key.split(":", 1)[1]
            image["bumpkit_" + key] = float(value) if key in numbers else value


def _as_image_values(encoded, bits, hybrid):
    """Stored codes as the float values a Blender image holds ((H, W, C) float32).

    Float maps store n as it is (conventions.md), but Blender's Normal Map node
    expects (n + 1) / 2 in an image, so the datablock gets biased normals; the
    height channel of a hybrid map is never biased.
    """
    if bits == 8:
        return encoded.astype(np.float32) / np.float32(255.0)
    if bits == 16:
        return encoded.astype(np.float32) / np.float32(65535.0)
    values = encoded.astype(np.float32, copy=True)
    normal_channels = 2 if hybrid == "blue" else 3
    values[:, :, :normal_channels] *= np.float32(0.5)
    values[:, :, :normal_channels] += np.float32(0.5)
    return values


def register():
    bpy.utils.register_class(BUMPKIT_OT_bake_normal_map)


def unregister():
    bpy.utils.unregister_class(BUMPKIT_OT_bake_normal_map)
