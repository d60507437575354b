# SPDX-License-Identifier: GPL-3.0-or-later
"""The BumpKit panels: a "BumpKit" tab in the Shader Editor's sidebar and a panel in
Material Properties, both drawn by ``draw_bumpkit``.

Settings live on the scene (``bpy.types.Scene.bumpkit``, a ``BumpKitSettings``):
the height image, technique, height scale, midlevel, steps, shadows, and the
bake and tangent options. Every button is an operator with a tooltip; when one
cannot run, the panel says why in a label instead of a dead button.

The buttons call the team's operators (``bumpkit.bake_normal_map``,
``bumpkit.compute_tangents``, ``bumpkit.setup_material``,
``bumpkit.bake_distance_map``, ``bumpkit.compare``); properties are set only
where the operator has them, so a renamed option never breaks the panel. Bakes
of normal and hybrid maps, tangents on many objects and the comparison run
through ``bumpkit.run_job`` (addon/jobs.py) for a progress bar and Esc.

This module also registers ``jobs`` (not in the package's module list).
"""

import os

import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty,
                       StringProperty)

from ..ops import jobs
from . import preferences
from .bake_maps import draw_bake_maps
from ..core.errors import BumpKitError

TECHNIQUES = (
    ("POM", "Parallax Occlusion", "Tatarchuk 2006: linear search with view-dependent steps, then interpolation"),
    ("RELIEF", "Relief", "Policarpo et al. 2005: linear search then binary refinement"),
    ("PARALLAX", "Parallax", "Kaneko 2001: one offset by the height; cheap, swims at grazing angles"),
    ("PARALLAX_LIMITED", "Parallax (Offset Limited)", "Welsh 2004: offset not divided by V.z; never blows up"),
    ("PPDM", "Distance Map", "Donnelly 2005: sphere tracing through a baked distance volume"),
    ("CONE", "Relaxed Cone Stepping", "Dummer 2006: cone steps on a baked cone map; nodes only"),
    ("NORMAL_MAP", "Normal Map", "A baked normal map; no UV shift"),
    ("BUMP", "Bump", "Blender's Bump node on the height; no UV shift"),
    ("FLAT", "Flat", "No relief at all (the baseline)"),
    ("DISPLACE_MODIFIER", "Displace Modifier", "A subdivided copy with Blender's Displace modifier (true geometry)"),
)
MARCHING = {"POM", "RELIEF", "PPDM", "CONE"}
HYBRIDS = (
    ("none", "Normal Map", "RGB normal map"),
    ("alpha", "Hybrid (Alpha)", "RGB normal, height in alpha"),
    ("blue", "Hybrid (Blue)", "Normal x, y in red and green, height in blue"),
)
SHADOWS = (
    ("NONE", "None", "No self-shadowing"),
    ("HARD", "Hard", "A second march toward the light; lit or not"),
    ("SOFT", "Soft", "A second march toward the light with a soft penumbra"),
)


class BumpKitSettings(bpy.types.PropertyGroup):
    height_image: PointerProperty(
        name="Height", type=bpy.types.Image,
        description="Height map (white = high); used as Non-Color data")
    technique: EnumProperty(name="Technique", items=TECHNIQUES, default="POM",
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
                              description="Binary refinement steps (relief)")
    shadow: EnumProperty(name="Shadows", items=SHADOWS, default="NONE",
                         description="Self-shadowing toward the light direction")
    hybrid: EnumProperty(name="Map", items=HYBRIDS, default="none",
                         description="Normal map or hybrid map with the height packed in")
    strength: FloatProperty(name="Strength", default=1.0, min=0.0, soft_max=20.0,
                            description="Slope multiplier k of the normal map")
    tangent_method: EnumProperty(
        name="Tangents", default="PREFERENCES", description="Method for Compute Tangents",
        items=(("PREFERENCES", "Preferences Default", "The tangent method chosen in BumpKit's preferences"),)
        + preferences.TANGENT_METHODS)
    slices: IntProperty(name="Slices", default=16, min=2, max=64,
                        description="Depth slices of the distance map")
    overwrite: BoolProperty(name="Overwrite", default=False,
                            description="Let the bake buttons replace a map baked before from this height image")


def settings(context):
    return context.scene.bumpkit


def op_available(idname):
    """True when the operator ``idname`` ('bumpkit.x') is registered."""
    module, name = idname.split(".", 1)
    try:
        getattr(getattr(bpy.ops, module), name).get_rna_type()
    except (KeyError, AttributeError):
        return False
    return True


def set_props(op, **values):
    """Set only the properties that the operator has (the panel survives renamed options)."""
    if op is None:
        return op
    names = op.bl_rna.properties.keys()
    for key, value in values.items():
        if key in names:
            try:
                setattr(op, key, value)
            except (TypeError, ValueError):
                pass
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
    if not op_available(idname):
        layout.label(text=f"{text}: {idname} not available", icon="ERROR")
        return None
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
    no_height = None if s.height_image is not None else "Pick or load a height image"
    mesh = mesh_problem(context)

    box = layout.box()
    box.label(text="Material", icon="MATERIAL")
    box.prop(s, "technique")
    sub = box.column(align=True)
    sub.prop(s, "height_scale")
    sub.prop(s, "midlevel")
    if s.technique in MARCHING:
        sub.prop(s, "steps")
        if s.technique == "POM":
            sub.prop(s, "min_steps")
        if s.technique == "RELIEF":
            sub.prop(s, "refine_steps")
    if s.technique in {"POM", "RELIEF", "PPDM"}:
        box.prop(s, "shadow")
    height_name = s.height_image.name if s.height_image else ""
    _button(box, "bumpkit.setup_material", "Build Material", "NODE_MATERIAL", mesh or no_height, exec_now=True,
            technique=s.technique, height_image=height_name, height_scale=s.height_scale,
            midlevel=s.midlevel, steps=s.steps, min_steps=s.min_steps, refine_steps=s.refine_steps,
            shadow=s.shadow if s.technique != "CONE" else "NONE",
            # CONE has no OSL shader: always its node group.
            engine=preferences.get(context).shader_path if s.technique != "CONE" else "NODES")

    box = layout.box()
    box.label(text="Bake", icon="IMAGE_DATA")
    row = box.row(align=True)
    row.prop(s, "hybrid", text="")
    row.prop(s, "strength")
    box.prop(s, "overwrite")
    if no_height:
        r = box.row()
        r.enabled = False
        r.operator(jobs.BUMPKIT_OT_run_job.bl_idname, text="Bake Normal / Hybrid", icon="RENDER_STILL")
        box.label(text=no_height, icon="INFO")
    else:
        jobs.invoke_job(box, "bake_normal_map", "Bake Normal / Hybrid Map", "RENDER_STILL",
                        image=s.height_image.name, hybrid=s.hybrid, strength=s.strength,
                        method=preferences.get(context).default_normal_method, overwrite=s.overwrite)
        _button(box, "bumpkit.bake_normal_map", "Bake with Options...", "PREFERENCES", None,
                height_image=s.height_image.name, hybrid=s.hybrid, strength=s.strength,
                method=preferences.get(context).default_normal_method)
    box.prop(s, "slices")
    _button(box, "bumpkit.bake_distance_map", "Bake Distance Map", "MOD_DISPLACE", no_height, exec_now=True,
            image=height_name, slices=s.slices, overwrite=s.overwrite)
    draw_bake_maps(box, context)

    box = layout.box()
    box.label(text="Mesh", icon="MESH_DATA")
    box.prop(s, "tangent_method")
    method = s.tangent_method
    if method == "PREFERENCES":
        method = preferences.get(context).default_tangent_method
    n_meshes = sum(1 for o in context.selected_objects if o.type == "MESH")
    if n_meshes > 1 and op_available("bumpkit.compute_tangents"):
        # many (possibly big) meshes: one step per object, with progress and Esc
        jobs.invoke_job(box, "operator_per_object", f"Compute Tangents ({n_meshes} objects)",
                        "ORIENTATION_NORMAL", operator="bumpkit.compute_tangents",
                        props={"method": method})
    else:
        _button(box, "bumpkit.compute_tangents", "Compute Tangents", "ORIENTATION_NORMAL", mesh, exec_now=True,
                method=method)

    box = layout.box()
    box.label(text="Compare", icon="IMAGE_REFERENCE")
    path = image_file(s.height_image)
    why = no_height or (None if path else "Save the height image to a file first")
    if why:
        r = box.row()
        r.enabled = False
        r.operator(jobs.BUMPKIT_OT_run_job.bl_idname, text="Compare with Displace Modifier", icon="IMAGE_REFERENCE")
        box.label(text=why, icon="INFO")
    else:
        out_dir = compare_folder(context, s.height_image)
        jobs.invoke_job(box, "compare", "Compare with Displace Modifier", "IMAGE_REFERENCE",
                        height_path=path, out_dir=out_dir, height_scale=s.height_scale, midlevel=s.midlevel,
                        angles="90,60,45,30,15", resolution=64, samples=4)
        _button(box, "bumpkit.compare", "Compare with Options...", "PREFERENCES", None,
                height_path=path, out_dir=out_dir, height_scale=s.height_scale, midlevel=s.midlevel)


class BUMPKIT_PT_shader_editor(bpy.types.Panel):
    bl_idname = "BUMPKIT_PT_shader_editor"
    bl_label = "BumpKit"
    bl_space_type = "NODE_EDITOR"
    bl_region_type = "UI"
    bl_category = "BumpKit"

    @classmethod
    def poll(cls, context):
        space = context.space_data
        return space is not None and getattr(space, "tree_type", "") == "ShaderNodeTree"

    def draw(self, context):
        draw_bumpkit(self.layout, context)


class BUMPKIT_PT_material(bpy.types.Panel):
    bl_idname = "BUMPKIT_PT_material"
    bl_label = "BumpKit"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "material"
    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context):
        return context.object is not None

    def draw(self, context):
        draw_bumpkit(self.layout, context)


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
