# SPDX-License-Identifier: GPL-3.0-or-later
"""The ground truth: a copy of an object displaced by Blender's Displace modifier (conventions.md:
direction Normal, UV coordinates, strength H, mid level m), subdivided to at least one quad per
height texel, or cut into exactly one quad per texel (the comparison's plane). Re-exported by
:mod:`addon.blender.materials`, whose DISPLACE_MODIFIER technique and the comparison use it."""

import math

import bpy
import numpy as np

from ..core.errors import BumpKitError, MeshError
from . import compat
from .images import set_non_color
from .mesh import quad_grid
from .uv_measure import uv_name

#: The most Simple-subdivision levels :func:`subdivision_levels` gives by default (an interactive cap).
MAX_SUBDIV_LEVELS = 8


def subdivision_levels(mesh, image, uv_map=None):
    """Simple-subdivision levels giving at least one quad per height texel on every face."""
    uv_map = uv_map or uv_name(mesh)
    n = len(mesh.loops)
    uv = np.empty(n * 2, np.float32)
    mesh.uv_layers[uv_map].data.foreach_get("uv", uv)
    uv = uv.reshape(-1, 2)
    starts = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    if starts.size == 0:
        raise MeshError(f"mesh '{mesh.name}' has no faces")
    lo = np.minimum.reduceat(uv, starts, axis=0)
    hi = np.maximum.reduceat(uv, starts, axis=0)
    w, h = image.size
    texels = float(np.max(np.maximum((hi[:, 0] - lo[:, 0]) * w, (hi[:, 1] - lo[:, 1]) * h)))
    return int(min(MAX_SUBDIV_LEVELS, max(0, math.ceil(math.log2(max(texels, 1.0))))))


def add_displace_copy(obj, height_image, *, height_scale, midlevel, subdivisions=None, quads=None):
    """A subdivided copy of ``obj`` displaced by Blender's Displace modifier.

    Simple subdivision (``subdivisions`` levels; default: enough for one quad
    per height texel, at most MAX_SUBDIV_LEVELS) or, for a single-quad ``obj``,
    ``quads = (nx, ny)``: its quad cut into exactly that many (blender/mesh.quad_grid,
    no subdivision), then Displace with
    direction NORMAL, texture coordinates UV, strength H, mid_level m, on an
    IMAGE texture of the height image (extension repeat). The copy has its
    own mesh and is linked to the same collections; ``obj`` is not changed.
    """
    if obj is None or obj.type != "MESH":
        raise MeshError("the Displace ground truth needs a mesh object")
    if height_image is None:
        raise BumpKitError("no height image given")
    uv_map = uv_name(obj.data)
    set_non_color(height_image)
    copy = obj.copy()
    copy.name = f"{obj.name} BumpKit Displace"
    if quads is None:
        copy.data = obj.data.copy()
        levels = subdivision_levels(obj.data, height_image, uv_map) if subdivisions is None else int(subdivisions)
    else:
        copy.data = quad_grid(obj.data, quads, copy.name)
        levels = 0
    for coll in obj.users_collection:
        coll.objects.link(copy)
    if levels > 0:
        sub = copy.modifiers.new("BumpKit Subdivide", "SUBSURF")
        sub.subdivision_type = "SIMPLE"
        sub.levels = levels
        sub.render_levels = levels
        compat.subsurf_keep_uvs(sub)
    tex = bpy.data.textures.new(f"BumpKit height [{height_image.name}]", "IMAGE")
    tex.image = height_image
    tex.extension = "REPEAT"
    tex.use_interpolation = True
    compat.texture_no_mipmap(tex)
    disp = copy.modifiers.new("BumpKit Displace", "DISPLACE")
    disp.texture = tex
    disp.direction = "NORMAL"
    disp.texture_coords = "UV"
    disp.uv_layer = uv_map
    disp.strength = float(height_scale)
    disp.mid_level = float(midlevel)
    copy["bumpkit_height_scale"] = float(height_scale)
    copy["bumpkit_midlevel"] = float(midlevel)
    return copy
