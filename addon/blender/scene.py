# SPDX-License-Identifier: GPL-3.0-or-later
"""Small scene pieces the demo, the pictures and the tests share: a camera and a sun."""

import bpy


def add_camera(scene, name, location, rotation, ortho_scale=None):
    """A camera object linked to ``scene`` and made its camera (orthographic with ``ortho_scale``)."""
    data = bpy.data.cameras.new(name)
    if ortho_scale is not None:
        data.type = "ORTHO"
        data.ortho_scale = ortho_scale
    cam = bpy.data.objects.new(name, data)
    cam.location = location
    cam.rotation_euler = rotation
    scene.collection.objects.link(cam)
    scene.camera = cam
    return cam


def add_sun(scene, name, energy, rotation):
    """A sun lamp of ``energy`` turned by the Euler ``rotation``, linked to ``scene``."""
    data = bpy.data.lights.new(name, "SUN")
    data.energy = energy
    sun = bpy.data.objects.new(name, data)
    sun.rotation_euler = rotation
    scene.collection.objects.link(sun)
    return sun
