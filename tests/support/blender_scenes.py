# SPDX-License-Identifier: GPL-3.0-or-later
"""Small scenes for the emission-render tests and the benchmarks: a top-view camera, a bumpy grid, a render."""

import bpy
import numpy as np

from addon.blender.scene import add_camera


def ortho_scene(resolution, ortho_scale, location, rotation=(0.0, 0.0, 0.0)):
    """The current scene with an orthographic camera ``cam`` and a square, transparent,
    colour-unmanaged (view transform Standard) film of ``resolution`` px at 100 %."""
    scene = bpy.context.scene
    add_camera(scene, "cam", location, rotation, ortho_scale=ortho_scale)
    r = scene.render
    r.resolution_x = r.resolution_y = resolution
    r.resolution_percentage = 100
    r.film_transparent = True
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    return scene


def render_bottom_up(path):
    """Render the scene to ``path`` (its format); returns RGBA (H, W, 4) float32, rows bottom-up
    (as Blender stores them)."""
    scene = bpy.context.scene
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(str(path), check_existing=False)
    img.colorspace_settings.name = "Non-Color"
    w, h = img.size
    buf = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(buf)
    bpy.data.images.remove(img)
    return buf.reshape(h, w, 4)


def bumpy_grid(subdivisions, amplitude, fx, fy):
    """A 2 x 2 primitive grid (the active object) of ``subdivisions`` vertices a side, lifted to
    z = amplitude * sin(fx * x) * cos(fy * y); the caller updates and shades the mesh."""
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=subdivisions, y_subdivisions=subdivisions, size=2.0)
    obj = bpy.context.object
    me = obj.data
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    co[:, 2] = amplitude * np.sin(fx * co[:, 0]) * np.cos(fy * co[:, 1])
    me.vertices.foreach_set("co", co.ravel())
    return obj
