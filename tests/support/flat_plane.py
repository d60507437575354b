# SPDX-License-Identifier: GPL-3.0-or-later
"""A flat plane facing +Z under a uniform grey world and an optional sun, seen by a small
orthographic camera, with a Principled BSDF of a constant normal: how Cycles lights a closure,
measured as the mean of a few pixels (tests/blender/test_terminator.py, test_specular_weight.py)."""

import math

import bpy
import numpy as np
from mathutils import Vector

SAMPLES = 256


def scene(sun_dir=None, sun_strength=0.0, world=0.0, view_deg=0.0, size=2.0, samples=SAMPLES):
    """The scene; ``view_deg``: the camera's angle from the plane's normal (tilted about X)."""
    sc = bpy.context.scene
    for obj in list(sc.collection.objects):  # one plane, one camera, one sun per render
        bpy.data.objects.remove(obj)
    h = size / 2.0
    mesh = bpy.data.meshes.new("Flat")
    mesh.from_pydata([(-h, -h, 0), (h, -h, 0), (h, h, 0), (-h, h, 0)], [], [(0, 1, 2, 3)])
    plane = bpy.data.objects.new("Flat", mesh)
    sc.collection.objects.link(plane)
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = 0.3
    r = math.radians(view_deg)
    cam.location = (0.0, -3.0 * math.sin(r), 3.0 * math.cos(r))
    cam.rotation_euler = (r, 0.0, 0.0)
    sc.collection.objects.link(cam)
    sc.camera = cam
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = samples
    sc.cycles.use_denoising = False
    sc.cycles.seed = 5
    sc.render.resolution_x = sc.render.resolution_y = 8
    sc.render.image_settings.file_format = "OPEN_EXR"
    sc.view_settings.view_transform = "Standard"
    w = bpy.data.worlds.new("Grey")
    w.use_nodes = True
    bg = next(n for n in w.node_tree.nodes if n.bl_idname == "ShaderNodeBackground")
    bg.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    bg.inputs["Strength"].default_value = world
    sc.world = w
    if sun_dir is not None:
        sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
        sun.data.energy = sun_strength
        sun.data.angle = 0.0
        sun.rotation_euler = Vector(sun_dir).normalized().to_track_quat("Z", "Y").to_euler()
        sc.collection.objects.link(sun)
    return sc, plane


def principled(plane, normal=(0.0, 0.0, 1.0), albedo=0.5, ior=1.0, roughness=0.5):
    """The plane's material: a Principled BSDF of constant ``normal``; returns (material, bsdf)."""
    mat = bpy.data.materials.new("Flat")
    mat.use_nodes = True
    nt = mat.node_tree
    bsdf = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled")
    bsdf.inputs["IOR"].default_value = ior
    bsdf.inputs["Roughness"].default_value = roughness
    bsdf.inputs["Base Color"].default_value = (albedo, albedo, albedo, 1.0)
    n = nt.nodes.new("ShaderNodeCombineXYZ")
    for i in range(3):
        n.inputs[i].default_value = normal[i]
    nt.links.new(n.outputs[0], bsdf.inputs["Normal"])
    plane.data.materials.append(mat)
    return mat, bsdf


def scale_input(mat, socket, factor, value):
    """Link ``value`` times the output ``factor`` (a socket of ``mat``'s tree) into ``socket``."""
    nt = mat.node_tree
    mul = nt.nodes.new("ShaderNodeMath")
    mul.operation = "MULTIPLY"
    mul.inputs[1].default_value = value
    nt.links.new(factor, mul.inputs[0])
    nt.links.new(mul.outputs[0], socket)


def render_mean(sc, tmp_path):
    """The mean red value of a render (the scenes are grey)."""
    path = str(tmp_path / "flat.exr")
    sc.render.filepath = path
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(path)
    px = np.empty(len(img.pixels), np.float32)
    img.pixels.foreach_get(px)
    bpy.data.images.remove(img)
    return float(px.reshape(-1, 4)[:, 0].mean())
