# SPDX-License-Identifier: GPL-3.0-or-later
"""Operator ``bumpkit.setup_material``: a height image to a new material of a technique.

Builds on the active mesh object with :func:`addon.materials.build_material`:
a NEW material appended to its slots (the user's materials stay), undoable.
The height image is an image of this file (by name) or a file path to load.
The light for self-shadowing is a light object, which the material follows
live through drivers (its direction: a sun's +Z axis, otherwise from the
object's origin to the light; a sun's Angle and Strength for DISC shadows;
addon/blender/lighting.py), or a fixed world-space direction. Occlusion
FROM HEIGHT bakes the relief's ambient occlusion and applies it to the
world's light only; a cavity image darkens the base colour.

Engine: AUTO builds Cycles' output with the OSL script where the technique
has one and the scene already renders with Cycles' OSL shading system on
the CPU, with node groups otherwise (``engines.auto_engine``); it never
switches the scene, and reports when a switch would speed the technique up
(the rows with ``osl_faster``: RELIEF, POM, CONE). OSL switches the scene
to Cycles with OSL; NODES forces the node groups. Eevee's output always
uses node groups. OSL covers the
techniques whose row has an OSL branch (``techniques.osl_ids()``).

The technique enum and the options drawn for each technique come from the
technique table (``addon/techniques.py``); the operator builds an
:class:`addon.spec.MaterialSpec` and hands it to ``build_material``.
"""

import os

import bpy

from .. import techniques
from ..blender import images as bk_images, materials
from ..core.errors import BumpKitError
from ..core import parallel
from ..core.heightmap import range_note
from ..spec import Lighting, March, MaterialSpec, NormalSource, Shadow
from ..ui.items import SHADOWS

_ENGINES = [("AUTO", "Auto", "OSL when the scene renders with Cycles' OSL on the CPU, node groups "
                             "otherwise (never switches the scene; suggests it where OSL is faster)"),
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


class BUMPKIT_OT_setup_material(bpy.types.Operator):
    """Add a new BumpKit material (bump, normal map, parallax family, PPDM, CONE or Displace) to the active object"""

    bl_idname = "bumpkit.setup_material"
    bl_label = "Set Up BumpKit Material"
    bl_options = {"REGISTER", "UNDO"}

    height_image: bpy.props.StringProperty(name="Height Image", description="Image name in this file, or a file path")
    color_image: bpy.props.StringProperty(name="Color Image", description="Base colour (default: a UV grid)")
    normal_image: bpy.props.StringProperty(name="Normal Image", description="Tangent-space normal map for shading")
    hybrid_image: bpy.props.StringProperty(name="Hybrid Image", description="Hybrid normal+height map for shading")
    hybrid_channel: bpy.props.EnumProperty(
        name="Hybrid Height", default="AUTO",
        items=[("AUTO", "Auto", "Alpha when the image's alpha mode is Channel Packed, else blue"),
               ("ALPHA", "Alpha", "RGB holds the normal, A the height"),
               ("BLUE", "Blue", "R, G hold n_x, n_y; B holds the height")])
    technique: bpy.props.EnumProperty(name="Technique", items=techniques.enum_items(), default="POM")
    height_scale: bpy.props.FloatProperty(name="Height Scale", default=0.05, min=0.0, soft_max=1.0, unit="LENGTH",
                                          description="H: object units for a height difference of 1")
    midlevel: bpy.props.FloatProperty(name="Midlevel", default=1.0, min=0.0, max=1.0,
                                      description="Height at the polygon (1: everything carved inward)")
    steps: bpy.props.IntProperty(name="Steps", default=32, min=1, max=1024, description="Linear steps (POM: maximum)")
    min_steps: bpy.props.IntProperty(name="Min Steps", default=8, min=1, max=1024, description="POM: steps at normal incidence")
    refine_steps: bpy.props.IntProperty(name="Refine Steps", default=6, min=0, max=64, description="Relief, PPDM: bisection steps")
    finish_cells: bpy.props.IntProperty(
        name="Exact Finish Cells", default=0, min=0, max=1024,
        description="PPDM: finish the sphere trace on the Displace surface's triangles, at most this many cells (0: off)")
    search_steps: bpy.props.IntProperty(
        name="Search Steps", default=0, min=0, max=1024,
        description="Exact: search this many even steps on the triangles first, then walk only the cells of the "
                    "step where the ray first is below: far fewer reads on large maps, but it misses features "
                    "thinner than one step along the ray (0: walk every cell)")
    step_texels: bpy.props.FloatProperty(
        name="Texels per Step", default=0.0, min=0.0, soft_max=8.0,
        description="Relief, POM: step count follows the texels the ray crosses, capped by Steps (0: off)")
    shadow: bpy.props.EnumProperty(name="Self-Shadowing", items=SHADOWS, default="NONE")
    shadow_steps: bpy.props.IntProperty(name="Shadow Steps", default=16, min=1, max=1024)
    shadow_softness: bpy.props.FloatProperty(name="Shadow Softness", default=0.1, min=1e-4, max=10.0)
    light: bpy.props.StringProperty(name="Light", description="Light object the shadows follow live (drivers)")
    occlusion: bpy.props.EnumProperty(
        name="World Occlusion", default="NONE",
        items=[("NONE", "None", "The world lights the relief unoccluded"),
               ("HEIGHT", "From Height", "Ambient occlusion baked from the height, on the world's light only")])
    relief_light: bpy.props.BoolProperty(
        name="Relief's Own Light", default=True,
        description="With Sun Disc shadows and World Occlusion: bake the light the relief bounces onto itself "
                    "(for the sun's direction now; build again after turning the sun) and mirror it in the glossy "
                    "reflection; off: the relief adds no light of its own (no bake)")
    cavity_image: bpy.props.StringProperty(name="Cavity", description="Cavity map (0.5 flat, dark concave): darkens the base colour")
    cavity_strength: bpy.props.FloatProperty(name="Cavity Strength", default=1.0, min=0.0, max=1.0)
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
        wm = context.window_manager

        def progress(done, total):
            # Blender's cursor counter: the share done of the bake pass under way (a build of EXACT's
            # light runs several, its bounce bake up to a minute on a 1024 px map).
            wm.progress_update(int(100 * done / total))

        wm.progress_begin(0, 100)
        try:
            with parallel.reporting(progress):
                mat = self._run(context)
        except BumpKitError as exc:
            # A warning, not an error: scripts calling the operator get CANCELLED, not an exception.
            self.report({"WARNING"}, str(exc))
            return {"CANCELLED"}
        finally:
            wm.progress_end()
        self.report({"INFO"}, f"added material {mat.name!r} ({self.technique}, H = {self.height_scale:g}, "
                              f"m = {self.midlevel:g})")
        note = self._range_note()
        if note:
            self.report({"WARNING"}, note)
        return {"FINISHED"}

    def _range_note(self):
        """core/heightmap.range_note for a marching technique on a float height image, else None."""
        image = bpy.data.images.get(self.height_image)
        if image is None or not techniques.get(self.technique).marches:
            return None
        span = bk_images.height_range(image)
        return None if span is None else range_note(*span, self.height_scale, self.midlevel,
                                                    what=f"height image {image.name!r}")

    def _run(self, context):
        obj = context.active_object
        if obj is None:
            raise BumpKitError("no active object: select a mesh")
        if obj.type != "MESH":
            raise BumpKitError(f"active object {obj.name!r} is a {obj.type.lower()}, not a mesh")
        if len(obj.data.uv_layers) == 0:
            raise BumpKitError(f"mesh {obj.data.name!r} has no UV map: unwrap it first (UV > Unwrap)")
        hybrid = _image(self.hybrid_image, "hybrid", False)
        # A hybrid map alone is the one texture: its alpha or blue is the height.
        height = _image(self.height_image, "height", hybrid is None)
        color = _image(self.color_image, "color", False)
        normal = _image(self.normal_image, "normal", False)
        light = None
        if self.light:
            light = bpy.data.objects.get(self.light)
            if light is None:
                raise BumpKitError(f"no object named {self.light!r} for the light direction")
        elif self.shadow == "DISC":
            # The sun finds itself: the scene's first sun (by name) when no light is named.
            suns = sorted((o for o in context.scene.objects if o.type == "LIGHT" and o.data.type == "SUN"),
                          key=lambda o: o.name)
            light = suns[0] if suns else None
        row = techniques.get(self.technique)
        scene = context.scene
        if self.engine == "OSL" and not row.has_osl:
            raise BumpKitError(f"OSL offers {', '.join(techniques.osl_ids())}, not {self.technique}")
        # Built in the node groups only: the sun disc, the world's occlusion, PPDM's exact finish.
        node_only = (self.shadow == "DISC" or self.occlusion != "NONE"
                     or (row.uses("finish_cells") and self.finish_cells > 0)
                     or (row.uses("search_steps") and self.search_steps > 0))
        use_osl = row.has_osl and self.engine == "OSL"
        engine = "OSL" if use_osl else ("AUTO" if self.engine == "AUTO" and row.has_osl and not node_only else "NODES")
        cavity = _image(self.cavity_image, "cavity", False)
        spec = MaterialSpec(
            self.technique, height, height_scale=self.height_scale, midlevel=self.midlevel, color_image=color,
            wrap=self.wrap,
            march=March(steps=self.steps, min_steps=self.min_steps, refine_steps=self.refine_steps,
                        sampling=self.sampling, engine=engine,
                        finish_cells=self.finish_cells if row.uses("finish_cells") and not use_osl else 0,
                        search_steps=self.search_steps if row.uses("search_steps") and not use_osl else 0,
                        step_texels=self.step_texels if row.uses("step_texels") else 0.0),
            # Options the technique does not use stay at their defaults (the dialog hides them).
            shadow=Shadow(self.shadow if row.uses("shadow") else "NONE", steps=self.shadow_steps, softness=self.shadow_softness,
                          direction=tuple(self.light_direction), light=light),
            lighting=Lighting(occlusion=self.occlusion if row.marches else "NONE",
                              cavity_image=cavity if row.marches else None, cavity_strength=self.cavity_strength,
                              bounce=self.relief_light),
            normal=NormalSource(normal_image=normal if row.uses("normal_image") else None,
                                hybrid_image=hybrid if row.uses("hybrid_image") or height is None else None,
                                hybrid_channel=None if self.hybrid_channel == "AUTO" else self.hybrid_channel,
                                tangent_source=self.tangent_source))
        mat = materials.build_material(obj, spec)
        if use_osl:
            from ..blender import osl

            osl.enable_osl(scene)
        elif self.engine == "AUTO" and row.osl_faster and mat.get("bumpkit_engine") == "NODES":
            # AUTO never switches the scene (every other material would run through OSL too).
            self.report({"INFO"}, f"{row.label} renders faster with OSL on the CPU: set Render > Shading "
                                  "System to Open Shading Language (and the device to CPU), then add it again "
                                  "with Engine Auto or OSL")
        return mat

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop_search(self, "height_image", bpy.data, "images")
        layout.prop(self, "technique")
        layout.prop(self, "height_scale")
        layout.prop(self, "midlevel")
        layout.prop_search(self, "color_image", bpy.data, "images")
        row = techniques.get(self.technique)
        for option in ("normal_image", "hybrid_image"):
            if row.uses(option):
                layout.prop_search(self, option, bpy.data, "images")
        if self.hybrid_image:
            layout.prop(self, "hybrid_channel")
        for option in ("steps", "min_steps", "refine_steps", "finish_cells", "search_steps", "step_texels"):
            if row.uses(option):
                layout.prop(self, option)
        if row.uses("shadow"):
            layout.prop(self, "shadow")
            if self.shadow != "NONE":
                layout.prop(self, "shadow_steps")
                layout.prop_search(self, "light", bpy.data, "objects")
                if not self.light:
                    layout.prop(self, "light_direction")
                if self.shadow == "SOFT":
                    layout.prop(self, "shadow_softness")
        if row.marches:
            layout.prop(self, "occlusion")
            if self.occlusion != "NONE":
                layout.prop(self, "relief_light")
            layout.prop_search(self, "cavity_image", bpy.data, "images")
            if self.cavity_image:
                layout.prop(self, "cavity_strength")
        for option in ("engine", "tangent_source", "wrap", "sampling"):
            if row.uses(option):
                layout.prop(self, option)

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)


_CLASSES = (BUMPKIT_OT_setup_material,)


register, unregister = bpy.utils.register_classes_factory(_CLASSES)
