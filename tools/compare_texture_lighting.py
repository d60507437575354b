# SPDX-License-Identifier: GPL-3.0-or-later
"""Texture-space lighting, the lecture's M_vt (rows) against the exact inverse, in numbers and pictures.

    .venv/bin/python tools/compare_texture_lighting.py [-o docs/images/texture_lighting.png]
        [--size 192] [--overwrite]

Numbers (numpy, :func:`addon.core.lighting.rows_error`): the largest and the
mean |n.l error| of the rows form against the exact lighting for frames with
|S| = 1 ... 3 (T unit and orthogonal) and with T sheared 0 ... 45 deg toward S
(both unit), over texture-space normals tilted up to 45 deg and lights up to
80 deg from N. Printed as a Markdown table.

Pictures (the node group ``BumpKit Texture-Space Lighting v1`` rendered in
Cycles, emission, top view, sun from the upper left): a bumpy map on an
orthonormal, a stretched (|S| = 2) and a sheared (20 deg) UV layout; columns:
the lecture's rows, the exact inverse, and |rows - exact| x 2. The largest
and mean rendered |diffuse difference| per layout are printed as well.
Exit status 0 on success, 1 on a failure, 2 for a usage error.
"""

import argparse
import math
import os
import sys

from paths import ROOT  # noqa: E402 - sets sys.path for addon and Blender's bundled modules

import numpy as np  # noqa: E402

LIGHT = (-0.7, 0.5, 0.5)
SHININESS = 24.0
H = 0.12  # object units of the bumps (per UV unit of slope: k = H * width)
LAYOUTS = (
    ("orthonormal", np.eye(2)),
    ("stretched |S| = 2", np.diag([0.5, 1.0])),
    ("sheared 20 deg", np.linalg.inv([[1.0, math.sin(math.radians(20))], [0.0, math.cos(math.radians(20))]])),
)


def table():
    """Markdown rows of the rows-form error for stretched and sheared frames."""
    from addon.core import lighting

    lines = ["| frame | max abs n.l error | mean abs n.l error |", "|---|---:|---:|"]
    for s in (1.0, 1.25, 1.5, 2.0, 3.0):
        mx, mean = lighting.rows_error((s, 0, 0), (0, 1, 0))
        lines.append(f"| stretched, abs S = {s:g} | {mx:.3f} | {mean:.3f} |")
    for deg in (10, 20, 30, 45):
        a = math.radians(deg)
        mx, mean = lighting.rows_error((1, 0, 0), (math.sin(a), math.cos(a), 0))
        lines.append(f"| sheared {deg} deg | {mx:.3f} | {mean:.3f} |")
    mx, mean = lighting.rows_error((2, 0, 0), (0, 2, 0))
    lines.append(f"| uniform, abs S = abs T = 2 | {mx:.3f} | {mean:.3f} |")
    return lines


def bumps(n=128, seed=11):
    """A tiling height (n, n) in [0, 1]: smooth random bumps (sum of periodic Gaussians)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:n, 0:n] / n
    h = np.zeros((n, n))
    for cx, cy, r in zip(rng.uniform(0, 1, 14), rng.uniform(0, 1, 14), rng.uniform(0.05, 0.12, 14)):
        dx = (xx - cx + 0.5) % 1.0 - 0.5
        dy = (yy - cy + 0.5) % 1.0 - 0.5
        h += np.exp(-(dx * dx + dy * dy) / (2 * r * r))
    return ((h - h.min()) / (h.max() - h.min())).astype(np.float32)


def _scene(size):
    import bpy

    from addon.blender.scene import add_camera

    scene = bpy.context.scene
    add_camera(scene, "cam", (0.0, 0.0, 5.0), (0.0, 0.0, 0.0), ortho_scale=2.0)
    r = scene.render
    r.resolution_x = r.resolution_y = size
    r.resolution_percentage = 100
    r.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 4
    scene.cycles.use_denoising = False
    scene.view_settings.view_transform = "Standard"
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_depth = "32"
    return scene


def _plane(A):
    import bpy

    from addon.blender import mesh as mesh_glue

    pos = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]])
    cv = np.arange(4)
    uv = (pos[:, :2] + 1.0) @ np.asarray(A).T
    me = mesh_glue.new_mesh("plane", pos, cv, np.array([4]), uvs=uv, smooth=True)
    obj = bpy.data.objects.new("plane", me)
    bpy.context.scene.collection.objects.link(obj)
    mesh_glue.store_tangents(me, "LENGYEL", "TEXTURE")
    return obj


def _material(normal_image, exact):
    import bpy

    from addon.blender.nodes.texture_lighting import ensure_texture_lighting_group

    mat = bpy.data.materials.new("lit")
    tree = mat.node_tree
    tree.nodes.clear()
    tex = tree.nodes.new("ShaderNodeTexImage")
    tex.image = normal_image
    tex.interpolation = "Linear"
    grp = tree.nodes.new("ShaderNodeGroup")
    grp.node_tree = ensure_texture_lighting_group()
    tree.links.new(tex.outputs["Color"], grp.inputs["Color"])
    grp.inputs["Light Direction"].default_value = LIGHT
    grp.inputs["Shininess"].default_value = SHININESS
    grp.inputs["Exact"].default_value = 1.0 if exact else 0.0
    comb = tree.nodes.new("ShaderNodeCombineXYZ")
    tree.links.new(grp.outputs["Diffuse"], comb.inputs[0])
    tree.links.new(grp.outputs["Specular"], comb.inputs[1])
    emit = tree.nodes.new("ShaderNodeEmission")
    tree.links.new(comb.outputs[0], emit.inputs["Color"])
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(emit.outputs[0], out.inputs["Surface"])
    return mat


def _render(path):
    import bpy

    from addon.io import imageio

    bpy.context.scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
    return imageio.read_image(path).pixels.astype(np.float64)


def pictures(out, size, overwrite, work):
    """Render the panels; returns Markdown rows of the rendered differences."""
    import bpy

    from addon.blender import images
    from addon.io import bake as io_bake
    from addon.io import imageio

    bpy.ops.wm.read_factory_settings(use_empty=True)
    _scene(size)
    h = bumps()
    normals = io_bake.bake_arrays(h, strength=H * h.shape[1], bits=32)
    rgba = np.concatenate([(normals + 1) / 2, np.ones(h.shape + (1,), np.float32)], axis=2)
    normal_image = images.array_to_image("bumps_normal", rgba, float_buffer=True)
    rows_md = ["| layout | max abs diffuse difference | mean abs diffuse difference |", "|---|---:|---:|"]
    panels = []
    for name, A in LAYOUTS:
        obj = _plane(A)
        shots = []
        for exact in (False, True):
            obj.data.materials.clear()
            obj.data.materials.append(_material(normal_image, exact))
            shots.append(_render(os.path.join(work, f"{len(panels)}_{int(exact)}.exr")))
        bpy.data.objects.remove(obj)
        diff = np.abs(shots[0][..., 0] - shots[1][..., 0])
        rows_md.append(f"| {name} | {diff.max():.3f} | {diff.mean():.3f} |")
        shade = [np.clip(0.8 * s[..., 0] + 0.4 * s[..., 1], 0, 1) for s in shots]
        panels.append(np.concatenate([shade[0], shade[1], np.clip(2 * diff, 0, 1)], axis=1))
    sep = np.ones((4, panels[0].shape[1]))
    grid = np.concatenate([np.concatenate([p, sep]) for p in panels])[:-4]
    rgb = np.repeat(grid[..., None], 3, axis=2) ** (1 / 2.2)
    imageio.write_image(out, np.round(rgb * 255).astype(np.uint8), bits=8, overwrite=overwrite)
    return rows_md


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("-o", "--output", default=os.path.join(ROOT, "docs", "images", "texture_lighting.png"))
    parser.add_argument("--size", type=int, default=192)
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args(argv)
    if args.size < 16:
        parser.error("--size must be at least 16")
    import tempfile

    import addon
    from addon.core.errors import BumpKitError

    print("\n".join(table()))
    addon.register()
    try:
        with tempfile.TemporaryDirectory() as work:
            print("\n".join(pictures(args.output, args.size, args.overwrite, work)))
    except BumpKitError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    finally:
        addon.unregister()
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
