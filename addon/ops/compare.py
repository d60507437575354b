# SPDX-License-Identifier: GPL-3.0-or-later
"""Operator ``bumpkit.compare``: the comparison renders from the UI.

The same options as ``python -m addon compare``. The comparison runs in a
scene of its own that is removed afterwards with everything it created, so
the open file is left as it was; the results land in the output folder.
Rendering blocks Blender until it is done (keep the resolution small).
"""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from .. import techniques
from ..core.errors import BumpKitError

#: The comparison's columns (the technique table's rows with ``compared``).
_TECHNIQUES = techniques.keys(compared=True)


def _parse_list(text, what):
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise BumpKitError(f"{what}: empty list")
    return items


class BUMPKIT_OT_compare(bpy.types.Operator):
    """Render every technique and Blender's Displace modifier per view angle; write sheets and metrics"""

    bl_idname = "bumpkit.compare"
    bl_label = "Compare with Displace Modifier"
    bl_options = {"REGISTER", "UNDO"}

    height_path: StringProperty(name="Height Map", subtype="FILE_PATH",
                                description="Height map file (white is high)")
    out_dir: StringProperty(name="Output Folder", subtype="DIR_PATH",
                            description="Folder for the renders, sheets and metrics")
    engine: EnumProperty(name="Engine", items=(("cycles", "Cycles", ""), ("eevee", "Eevee", ""),
                                                 ("both", "Both", "")), default="cycles")
    angles: StringProperty(name="Angles", default="90,60,45,30,15",
                           description="Camera elevations above the surface, degrees, comma-separated")
    techniques: StringProperty(name="Techniques", default=",".join(_TECHNIQUES),
                               description="Comma-separated: " + ", ".join(_TECHNIQUES))
    height_scale: FloatProperty(name="Height Scale", default=0.05, min=0.0, precision=4,
                                description="Relief depth in object units")
    midlevel: FloatProperty(name="Midlevel", default=1.0, min=0.0, max=1.0)
    uv_scale: FloatProperty(name="UV Scale", default=1.0, min=1e-4)
    surface: EnumProperty(name="Surface", items=(("plane", "Plane", ""), ("sphere", "Sphere", ""),
                                                   ("cylinder", "Cylinder", "")), default="plane")
    resolution: IntProperty(name="Resolution", default=64, min=8, max=4096, subtype="PIXEL")
    samples: IntProperty(name="Samples", default=4, min=1, max=4096)
    color_path: StringProperty(name="Color Image", subtype="FILE_PATH",
                               description="Base-colour texture (empty: BumpKit's own UV checker)")
    shadow: EnumProperty(name="Self-Shadowing", items=(("NONE", "None", ""), ("HARD", "Hard", ""),
                                                        ("SOFT", "Soft", "")), default="NONE",
                         description="Self-shadowing of the parallax family and PPDM toward the sun")
    shading: EnumProperty(name="Shading", items=(("LIT", "Lit", "The materials under a sun and world"),
                                                 ("EMISSION", "Emission", "Base colour only: where the UV lands")),
                          default="LIT")
    overwrite: BoolProperty(name="Overwrite", default=False,
                            description="Replace existing results in the output folder")

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self, width=420)

    def execute(self, context):
        from .. import compare

        try:
            if not self.height_path:
                raise BumpKitError("no height map given")
            if not self.out_dir:
                raise BumpKitError("no output folder given")
            angles = tuple(float(a) for a in _parse_list(self.angles, "angles"))
            angles = tuple(int(a) if a == int(a) else a for a in angles)
            techniques = tuple(_parse_list(self.techniques, "techniques"))
            options = compare.CompareOptions(
                height_path=bpy.path.abspath(self.height_path),
                out_dir=bpy.path.abspath(self.out_dir),
                engines=("cycles", "eevee") if self.engine == "both" else (self.engine,),
                angles=angles, techniques=techniques, height_scale=self.height_scale,
                midlevel=self.midlevel, uv_scale=self.uv_scale, surface=self.surface,
                resolution=self.resolution, samples=self.samples,
                color_path=bpy.path.abspath(self.color_path) if self.color_path else None,
                shadow=self.shadow, shading=self.shading, overwrite=self.overwrite, progress=compare.stderr_progress,
            )
            result = compare.run_comparison(options)
        except ValueError as exc:
            self.report({"ERROR"}, f"BumpKit compare: angles must be numbers ({exc})")
            return {"CANCELLED"}
        except BumpKitError as exc:
            self.report({"ERROR"}, f"BumpKit compare: {exc}")
            return {"CANCELLED"}
        for tech, why in result.unavailable.items():
            self.report({"WARNING"}, f"BumpKit compare: {tech} not rendered: {why}")
        self.report({"INFO"}, f"BumpKit compare: results in {result.out_dir}")
        return {"FINISHED"}


_CLASSES = (BUMPKIT_OT_compare,)


register, unregister = bpy.utils.register_classes_factory(_CLASSES)
