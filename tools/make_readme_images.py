# SPDX-License-Identifier: GPL-3.0-or-later
"""Render the README's before/after picture: one brick material, four techniques, same camera.

    .venv/bin/python tools/make_readme_images.py [-o docs/images/before_after.png]
        [--height samples/bricks.png] [--height-scale 0.06] [--width 320] [--samples 16] [--overwrite]

Panels (left to right): FLAT, NORMAL_MAP, POM (with hard self-shadowing) and Blender's Displace
modifier (the ground truth), each built with ``addon.blender.materials.build_material`` /
``add_displace_copy`` from the same height and the same H and m, rendered with Cycles on the CPU
from one camera and one sun, then labelled with Blender's own font (blf, as the comparison sheets
are). Deterministic: fixed seed, no adaptive sampling, no denoiser, the base colour computed
from the height with a seeded random tint per brick. Exit status 0 on success, 1 on a failure,
2 for a usage error.
"""

import argparse
import math
import os
import sys
import time

from paths import ROOT  # noqa: E402 - sets sys.path for addon and Blender's bundled modules

import numpy as np  # noqa: E402

PANELS = (("FLAT", "Flat (before)"), ("NORMAL_MAP", "Normal map"), ("POM", "POM + self-shadowing"),
          ("DISPLACE_MODIFIER", "Displace modifier"))
#: Toward-light direction (world space): a low sun from the left front, so grooves cast shadows.
SUN_TOWARD = (-0.62, -0.42, 0.66)
PLANE_SIZE = 4.0
UV_SCALE = 2.0  # 4 x 4 units at 2 tiles: the bricks keep the sample's size on a 2 x 2 plane


def brick_colors(height, seed=7):
    """Base colour (H, W, 3) in [0, 1], display values, from a height (H, W) in file row order.

    Mortar (low) is a light grey, brick tops a red-brown with one seeded random tint per brick
    (connected region above mid height) and a fine seeded grain, so the picture reads as bricks
    and every technique's UV shift is visible on the tints.
    """
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    top = height > 0.5
    # Tiling: bricks cut by the tile border are one brick; label on a wrapped 3x copy is overkill,
    # a per-label tint that differs across the seam is invisible at README size.
    labels, n = ndimage.label(top)
    tints = rng.uniform(0.78, 1.12, size=(n + 1, 1)) * np.array([[1.0, 0.93, 0.9]])
    hue_shift = rng.uniform(-0.05, 0.05, size=(n + 1, 1)) * np.array([[1.0, -0.4, -0.8]])
    brick = np.array([0.55, 0.24, 0.16])[None, :] * tints + hue_shift
    mortar = np.array([0.62, 0.60, 0.56])
    t = np.clip((height - 0.35) / 0.3, 0.0, 1.0)[..., None]
    t = t * t * (3 - 2 * t)
    per_texel = brick[labels]
    grain = rng.normal(0.0, 0.035, size=height.shape)[..., None]
    color = mortar * (1 - t) + per_texel * t + grain * (0.5 + 0.5 * t)
    return np.clip(color, 0.0, 1.0)


def _plane(bpy, name):
    mesh = bpy.data.meshes.new(name)
    s = PLANE_SIZE / 2.0
    mesh.from_pydata([(-s, -s, 0), (s, -s, 0), (s, s, 0), (-s, s, 0)], [], [(0, 1, 2, 3)])
    uv = mesh.uv_layers.new(name="UVMap")
    uv.data.foreach_set("uv", [0, 0, UV_SCALE, 0, UV_SCALE, UV_SCALE, 0, UV_SCALE])
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _camera(bpy, scene, width, height):
    from mathutils import Vector

    data = bpy.data.cameras.new("README Camera")
    data.lens = 50.0
    data.sensor_width = 36.0
    cam = bpy.data.objects.new("README Camera", data)
    # 38 degrees above the surface, close enough that the plane fills the frame: no outline in
    # view, the picture is about the relief inside the surface.
    elev = math.radians(38.0)
    dist = 1.5
    target = Vector((0.0, 0.15, 0.0))
    cam.location = target + dist * Vector((0.0, -math.cos(elev), math.sin(elev)))
    cam.rotation_euler = (target - cam.location).to_track_quat("-Z", "Y").to_euler()
    scene.collection.objects.link(cam)
    scene.camera = cam
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = width, height, 100


def _scene_settings(bpy, scene, samples):
    from mathutils import Vector

    from addon.blender.scene import add_sun

    r = scene.render
    r.engine = "CYCLES"
    r.film_transparent = False
    r.image_settings.file_format = "PNG"
    r.image_settings.color_mode = "RGB"
    c = scene.cycles
    c.device = "CPU"
    c.samples = samples
    c.seed = 0
    c.use_animated_seed = False
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.max_bounces = 4
    scene.view_settings.view_transform = "Standard"
    sun = add_sun(scene, "README Sun", 3.5, Vector(SUN_TOWARD).normalized().to_track_quat("Z", "Y").to_euler())
    sun.data.angle = math.radians(1.0)
    world = bpy.data.worlds.new("README World")
    if world.node_tree is None:
        world.use_nodes = True
    bg = next((n for n in world.node_tree.nodes if n.bl_idname == "ShaderNodeBackground"), None)
    if bg is not None:
        bg.inputs["Color"].default_value = (0.42, 0.47, 0.55, 1.0)
        bg.inputs["Strength"].default_value = 0.6
    scene.world = world


def _label_strip(text, width, height=26, size=17):
    """Panel caption, float (height, width, 3), white text on dark grey."""
    from addon.compare import labels

    strip = np.full((height, width, 3), 0.1)
    t = labels.text_image(text, height=height, size=size)
    t = t[:, :width]
    x0 = max(0, (width - t.shape[1]) // 2)
    alpha = t[:, :, None]
    strip[:, x0:x0 + t.shape[1]] = strip[:, x0:x0 + t.shape[1]] * (1 - alpha) + alpha
    return strip


def build(out, height_path, height_scale=0.06, width=320, samples=16, overwrite=False, log=print):
    """Render the four panels and write the labelled strip to ``out``; returns the seconds per panel."""
    import bpy

    import addon
    from addon.io import imageio
    from addon.blender import images, materials
    from addon.spec import March, MaterialSpec, Shadow

    out = os.path.abspath(out)
    imageio.check_writable(out, overwrite=overwrite)
    panel_h = width * 3 // 4
    bpy.ops.wm.read_factory_settings(use_empty=True)
    already = bool(getattr(addon, "_loaded", None))
    addon.register()
    tmpdir = os.path.join(os.path.dirname(out), ".readme_tmp")
    os.makedirs(tmpdir, exist_ok=True)
    seconds = {}
    try:
        scene = bpy.context.scene
        height = images.load_image(height_path, non_color=True, check_existing=False)
        h = imageio.read_height(height_path)
        color = images.array_to_image("README Brick Colour", brick_colors(h), non_color=False)
        _scene_settings(bpy, scene, samples)
        _camera(bpy, scene, width, panel_h)
        objects = {}
        for tech, _ in PANELS:
            obj = _plane(bpy, "README " + tech)
            if tech == "DISPLACE_MODIFIER":
                # 512 quads across 2 tiles of a 512 px map: half a quad per texel, ample at this size.
                gt = materials.add_displace_copy(obj, height, height_scale=height_scale, midlevel=1.0,
                                                 subdivisions=9)
                materials.build_material(gt, MaterialSpec("FLAT", height, height_scale=height_scale, color_image=color))
                obj.hide_render = True
                objects[tech] = gt
                continue
            spec = MaterialSpec(tech, height, height_scale=height_scale, midlevel=1.0, color_image=color)
            if tech == "POM":
                spec = spec.with_(shadow=Shadow("HARD", direction=SUN_TOWARD), march=March(steps=48, min_steps=16))
            materials.build_material(obj, spec)
            objects[tech] = obj
        tiles = []
        for tech, caption in PANELS:
            for name, o in objects.items():
                o.hide_render = name != tech
            path = os.path.join(tmpdir, tech.lower() + ".png")
            scene.render.filepath = path
            t0 = time.perf_counter()
            bpy.ops.render.render(write_still=True)
            seconds[tech] = time.perf_counter() - t0
            log(f"rendered {tech} in {seconds[tech]:.1f} s")
            px = imageio.read_image(path).pixels[:, :, :3].astype(np.float64) / 255.0
            tiles.append(np.concatenate([px, _label_strip(caption, width)], axis=0))
            os.unlink(path)
        gap = np.full((tiles[0].shape[0], 4, 3), 0.1)
        row = [tiles[0]]
        for t in tiles[1:]:
            row += [gap, t]
        sheet = np.concatenate(row, axis=1)
        imageio.write_image(out, np.round(sheet * 255).astype(np.uint8), bits=8, overwrite=overwrite)
        return seconds
    finally:
        if os.path.isdir(tmpdir) and not os.listdir(tmpdir):
            os.rmdir(tmpdir)
        if not already:
            addon.unregister()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default=os.path.join(ROOT, "docs", "images", "before_after.png"))
    parser.add_argument("--height", default=os.path.join(ROOT, "samples", "bricks.png"))
    parser.add_argument("--height-scale", type=float, default=0.06)
    parser.add_argument("--width", type=int, default=320, help="panel width in pixels (height 3/4 of it)")
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--overwrite", action="store_true")
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    if args.width < 32 or args.samples < 1 or not args.height_scale > 0:
        print("error: --width must be at least 32, --samples at least 1, --height-scale positive",
              file=sys.stderr)
        return 2
    try:
        build(args.output, args.height, args.height_scale, args.width, args.samples, args.overwrite)
    except Exception as exc:  # noqa: BLE001 - a tool: report and fail
        print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {os.path.abspath(args.output)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
