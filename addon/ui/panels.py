# SPDX-License-Identifier: GPL-3.0-or-later
"""The BumpKit panels: a "BumpKit" tab in the Shader Editor's sidebar and a panel in
Material Properties, both drawn by ``draw_bumpkit``.

Settings live on the scene (``bpy.types.Scene.bumpkit``, a ``BumpKitSettings``):
the height image, technique, height scale, midlevel, steps, shadows, and the
bake and tangent options. Every button is an operator with a tooltip; when one
cannot run, the panel says why in a label instead of a dead button.

The buttons call the operators by their classes' ``bl_idname`` (a rename
breaks loudly); the technique's options shown and passed to
``bumpkit.setup_material`` are those its row of the technique table uses
(``addon/techniques.py``), so what the panel draws is what it builds. Bakes
of normal and hybrid maps, tangents on many objects and the comparison run
through ``bumpkit.run_job`` (addon/ops/jobs.py) for a progress bar and Esc.

This module also registers ``jobs`` (not in the package's module list).
"""

import os

import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty,
                       StringProperty)

from .. import techniques
from .bake_maps import draw_bake_maps
from ..core.errors import BumpKitError
from ..ops import jobs
from ..ops.bake import BUMPKIT_OT_bake_normal_map
from ..ops.compare import BUMPKIT_OT_compare
from ..ops.distance import BUMPKIT_OT_bake_distance_map
from ..ops.material import BUMPKIT_OT_setup_material
from ..ops.tangents import BUMPKIT_OT_compute_tangents
from . import preferences
from .items import HYBRIDS, SHADOWS, TANGENT_METHODS



class BumpKitSettings(bpy.types.PropertyGroup):
    height_image: PointerProperty(
        name="Height", type=bpy.types.Image,
        description="Height map (white = high); used as Non-Color data")
    image_kind: EnumProperty(
        name="Image Is", default="HEIGHT", description="What the picked image holds",
        items=(("HEIGHT", "Height Map", "A height map (white = high)"),
               ("ALPHA", "Alpha Hybrid", "A hybrid map alone: RGB the normal, A the height"),
               ("BLUE", "Blue Hybrid", "A hybrid map alone: R, G the normal, B the height")))
    technique: EnumProperty(name="Technique", items=techniques.enum_items(), default="POM",
                            description="How the height shows in the material")
    height_scale: FloatProperty(
        name="Height Scale", default=0.05, min=0.0, soft_max=0.5, step=0.1, precision=4, unit="LENGTH",
        description="Relief depth in object units, the same for every technique and the Displace modifier")
    midlevel: FloatProperty(
        name="Midlevel", default=1.0, min=0.0, max=1.0,
        description="Height that stays on the polygon (1: everything is carved inward)")
    steps: IntProperty(name="Steps", default=32, min=1, soft_max=128,
                       description="Linear search steps (POM: at grazing view)")
    min_steps: IntProperty(name="Min Steps", default=8, min=1, soft_max=64,
                           description="POM steps when looking straight at the surface")
    refine_steps: IntProperty(name="Refine Steps", default=6, min=0, soft_max=16,
                              description="Binary refinement steps (relief, distance map)")
    shadow: EnumProperty(name="Shadows", items=SHADOWS, default="NONE",
                         description="Self-shadowing toward the light direction")
    light: PointerProperty(name="Light", type=bpy.types.Object, poll=lambda _self, obj: obj.type == "LIGHT",
                           description="Light the shadows follow live (Sun Disc: the scene's sun when empty)")
    occlusion: EnumProperty(
        name="World Occlusion", default="NONE",
        items=(("NONE", "None", "The world lights the relief unoccluded"),
               ("HEIGHT", "From Height", "Ambient occlusion baked from the height, on the world's light only")),
        description="Occlusion of the world's light by the relief (marching techniques)")
    relief_light: BoolProperty(name="Relief's Own Light", default=True,
                               description="With World Occlusion: bake the light the relief bounces onto itself "
                                           "(for the sun's direction now) and its glossy reflection")
    hybrid: EnumProperty(name="Map", items=HYBRIDS, default="none",
                         description="Normal map or hybrid map with the height packed in")
    strength: FloatProperty(name="Strength", default=1.0, min=0.0, soft_max=20.0,
                            description="Slope multiplier k of the normal map")
    tangent_method: EnumProperty(
        name="Tangents", default="PREFERENCES", description="Method for Compute Tangents",
        items=(("PREFERENCES", "Preferences Default", "The tangent method chosen in BumpKit's preferences"),)
        + TANGENT_METHODS)
    slices: IntProperty(name="Slices", default=16, min=2, max=64,
                        description="Depth slices of the distance map")
    overwrite: BoolProperty(name="Overwrite", default=False,
                            description="Let the bake buttons replace a map baked before from this height image")


def settings(context):
    return context.scene.bumpkit


def set_props(op, **values):
    """Set the operator's properties (an unknown name is an error: the panel follows the operators)."""
    for key, value in values.items():
        setattr(op, key, value)
    return op


def mesh_problem(context):
    """Why the mesh buttons cannot run, or None."""
    obj = context.active_object
    if obj is None or obj.type != "MESH":
        return "Select a mesh with UVs"
    if not obj.data.uv_layers:
        return f"{obj.name} has no UV map"
    if not obj.data.polygons:
        return f"{obj.name} has no faces"
    return None


def _button(layout, idname, text, icon, reason=None, exec_now=False, **props):
    """An operator button, or a label saying why it cannot run.

    ``exec_now``: run with the panel's settings at once (one click), without
    the operator's own dialog.
    """
    if reason:
        row = layout.row()
        row.enabled = False
        row.operator(idname, text=text, icon=icon)
        layout.label(text=reason, icon="INFO")
        return None
    row = layout.row()
    if exec_now:
        row.operator_context = "EXEC_DEFAULT"
    return set_props(row.operator(idname, text=text, icon=icon), **props)


def image_file(image):
    """Absolute path of an image's file on disk, or "" (generated, packed or unsaved)."""
    if image is None or image.source != "FILE" or image.packed_file is not None:
        return ""
    path = bpy.path.abspath(image.filepath_raw or image.filepath)
    return path if path and os.path.isfile(path) else ""


def compare_folder(context, image):
    """Default output folder of a comparison for ``image``: a new one, so no result is replaced."""
    stem = os.path.splitext(bpy.path.basename(image.name))[0] or "height"
    base = os.path.join(preferences.output_folder(context), "compare_" + bpy.path.clean_name(stem))
    path, n = base, 1
    while os.path.exists(path):
        n += 1
        path = f"{base}_{n}"
    return path


class BUMPKIT_OT_load_height_image(bpy.types.Operator):
    """Load an image file as the height map (Non-Color data) and pick it in the BumpKit panel"""

    bl_idname = "bumpkit.load_height_image"
    bl_label = "Load Height Map"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(subtype="FILE_PATH")
    filter_glob: StringProperty(default="*.png;*.tif;*.tiff;*.exr", options={"HIDDEN"})

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        from ..blender import images

        if not self.filepath:
            self.report({"ERROR"}, "no file chosen")
            return {"CANCELLED"}
        try:
            image = images.load_image(bpy.path.abspath(self.filepath), non_color=True)
        except BumpKitError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        if image.size[0] == 0 or image.size[1] == 0:
            self.report({"ERROR"}, f"{self.filepath}: Blender cannot read this image")
            bpy.data.images.remove(image)
            return {"CANCELLED"}
        settings(context).height_image = image
        self.report({"INFO"}, f"height map {image.name} ({image.size[0]}x{image.size[1]})")
        return {"FINISHED"}


def draw_bumpkit(layout, context):
    """The shared panel body (Shader Editor sidebar and Material Properties)."""
    s = settings(context)
    col = layout.column(align=True)
    row = col.row(align=True)
    row.prop(s, "height_image", text="")
    row.operator(BUMPKIT_OT_load_height_image.bl_idname, text="", icon="FILEBROWSER")
    col.prop(s, "image_kind", text="")
    no_height = None if s.height_image is not None else "Pick or load a height image"
    mesh = mesh_problem(context)

    box = layout.box()
    box.label(text="Material", icon="MATERIAL")
    box.prop(s, "technique")
    sub = box.column(align=True)
    sub.prop(s, "height_scale")
    sub.prop(s, "midlevel")
    row = techniques.get(s.technique)
    for option in ("steps", "min_steps", "refine_steps", "shadow"):
        if row.uses(option):
            sub.prop(s, option)
    shadowed = row.uses("shadow") and s.shadow != "NONE"
    if shadowed:
        sub.prop(s, "light")
    if row.marches:
        sub.prop(s, "occlusion")
        if s.occlusion != "NONE":
            sub.prop(s, "relief_light")
    height_name = s.height_image.name if s.height_image else ""
    # What is drawn is what is passed: options the technique does not use stay at the operator's defaults.
    used = {k: getattr(s, k) for k in ("steps", "min_steps", "refine_steps", "shadow") if row.uses(k)}
    if s.image_kind != "HEIGHT":
        # A hybrid map alone: its alpha or blue is the height, its normal shades (marching techniques).
        used.update(hybrid_image=height_name, hybrid_channel=s.image_kind)
    if shadowed and s.light is not None:
        used["light"] = s.light.name
    if row.marches:
        used["occlusion"] = s.occlusion
        used["relief_light"] = s.relief_light
    _button(box, BUMPKIT_OT_setup_material.bl_idname, "Build Material", "NODE_MATERIAL", mesh or no_height,
            exec_now=True, technique=s.technique, height_image=height_name if s.image_kind == "HEIGHT" else "",
            height_scale=s.height_scale,
            midlevel=s.midlevel, engine=preferences.get(context).shader_path if row.has_osl else "NODES", **used)

    box = layout.box()
    box.label(text="Bake", icon="IMAGE_DATA")
    row = box.row(align=True)
    row.prop(s, "hybrid", text="")
    row.prop(s, "strength")
    box.prop(s, "overwrite")
    if no_height:
        _button(box, jobs.BUMPKIT_OT_run_job.bl_idname, "Bake Normal / Hybrid", "RENDER_STILL", no_height)
    else:
        jobs.invoke_job(box, "bake_normal_map", "Bake Normal / Hybrid Map", "RENDER_STILL",
                        image=s.height_image.name, hybrid=s.hybrid, strength=s.strength,
                        method=preferences.get(context).default_normal_method, overwrite=s.overwrite)
        _button(box, BUMPKIT_OT_bake_normal_map.bl_idname, "Bake with Options...", "PREFERENCES", None,
                height_image=s.height_image.name, hybrid=s.hybrid, strength=s.strength,
                method=preferences.get(context).default_normal_method)
    box.prop(s, "slices")
    _button(box, BUMPKIT_OT_bake_distance_map.bl_idname, "Bake Distance Map", "MOD_DISPLACE", no_height, exec_now=True,
            image=height_name, slices=s.slices, overwrite=s.overwrite)
    draw_bake_maps(box, context)

    box = layout.box()
    box.label(text="Mesh", icon="MESH_DATA")
    box.prop(s, "tangent_method")
    method = s.tangent_method
    if method == "PREFERENCES":
        method = preferences.get(context).default_tangent_method
    n_meshes = sum(1 for o in context.selected_objects if o.type == "MESH")
    if n_meshes > 1:
        # many (possibly big) meshes: one step per object, with progress and Esc
        jobs.invoke_job(box, "operator_per_object", f"Compute Tangents ({n_meshes} objects)",
                        "ORIENTATION_NORMAL", operator=BUMPKIT_OT_compute_tangents.bl_idname,
                        props={"method": method})
    else:
        _button(box, BUMPKIT_OT_compute_tangents.bl_idname, "Compute Tangents", "ORIENTATION_NORMAL", mesh, exec_now=True,
                method=method)

    box = layout.box()
    box.label(text="Compare", icon="IMAGE_REFERENCE")
    path = image_file(s.height_image)
    why = no_height or (None if path else "Save the height image to a file first")
    if why:
        _button(box, jobs.BUMPKIT_OT_run_job.bl_idname, "Compare with Displace Modifier", "IMAGE_REFERENCE", why)
    else:
        out_dir = compare_folder(context, s.height_image)
        jobs.invoke_job(box, "compare", "Compare with Displace Modifier", "IMAGE_REFERENCE",
                        height_path=path, out_dir=out_dir, height_scale=s.height_scale, midlevel=s.midlevel,
                        angles="90,60,45,30,15", resolution=64, samples=4)
        _button(box, BUMPKIT_OT_compare.bl_idname, "Compare with Options...", "PREFERENCES", None,
                height_path=path, out_dir=out_dir, height_scale=s.height_scale, midlevel=s.midlevel)


class _BumpKitPanel:
    """The shared panel body and title (both panels draw :func:`draw_bumpkit`)."""

    bl_label = "BumpKit"

    def draw(self, context):
        draw_bumpkit(self.layout, context)


class BUMPKIT_PT_shader_editor(_BumpKitPanel, bpy.types.Panel):
    bl_idname = "BUMPKIT_PT_shader_editor"
    bl_space_type = "NODE_EDITOR"
    bl_region_type = "UI"
    bl_category = "BumpKit"

    @classmethod
    def poll(cls, context):
        space = context.space_data
        return space is not None and getattr(space, "tree_type", "") == "ShaderNodeTree"


class BUMPKIT_PT_material(_BumpKitPanel, bpy.types.Panel):
    bl_idname = "BUMPKIT_PT_material"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "material"
    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context):
        return context.object is not None


classes = (BumpKitSettings, BUMPKIT_OT_load_height_image, BUMPKIT_PT_shader_editor, BUMPKIT_PT_material)


def register():
    jobs.register()
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.bumpkit = PointerProperty(type=BumpKitSettings)


def unregister():
    del bpy.types.Scene.bumpkit
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
    jobs.unregister()
