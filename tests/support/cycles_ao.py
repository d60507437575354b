# SPDX-License-Identifier: GPL-3.0-or-later
"""Cycles' own AO bake of a height map's Displace-modifier surface (needs bpy).

The surface is a grid with one vertex at every texel centre (UV (i + 0.5) / n),
displaced by Blender's Displace modifier (direction Z, UV coordinates, the
height image with Closest sampling and Repeat extension, strength H, mid level
0): every vertex sits exactly at z = H h of its texel. The grid reaches
``margin`` texels beyond the map on every side (the texture repeats), so the
relief around the tile occludes as a tiling relief does. Cycles bakes AO
(``bpy.ops.object.bake(type='AO')``) into an image with the object's own UVs;
only the faces inside [0, 1]^2 land in it. The bake is at the displaced
surface point of each texel, cosine-weighted about the smooth-shaded normal,
with the world's AO distance = the radius.
"""

import time

import bpy
import numpy as np

from addon.blender import images


def _grid(n, margin, texel):
    idx = np.arange(-margin, n + margin)
    m = idx.size
    cx, cy = np.meshgrid(idx, idx)  # cy: row index of the file (0 = top)
    # Object x grows with columns, y grows upward (t): row r sits at t = 1 - (r + 0.5) / n.
    pos = np.stack([(cx + 0.5) * texel, (n - cy - 0.5) * texel, np.zeros_like(cx, float)], -1).reshape(-1, 3)
    uv = np.stack([(cx + 0.5) / n, 1.0 - (cy + 0.5) / n], -1).reshape(-1, 2)
    a = (np.arange(m - 1)[:, None] * m + np.arange(m - 1)[None, :]).ravel()
    quads = np.stack([a + m, a + m + 1, a + 1, a], -1)  # counter-clockwise seen from +z
    return pos, uv, quads


def _mesh_object(name, pos, uv, quads):
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(pos))
    mesh.vertices.foreach_set("co", pos.astype(np.float32).ravel())
    mesh.loops.add(quads.size)
    mesh.loops.foreach_set("vertex_index", quads.astype(np.int32).ravel())
    mesh.polygons.add(len(quads))
    mesh.polygons.foreach_set("loop_start", (np.arange(len(quads)) * 4).astype(np.int32))
    mesh.polygons.foreach_set("loop_total", np.full(len(quads), 4, np.int32))
    layer = mesh.uv_layers.new(name="UVMap")
    layer.data.foreach_set("uv", uv[quads.ravel()].astype(np.float32).ravel())
    mesh.update()
    mesh.validate()
    mesh.polygons.foreach_set("use_smooth", np.ones(len(quads), bool))
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def displaced_relief(name, height, height_scale, texel_size, margin):
    """The grid of :func:`_grid` with the Displace modifier (Z, UV, the height with Closest sampling
    and Repeat, strength H, mid level 0): every texel-centre vertex at z = H h."""
    n = height.shape[0]
    himg = images.array_to_image(f"{name}_height", height, float_buffer=True, overwrite=True)
    tex = bpy.data.textures.new(f"{name}_height", "IMAGE")
    tex.image = himg
    tex.extension = "REPEAT"
    tex.use_interpolation = False
    if hasattr(tex, "use_mipmap"):
        tex.use_mipmap = False
    obj = _mesh_object(f"{name}_relief", *_grid(n, margin, texel_size))
    disp = obj.modifiers.new("Displace", "DISPLACE")
    disp.texture = tex
    disp.direction = "Z"
    disp.texture_coords = "UV"
    disp.uv_layer = "UVMap"
    disp.strength = float(height_scale)
    disp.mid_level = 0.0
    return obj


def cycles_ao(height, height_scale, texel_size, radius, samples=64, margin=None, threads=0):
    """Cycles' AO bake of the displaced relief, float32 (H, W) in file row order.

    Returns ``(ao, seconds, z_error)``: the bake, the wall time of the bake
    call alone, and the largest |z - H h| of the evaluated vertices (the
    Displace modifier must reproduce the heights).
    """
    height = np.asarray(height, np.float32)
    n = height.shape[0]
    if height.shape != (n, n):
        raise ValueError("square maps only")
    margin = int(np.ceil(radius / texel_size)) + 2 if margin is None else margin
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = int(samples)
    scene.cycles.use_denoising = False
    if hasattr(scene.cycles, "use_adaptive_sampling"):
        scene.cycles.use_adaptive_sampling = False
    if threads:
        scene.render.threads_mode = "FIXED"
        scene.render.threads = int(threads)
    if scene.world is None:
        scene.world = bpy.data.worlds.new("World")
    scene.world.light_settings.distance = float(radius)

    obj = displaced_relief("bumpkit_ao", height, height_scale, texel_size, margin)

    # z check on the evaluated mesh (texel-centre vertices inside the tile).
    deps = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(deps).to_mesh()
    co = np.empty(len(ev.vertices) * 3, np.float32)
    ev.vertices.foreach_get("co", co)
    obj.evaluated_get(deps).to_mesh_clear()
    m = n + 2 * margin
    z = co.reshape(m, m, 3)[margin:margin + n, margin:margin + n, 2]
    z_error = float(np.abs(z - height_scale * height).max())

    target = bpy.data.images.new("bumpkit_ao_bake", n, n, float_buffer=True)
    images.set_non_color(target)
    mat = bpy.data.materials.new("bumpkit_ao_bake")
    mat.use_nodes = True
    node = mat.node_tree.nodes.new("ShaderNodeTexImage")
    node.image = target
    mat.node_tree.nodes.active = node
    obj.data.materials.append(mat)

    for o in list(bpy.context.view_layer.objects):
        o.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    t0 = time.perf_counter()
    bpy.ops.object.bake(type="AO", margin=2, use_clear=True, use_selected_to_active=False)
    seconds = time.perf_counter() - t0
    rgba = images.image_to_array(target)
    return rgba[:, :, 0].copy(), seconds, z_error
