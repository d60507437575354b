# SPDX-License-Identifier: GPL-3.0-or-later
"""Operator ``bumpkit.compute_tangents``: tangent frames on the selected meshes.

Writes the CORNER attributes ``bumpkit_tangent`` / ``bumpkit_bitangent``
(object space) with LENGYEL, APPROXIMATE, CHEAT (BumpKit's, any polygon size)
or MIKKTSPACE (Blender's ``calc_tangents``, triangles and quads only), in
TEXTURE space (S, T with lengths) or TANGENT space (unit t', b').
Works from Object and Edit Mode; every object is reported.
"""

import bpy

from ..blender import mesh as mesh_glue
from ..core.errors import BumpKitError
from ..ui.items import TANGENT_METHODS

_SPACE_ITEMS = (
    ("TANGENT", "Tangent Space", "Orthonormal t', b' = sign * (N x t')"),
    ("TEXTURE", "Texture Space", "S = dP/ds, T = dP/dt, object units per UV unit (for parallax and relief)"),
)


class BUMPKIT_OT_compute_tangents(bpy.types.Operator):
    """Compute tangent frames from a UV map and store them as corner attributes"""

    bl_idname = "bumpkit.compute_tangents"
    bl_label = "Compute Tangent Frames"
    bl_options = {"REGISTER", "UNDO"}

    method: bpy.props.EnumProperty(name="Method", items=TANGENT_METHODS, default="LENGYEL")
    space: bpy.props.EnumProperty(name="Space", items=_SPACE_ITEMS, default="TANGENT")
    uv_map: bpy.props.StringProperty(name="UV Map", description="UV map to use; empty: the active render UV map", default="")

    @classmethod
    def poll(cls, context):
        return any(o.type == "MESH" for o in context.selected_objects)

    def execute(self, context):
        objects = [o for o in context.selected_objects if o.type == "MESH"]
        if not objects:
            self.report({"ERROR"}, "Select at least one mesh object")
            return {"CANCELLED"}
        done, failed = [], []
        with mesh_glue.object_mode(context):
            for obj in objects:
                try:
                    uv = mesh_glue.store_tangents(obj.data, self.method, self.space, self.uv_map or None)
                except BumpKitError as exc:
                    failed.append(f"{obj.name}: {exc}")
                    continue
                done.append(obj.name)
                self.report(
                    {"INFO"},
                    f"{obj.name}: {self.method} {self.space.lower()}-space frames from UV map '{uv}' "
                    f"on {len(obj.data.loops)} corners",
                )
        if not done:
            self.report({"ERROR"}, "No tangent frames written. " + "; ".join(failed))
            return {"CANCELLED"}
        for message in failed:
            self.report({"WARNING"}, message)
        return {"FINISHED"}


_CLASSES = (BUMPKIT_OT_compute_tangents,)


register, unregister = bpy.utils.register_classes_factory(_CLASSES)
