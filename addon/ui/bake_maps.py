# SPDX-License-Identifier: GPL-3.0-or-later
"""The Bake box's buttons for the maps made from a height or a normal map:
height from a normal map, ambient occlusion and curvature (cavity).

``draw_bake_maps(layout, context)`` is called by the panel's Bake box. Each
button opens its operator's dialog with the panel's height image and height
scale filled in, and the texel size of the active mesh (its UV scale over the
image's width) when there is one. A button that cannot run says why.
"""

import bpy

from ..core.errors import BumpKitError
from ..ops.bake_maps import BUMPKIT_OT_bake_ao_map, BUMPKIT_OT_bake_curvature_map, BUMPKIT_OT_bake_height_map

_BUTTONS = (
    (BUMPKIT_OT_bake_height_map, "Height from Normal Map...", "IMPORT"),
    (BUMPKIT_OT_bake_ao_map, "Ambient Occlusion...", "SHADING_RENDERED"),
    (BUMPKIT_OT_bake_curvature_map, "Curvature (Cavity)...", "SPHERECURVE"),
)


def _texel_size(context, image):
    """Object units per texel on the active mesh, or None without a usable mesh."""
    from ..blender import materials

    obj = context.active_object
    if obj is None or obj.type != "MESH" or not obj.data.uv_layers or not obj.data.polygons:
        return None
    try:
        return materials.texel_size(obj.data, image)
    except BumpKitError:
        return None


def draw_bake_maps(layout, context):
    """Draw the three bake buttons into ``layout`` (the Bake box)."""
    settings = context.scene.bumpkit
    image = settings.height_image
    col = layout.column(align=True)
    col.label(text="From the height (normal) image:")
    texel = _texel_size(context, image) if image is not None else None
    for op_class, text, icon in _BUTTONS:
        idname = op_class.bl_idname
        row = col.row()
        row.operator_context = "INVOKE_DEFAULT"
        if image is None:
            row.enabled = False
            row.operator(idname, text=text, icon=icon)
            continue
        op = row.operator(idname, text=text, icon=icon)
        op.source_image = image.name
        op.height_scale = settings.height_scale
        op.overwrite = settings.overwrite
        if texel:
            op.texel_size = texel
        if op_class is BUMPKIT_OT_bake_height_map and texel:
            op.use_physical = True
    if image is None:
        col.label(text="Pick or load an image", icon="INFO")
