# SPDX-License-Identifier: GPL-3.0-or-later
"""Cycles' own bake of the light a height map's Displace-modifier relief bounces onto itself.

The relief is the grid of cycles_ao (one vertex per texel centre, the
Displace modifier, the map repeating around the tile), shaded with a Diffuse
BSDF of one albedo, lit by a sun (strength E, toward ``light``, its angle) and
a black world. ``bpy.ops.object.bake(type='DIFFUSE', pass_filter={'INDIRECT'})``
without the colour gives the indirect light per texel in the units of
core/bounce.py (irradiance over pi): what the relief's own faces send there.
"""

import math

import bpy
import numpy as np
from mathutils import Vector

from addon.blender import images
from cycles_ao import displaced_relief


def cycles_bounce(height, height_scale, texel_size, albedo, light, strength=1.0, sun_angle=0.00918, samples=256,
                  margin=None, bounces=8, world=0.0):
    """The indirect diffuse light of the displaced relief, float32 (H, W) in file row order."""
    height = np.asarray(height, np.float32)
    n = height.shape[0]
    margin = int(math.ceil(0.5 * n)) if margin is None else margin
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device = "CPU"
    c.samples = int(samples)
    c.use_denoising = False
    c.use_adaptive_sampling = False
    c.max_bounces = c.diffuse_bounces = int(bounces)
    if scene.world is None:
        scene.world = bpy.data.worlds.new("World")
    if scene.world.node_tree is None:
        scene.world.use_nodes = True
    bg = next(nd for nd in scene.world.node_tree.nodes if nd.bl_idname == "ShaderNodeBackground")
    bg.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    bg.inputs["Strength"].default_value = float(world)
    sun_data = bpy.data.lights.new("bumpkit_bounce_sun", "SUN")
    sun_data.energy = float(strength)
    sun_data.angle = float(sun_angle)
    sun = bpy.data.objects.new("bumpkit_bounce_sun", sun_data)
    sun.rotation_euler = Vector(light).normalized().to_track_quat("Z", "Y").to_euler()
    scene.collection.objects.link(sun)

    obj = displaced_relief("bumpkit_bounce", height, height_scale, texel_size, margin)

    target = bpy.data.images.new("bumpkit_bounce_bake", n, n, float_buffer=True)
    images.set_non_color(target)
    mat = bpy.data.materials.new("bumpkit_bounce_bake")
    mat.use_nodes = True
    nt = mat.node_tree
    bsdf = next(nd for nd in nt.nodes if nd.bl_idname == "ShaderNodeBsdfPrincipled")
    diffuse = nt.nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (albedo, albedo, albedo, 1.0)
    out = next(nd for nd in nt.nodes if nd.bl_idname == "ShaderNodeOutputMaterial")
    nt.nodes.remove(bsdf)
    nt.links.new(diffuse.outputs["BSDF"], out.inputs["Surface"])
    node = nt.nodes.new("ShaderNodeTexImage")
    node.image = target
    nt.nodes.active = node
    obj.data.materials.append(mat)
    for o in list(bpy.context.view_layer.objects):
        o.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.bake(type="DIFFUSE", pass_filter={"INDIRECT"}, margin=2, use_clear=True,
                        use_selected_to_active=False)
    return images.image_to_array(target)[:, :, 0].copy()
