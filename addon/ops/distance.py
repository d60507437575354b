# SPDX-License-Identifier: GPL-3.0-or-later
"""Operator ``bumpkit.bake_distance_map``: a height image to a distance-map atlas (or a cone map).

Builds (or reuses) the float Non-Color atlas image of
:func:`addon.distance_maps.ensure_distance_atlas` and can also write it to a
file (with the layout sidecar). An existing matching atlas is reused, never
replaced, unless Overwrite is on; an existing file is never replaced unless
Overwrite is on.
"""

import os

import bpy

from ..io import distance_maps
from ..core.errors import BumpKitError


def _default_image(context):
    space = getattr(context, "space_data", None)
    image = getattr(space, "image", None) if space is not None else None
    return image.name if image is not None else ""


class BUMPKIT_OT_bake_distance_map(bpy.types.Operator):
    """Bake a distance-map atlas (for per-pixel displacement, PPDM) from a height image"""

    bl_idname = "bumpkit.bake_distance_map"
    bl_label = "Bake Distance Map"
    bl_options = {"REGISTER", "UNDO"}

    kind: bpy.props.EnumProperty(
        name="Map", default="DISTANCE",
        items=(("DISTANCE", "Distance Atlas", "Distance volume in slices, for PPDM (Danielsson's transform)"),
               ("CONE", "Cone Map", "Height and cone ratios, for CONE (cone step mapping)")))
    cone_radius: bpy.props.IntProperty(name="Cone Radius", default=32, min=1, max=256,
                                       description="Texels searched around each texel for the cone map")
    image: bpy.props.StringProperty(name="Height Image",
                                    description="Name of the height image; empty: the image editor's image")
    slices: bpy.props.IntProperty(name="Slices", default=16, min=1, max=256,
                                  description="Depth slices D of the volume")
    size: bpy.props.IntProperty(name="Size", default=0, min=0, max=8192,
                                description="Resample to Size x Size texels first; 0 keeps the image's size")
    wrap: bpy.props.EnumProperty(name="Edges", default="repeat",
                                 items=(("repeat", "Repeat", "The relief tiles"),
                                        ("clamp", "Clamp", "Nothing outside the image")))
    filepath: bpy.props.StringProperty(
        name="Save To", subtype="FILE_PATH", default="",
        description="Also write the atlas to this file (PNG, TIFF or EXR); empty: do not save")
    bits: bpy.props.EnumProperty(name="Bits", default="16",
                                 items=(("8", "8", ""), ("16", "16", ""), ("32", "32 (float)", "")))
    overwrite: bpy.props.BoolProperty(name="Overwrite", default=False,
                                      description="Rebake an existing atlas image and replace an existing file")

    def execute(self, context):
        name = self.image or _default_image(context)
        height = bpy.data.images.get(name) if name else None
        if height is None:
            self.report({"ERROR"}, f"No height image {name!r}" if name else "Choose a height image")
            return {"CANCELLED"}
        size = self.size or None
        before = {im.name for im in bpy.data.images}
        if self.kind == "CONE":
            if self.filepath:
                self.report({"ERROR"}, "Cone maps are kept in the .blend only; clear Save To")
                return {"CANCELLED"}
            try:
                cone, layout = distance_maps.ensure_cone_map(height, radius=self.cone_radius, wrap=self.wrap,
                                                             overwrite=self.overwrite)
            except BumpKitError as exc:
                self.report({"ERROR"}, str(exc))
                return {"CANCELLED"}
            cone.use_fake_user = True
            verb = "Baked" if cone.name not in before or self.overwrite else "Reused"
            self.report({"INFO"}, f"{verb} cone map '{cone.name}': {layout['tile_width']} x "
                                  f"{layout['tile_height']}, radius {layout['radius']}")
            return {"FINISHED"}
        try:
            atlas, layout = distance_maps.ensure_distance_atlas(height, slices=self.slices, size=size,
                                                                wrap=self.wrap, overwrite=self.overwrite)
            # Asked for by name: keep it in the .blend even before a material uses it.
            atlas.use_fake_user = True
            if self.filepath:
                path = bpy.path.abspath(self.filepath)
                out = distance_maps.write_atlas_file(atlas, layout, path, bits=int(self.bits), overwrite=self.overwrite)
        except BumpKitError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        verb = "Baked" if atlas.name not in before or self.overwrite else "Reused"
        self.report({"INFO"}, f"{verb} distance atlas '{atlas.name}': {layout['slices']} slices of "
                              f"{layout['tile_width']} x {layout['tile_height']}")
        if self.filepath:
            self.report({"INFO"}, f"Wrote {out} and {os.path.basename(distance_maps.sidecar_path(out))}")
        return {"FINISHED"}


_CLASSES = (BUMPKIT_OT_bake_distance_map,)


register, unregister = bpy.utils.register_classes_factory(_CLASSES)
