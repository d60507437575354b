# SPDX-License-Identifier: GPL-3.0-or-later
"""Operators ``bumpkit.bake_height_map``, ``bumpkit.bake_ao_map``, ``bumpkit.bake_curvature_map``.

Each makes a NEW Non-Color image from an image of this file (a normal map
for the height, a height map for AO and curvature), optionally also writes
it to a file, and never replaces an image or a file unless Overwrite is set.
The arithmetic is :mod:`addon.io.bake_maps`, the same as the command line's.
Images unchanged from a file are read from the file itself (exact codes).
"""

import os

import bpy
import numpy as np

from ..blender import images
from ..core.errors import BumpKitError
from ..core import ao as core_ao
from ..core import curvature as core_curvature
from ..io import bake_maps, imageio
from ..blender.images import height_of_image
from .bake import OVERWRITE, SAVE_TO, ImageBake

_WRAPS = [("repeat", "Repeat", "The map tiles"), ("clamp", "Clamp", "The edge texel extends (free edges)")]
_BITS = [("8", "8 bit", "8-bit codes"), ("16", "16 bit", "16-bit codes"), ("32", "32 bit float", "Float")]
_METHODS = [("central", "Central", "Central differences"), ("forward", "Forward", "Forward differences"),
            ("sobel", "Sobel", "3x3 Sobel / 8"), ("scharr", "Scharr", "3x3 Scharr / 32")]
_CONVENTIONS = [("opengl", "OpenGL", "Blender's convention (Y up)"), ("directx", "DirectX", "Green flipped")]
_HYBRIDS = [("none", "Normal Map", "RGB normal"), ("alpha", "Hybrid (Alpha)", "RGB normal, height in alpha"),
            ("blue", "Hybrid (Blue)", "R, G normal x, y; height in blue")]
_FITS = [("offset", "Offset", "Lowest texel 0, the scale kept (divided only when the range exceeds 1)"),
         ("stretch", "Stretch", "Lowest texel 0, highest 1")]


def _normal_pixels(image, hybrid):
    """``(pixels, source)``: stored normal-map pixels as the integrator takes them
    (integer codes, or floats holding n). The file's own codes when the image
    is unchanged from a file; otherwise the image's pixels: an 8-bit image
    gives back its codes, a float image's (n + 1) / 2 is unbiased (its height
    channel, for a hybrid, is left as it is)."""
    path = bpy.path.abspath(image.filepath_raw or image.filepath) if image.source == "FILE" else ""
    if (path and image.packed_file is None and not image.is_dirty and os.path.isfile(path)
            and os.path.splitext(path)[1].lower() in imageio.READ_EXTENSIONS):
        data = imageio.read_image(path, unassociated_alpha=(hybrid == "alpha"))
        if data.channels >= 3:
            return data.pixels, "file"
    pixels = images.image_to_array(image)
    if not image.is_float:
        return np.rint(pixels * 255.0).astype(np.uint8), "pixels"
    normal = pixels * 2.0 - 1.0
    if hybrid != "none":
        hc = 3 if hybrid == "alpha" else 2
        normal[..., hc] = pixels[..., hc]
    return normal, "pixels"


class _MapBake(ImageBake):
    """What the three operators share: the source, the new image, the optional file."""

    source_image: bpy.props.StringProperty(name="Source Image", description="Image in this file")
    output_name: bpy.props.StringProperty(name="Output Name", description="Name of the new image")
    wrap: bpy.props.EnumProperty(name="Edges", items=_WRAPS, default="repeat")
    bits: bpy.props.EnumProperty(name="Bits", items=_BITS, default="16")
    filepath: SAVE_TO
    overwrite: OVERWRITE

    suffix, what = "", ""  # the new image's name suffix; the report's noun

    def _finish(self, name, values, path, metadata, source, detail):
        bits = int(self.bits)
        if path:
            imageio.write_image(path, values, bits=bits, overwrite=self.overwrite, metadata=metadata)
        image = images.array_to_image(name, values, float_buffer=(bits != 8), overwrite=self.overwrite)
        if path and bits != 32:
            image.filepath_raw = path
        h, w = values.shape
        saved = f", saved to {path}" if path else ""
        return f"Baked {self.what} {image.name!r} ({w}x{h}, {detail}) from {source.name!r}{saved}"


class BUMPKIT_OT_bake_height_map(_MapBake, bpy.types.Operator):
    """Integrate a normal map (or hybrid map) back into a height map, in a new Non-Color image"""

    bl_idname = "bumpkit.bake_height_map"
    bl_label = "Bake Height from Normal Map"
    suffix, what = "_height", "height map"

    method: bpy.props.EnumProperty(name="Method", items=_METHODS, default="central",
                                   description="The slope estimate the normal map was baked with")
    strength: bpy.props.FloatProperty(name="Strength", default=1.0, description="The bake's strength k")
    use_physical: bpy.props.BoolProperty(name="Physical Size", default=False,
                                         description="The strength is height scale / texel size")
    height_scale: bpy.props.FloatProperty(name="Height Scale", default=0.05, unit="LENGTH")
    texel_size: bpy.props.FloatProperty(name="Texel Size", default=0.001, min=0.0, unit="LENGTH")
    invert: bpy.props.BoolProperty(name="Invert", default=False, description="Baked from a depth map")
    convention: bpy.props.EnumProperty(name="Convention", items=_CONVENTIONS, default="opengl")
    hybrid: bpy.props.EnumProperty(name="Map", items=_HYBRIDS, default="none")
    fit: bpy.props.EnumProperty(name="Fit", items=_FITS, default="offset")

    def _run(self):
        source, name, path = self._plan(self.suffix)
        kwargs = (dict(height_scale=self.height_scale, texel_size=self.texel_size) if self.use_physical
                  else dict(strength=self.strength))
        pixels, read_from = _normal_pixels(source, self.hybrid)
        opts = dict(method=self.method, wrap=self.wrap, invert=self.invert, convention=self.convention,
                    hybrid=self.hybrid, fit=self.fit)
        res = bake_maps.height_arrays(pixels, **kwargs, **opts)
        meta = bake_maps.height_metadata(res, opts)
        msg = self._finish(name, res["height"], path, meta, source,
                           f"depth {res['depth']:.6g} {res['units']}, from its {read_from}")
        image = bpy.data.images[name]
        image["bumpkit_height_scale"] = float(res["use_height_scale"])
        return msg + f"; use height scale {res['use_height_scale']:.6g}"


class _HeightSource:
    height_scale: bpy.props.FloatProperty(name="Height Scale", default=0.05, min=0.0, unit="LENGTH",
                                          description="Object units of a height difference of 1")
    texel_size: bpy.props.FloatProperty(name="Texel Size", default=0.001, min=0.0, unit="LENGTH",
                                        description="Object units one texel spans")

    def _run(self):
        source, name, path = self._plan(self.suffix)
        checked = self._checked_options()  # before the height is read
        height, read_from = height_of_image(source)
        values, meta, detail = self._bake(height, checked)
        return self._finish(name, values, path, meta, source, f"{detail}, from its {read_from}")


class BUMPKIT_OT_bake_ao_map(_HeightSource, _MapBake, bpy.types.Operator):
    """Bake ambient occlusion of a height map (as Cycles bakes AO of the displaced mesh) into a new image"""

    bl_idname = "bumpkit.bake_ao_map"
    bl_label = "Bake Ambient Occlusion from Height"
    suffix, what = "_ao", "AO map"

    radius: bpy.props.FloatProperty(name="Radius", default=0.0, min=0.0, unit="LENGTH",
                                    description="AO distance in object units; 0: 16 texels")
    directions: bpy.props.IntProperty(name="Directions", default=16, min=2, max=256,
                                      description="Azimuths sampled (even)")

    def _checked_options(self):
        radius = bake_maps.effective_radius(self.radius or None, self.texel_size)
        core_ao.check_options(self.height_scale, self.texel_size, radius, self.directions, self.wrap)
        return radius

    def _bake(self, height, radius):
        ao = core_ao.ambient_occlusion(height, self.height_scale, self.texel_size, radius=radius,
                                       directions=self.directions, wrap=self.wrap)
        opts = dict(directions=self.directions, wrap=self.wrap)
        return ao, bake_maps.ao_metadata(self.height_scale, self.texel_size, radius, opts), f"radius {radius:.4g}"


class BUMPKIT_OT_bake_curvature_map(_HeightSource, _MapBake, bpy.types.Operator):
    """Bake the signed mean curvature (cavity: convex bright, concave dark) of a height map into a new image"""

    bl_idname = "bumpkit.bake_curvature_map"
    bl_label = "Bake Curvature from Height"
    suffix, what = "_curvature", "curvature map"

    blur: bpy.props.StringProperty(name="Blur", default="0",
                                   description="Gaussian pre-blur radii in texels, comma-separated (one per scale)")
    curvature_range: bpy.props.FloatProperty(
        name="Range", default=0.0, min=0.0,
        description="Curvature (per object unit) that maps to white; 0: the 99th percentile of the map")

    def _checked_options(self):
        try:
            sigmas = [float(v) for v in self.blur.split(",") if v.strip()]
        except ValueError:
            raise BumpKitError(f"blur radii must be numbers separated by commas (got {self.blur!r})") from None
        k = self.curvature_range or None
        core_curvature.check_options(self.height_scale, self.texel_size, sigmas, self.wrap, k)
        return sigmas, k

    def _bake(self, height, checked):
        sigmas, k = checked
        image, ranges = core_curvature.curvature_map(height, self.height_scale, self.texel_size, sigmas=sigmas,
                                                     curvature_range=k, wrap=self.wrap)
        meta = bake_maps.curvature_metadata(self.height_scale, self.texel_size, ranges,
                                            dict(sigmas=sigmas, wrap=self.wrap))
        return image, meta, "K = " + ", ".join(f"{r:.4g}" for r in ranges) + " per unit"


_CLASSES = (BUMPKIT_OT_bake_height_map, BUMPKIT_OT_bake_ao_map, BUMPKIT_OT_bake_curvature_map)

register, unregister = bpy.utils.register_classes_factory(_CLASSES)
