# SPDX-License-Identifier: GPL-3.0-or-later
"""Operator ``bumpkit.setup_material``: a height image to a new material of a technique.

Builds on the active mesh object with :func:`addon.materials.build_material`:
a NEW material appended to its slots (the user's materials stay), undoable.
The height image is an image of this file (by name) or a file path to load.
The light for self-shadowing is a light object (its direction is captured
now: a sun's -Z axis, otherwise from the object's origin to the light) or a
world-space direction.

Engine: AUTO uses the node groups (they run in Eevee and Cycles) unless the
scene already renders with Cycles' OSL shading system; OSL switches the
scene to Cycles with OSL; NODES forces the node groups. OSL covers the
parallax family and PPDM; CONE always uses its node group.
"""

import os

import bpy
from mathutils import Vector

from ..blender import materials
from ..core.errors import BumpKitError

_TECHNIQUES = [
    ("FLAT", "Flat", "Colour only, no relief"),
    ("BUMP", "Bump", "Blender's Bump node (Distance = height scale)"),
    ("NORMAL_MAP", "Normal Map", "Normal map baked from the height (matches the Displace modifier)"),
    ("PARALLAX", "Parallax", "Parallax mapping (Kaneko 2001)"),
    ("PARALLAX_LIMITED", "Parallax (Offset Limited)", "Offset-limited parallax (Welsh 2004)"),
    ("RELIEF", "Relief Mapping", "Linear then binary search (Policarpo et al. 2005)"),
    ("POM", "Parallax Occlusion", "POM with view-dependent steps (Tatarchuk 2006)"),
    ("PPDM", "Distance-Map Displacement", "Sphere tracing a distance map (Donnelly 2005)"),
    ("CONE", "Relaxed Cone Stepping", "Cone step mapping on a baked cone map (Dummer 2006); nodes only"),
    ("DISPLACE_MODIFIER", "Displace Modifier", "Ground truth: a subdivided copy with Blender's Displace modifier"),
]
_SHADOWS = [("NONE", "None", "No self-shadowing"), ("HARD", "Hard", "Hard self-shadowing"),
            ("SOFT", "Soft", "Soft self-shadowing (penumbra estimate)")]
_ENGINES = [("AUTO", "Auto", "Node groups, or OSL when the scene uses Cycles' OSL shading system"),
            ("NODES", "Nodes", "Node groups (Eevee and Cycles)"),
            ("OSL", "OSL", "OSL script (Cycles with Open Shading Language; switches the scene)")]
_TANGENTS = [("MIKKTSPACE", "MikkTSpace", "Blender's tangents of the UV map, scaled by the measured UV size"),
             ("ATTRIBUTE", "BumpKit Attributes", "The bumpkit_tangent / bumpkit_bitangent attributes")]
_WRAPS = [("REPEAT", "Repeat", "The textures tile"), ("CLAMP", "Clamp", "Edges clamp; rays leaving the texture are cut out")]


def _image(name_or_path, what, required):
    """An image by datablock name or by file path (loaded Non-Color), or None."""
    from ..blender.images import load_image

    value = (name_or_path or "").strip()
    if not value:
        if required:
            raise BumpKitError(f"no {what} image given: pick an image or a file")
        return None
    img = bpy.data.images.get(value)
    if img is not None:
        return img
    path = bpy.path.abspath(value)
    if os.path.sep in value or os.path.splitext(value)[1]:
        if os.path.isfile(path):
            return load_image(path, non_color=(what != "color"))
        raise BumpKitError(f"{what} image {value!r}: no image of that name and no such file")
    raise BumpKitError(f"{what} image {value!r}: no image of that name in this file")


def light_direction_of(light_obj, target_obj):
    """World-space unit vector toward ``light_obj`` from ``target_obj``'s origin."""
    if light_obj.type == "LIGHT" and light_obj.data.type == "SUN":
        d = light_obj.matrix_world.to_3x3() @ Vector((0.0, 0.0, 1.0))
    else:
        d = light_obj.matrix_world.translation - target_obj.matrix_world.translation
    if d.length == 0.0:
        raise BumpKitError(f"light {light_obj.name!r} sits at the object's origin: no direction")
    return tuple(d.normalized())


class BUMPKIT_OT_setup_material(bpy.types.Operator):
    """Add a new BumpKit material (bump, normal map, parallax family, PPDM, CONE or Displace) to the active object"""

    bl_idname = "bumpkit.setup_material"
    bl_label = "Set Up BumpKit Material"
    bl_options = {"REGISTER", "UNDO"}

    height_image: bpy.props.StringProperty(name="Height Image", description="Image name in this file, or a file path")
    color_image: bpy.props.StringProperty(name="Color Image", description="Base colour (default: a UV grid)")
    normal_image: bpy.props.StringProperty(name="Normal Image", description="Tangent-space normal map for shading")
    hybrid_image: bpy.props.StringProperty(name="Hybrid Image", description="Hybrid normal+height map for shading")
    technique: bpy.props.EnumProperty(name="Technique", items=_TECHNIQUES, default="POM")
    height_scale: bpy.props.FloatProperty(name="Height Scale", default=0.05, min=0.0, soft_max=1.0, unit="LENGTH",
                                          description="H: object units for a height difference of 1")
    midlevel: bpy.props.FloatProperty(name="Midlevel", default=1.0, min=0.0, max=1.0,
                                      description="Height at the polygon (1: everything carved inward)")
    steps: bpy.props.IntProperty(name="Steps", default=32, min=1, max=1024, description="Linear steps (POM: maximum)")
    min_steps: bpy.props.IntProperty(name="Min Steps", default=8, min=1, max=1024, description="POM: steps at normal incidence")
    refine_steps: bpy.props.IntProperty(name="Refine Steps", default=6, min=0, max=64, description="Relief: bisection steps")
    shadow: bpy.props.EnumProperty(name="Self-Shadowing", items=_SHADOWS, default="NONE")
    shadow_steps: bpy.props.IntProperty(name="Shadow Steps", default=16, min=1, max=1024)
    shadow_softness: bpy.props.FloatProperty(name="Shadow Softness", default=0.1, min=1e-4, max=10.0)
    light: bpy.props.StringProperty(name="Light", description="Light object whose direction shadows follow (captured now)")
    light_direction: bpy.props.FloatVectorProperty(name="Light Direction", size=3, default=(0.0, 0.0, 1.0),
                                                   subtype="DIRECTION", description="World space, toward the light")
    engine: bpy.props.EnumProperty(name="Engine", items=_ENGINES, default="AUTO")
    tangent_source: bpy.props.EnumProperty(name="Tangents", items=_TANGENTS, default="MIKKTSPACE")
    wrap: bpy.props.EnumProperty(name="Edges", items=_WRAPS, default="REPEAT")
    sampling: bpy.props.EnumProperty(
        name="Height Reads", default="EXACT",
        items=[("EXACT", "Exact", "Bilinear from four unfiltered reads: matches the reference in Eevee and Cycles"),
               ("LINEAR", "Linear", "One filtered read: faster in Cycles, blurred by Eevee at grazing angles")])

    @classmethod
    def poll(cls, context):
        return context.mode == "OBJECT"

    def execute(self, context):
        try:
            mat = self._run(context)
        except BumpKitError as exc:
            # A warning, not an error: scripts calling the operator get CANCELLED, not an exception.
            self.report({"WARNING"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"added material {mat.name!r} ({self.technique}, H = {self.height_scale:g}, "
                              f"m = {self.midlevel:g})")
        return {"FINISHED"}

    def _run(self, context):
        obj = context.active_object
        if obj is None:
            raise BumpKitError("no active object: select a mesh")
        if obj.type != "MESH":
            raise BumpKitError(f"active object {obj.name!r} is a {obj.type.lower()}, not a mesh")
        if len(obj.data.uv_layers) == 0:
            raise BumpKitError(f"mesh {obj.data.name!r} has no UV map: unwrap it first (UV > Unwrap)")
        height = _image(self.height_image, "height", True)
        color = _image(self.color_image, "color", False)
        normal = _image(self.normal_image, "normal", False)
        hybrid = _image(self.hybrid_image, "hybrid", False)
        direction = tuple(self.light_direction)
        if self.light:
            light_obj = bpy.data.objects.get(self.light)
            if light_obj is None:
                raise BumpKitError(f"no object named {self.light!r} for the light direction")
            direction = light_direction_of(light_obj, obj)
        has_osl = self.technique in materials.OSL_TECHNIQUES
        scene = context.scene
        use_osl = has_osl and (self.engine == "OSL" or (
            self.engine == "AUTO" and scene.render.engine == "CYCLES" and scene.cycles.shading_system))
        if self.engine == "OSL" and not has_osl:
            raise BumpKitError(f"OSL offers {', '.join(materials.OSL_TECHNIQUES)}, not {self.technique}")
        mat = materials.build_material(
            obj, self.technique, height, height_scale=self.height_scale, midlevel=self.midlevel,
            color_image=color, normal_image=normal, hybrid_image=hybrid, steps=self.steps,
            min_steps=self.min_steps, refine_steps=self.refine_steps, shadow=self.shadow,
            light_direction=direction, use_osl=use_osl, tangent_source=self.tangent_source, wrap=self.wrap,
            shadow_steps=self.shadow_steps, shadow_softness=self.shadow_softness, sampling=self.sampling)
        if use_osl:
            from ..blender import osl

            osl.enable_osl(scene)
        return mat

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop_search(self, "height_image", bpy.data, "images")
        layout.prop(self, "technique")
        layout.prop(self, "height_scale")
        layout.prop(self, "midlevel")
        layout.prop_search(self, "color_image", bpy.data, "images")
        layout.prop_search(self, "normal_image", bpy.data, "images")
        layout.prop_search(self, "hybrid_image", bpy.data, "images")
        if self.technique in ("RELIEF", "POM", "PPDM", "CONE"):
            layout.prop(self, "steps")
        if self.technique == "POM":
            layout.prop(self, "min_steps")
        if self.technique in ("RELIEF", "PPDM"):
            layout.prop(self, "refine_steps")
        if self.technique == "CONE":
            layout.prop(self, "tangent_source")
            layout.prop(self, "wrap")
        if self.technique in ("PARALLAX", "PARALLAX_LIMITED", "RELIEF", "POM", "PPDM"):
            layout.prop(self, "shadow")
            if self.shadow != "NONE":
                layout.prop(self, "shadow_steps")
                layout.prop_search(self, "light", bpy.data, "objects")
                if not self.light:
                    layout.prop(self, "light_direction")
                if self.shadow == "SOFT":
                    layout.prop(self, "shadow_softness")
            layout.prop(self, "engine")
            layout.prop(self, "tangent_source")
            layout.prop(self, "wrap")
            layout.prop(self, "sampling")

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)


_CLASSES = (BUMPKIT_OT_setup_material,)


register, unregister = bpy.utils.register_classes_factory(_CLASSES)
