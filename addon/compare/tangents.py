# SPDX-License-Identifier: GPL-3.0-or-later
"""Tangent methods compared where they differ: ``compare HEIGHT --tangents METHODS``.

One height map, baked into a normal map with the physical strength
k = H / texel_size of each mesh (:func:`addon.blender.materials.texel_size`),
shades three meshes where frames differ:

``sphere``    a UV sphere (48 x 24): UV density shrinks toward the poles, a seam
``sheared``   a 2 x 2 plane whose UVs are sheared (t runs along (-0.7, 2) per unit):
              S and T are not orthogonal, which no orthonormal frame can hold
``mirrored``  a 2 x 2 plane whose right half mirrors the left half's UVs (u = 1 - |x|):
              handedness flips at a seam whose UVs are continuous

Each method's frames (``mesh.store_tangents(method, space)``) decode the map
through BumpKit's Normal Map group of that space with the map's Baked Size;
MIKKTSPACE in tangent space goes through Blender's own Normal Map node, as a
Blender user would shade it. The ground truth is Blender's Displace modifier
with strength H on a copy subdivided to at least one quad per texel
(:func:`addon.blender.materials.add_displace_copy`), smooth shaded. Every
surface renders its world-space shading normal as emission (Cycles, one
sample at pixel centres, 32-bit float), from straight above for the planes
and from 40 degrees above the equator for the sphere (orthographic), and the
score is the angle between the two normals per pixel (median, 95th
percentile, largest; 2 pixels of each outline left out). A row "mesh normal"
(no map at all) gives the error of ignoring the relief, so a method is good
where it is far below that row.

Outputs in ``out_dir``: ``tangents.json`` (``{"heightmap", "height_scale",
"resolution", "results": [{"mesh", "method", "space", "decoder",
"median_deg", "p95_deg", "max_deg", "pixels"}]}``), ``tangents.md`` (the
table) and ``tangents_{mesh}_{method}_{space}.png`` (the rendered normals,
(n + 1) / 2). Nothing is replaced without ``overwrite``; the scene and every
datablock made for it are removed afterwards.
"""

import json
import math
import os
from dataclasses import dataclass

import bmesh
import bpy
import numpy as np
from mathutils import Matrix

from ..blender import compat
from ..blender import images as bk_images
from ..blender import materials
from ..blender import mesh as mesh_glue
from ..blender.nodes import normal_map
from ..core.errors import BumpKitError, ImageReadError, OutputExistsError, check_choices
from ..io import atomic, imageio
from .render import exact_cycles, standard_film
from . import scene as _scene

METHODS = mesh_glue.METHODS
MESHES = ("sphere", "sheared", "mirrored")
SPACES = ("TANGENT", "TEXTURE")
OUTPUTS = ("tangents.json", "tangents.md")
#: The sheared plane's UV shear (t-direction's x component per unit of t).
SHEAR = 0.35
EDGE_PX = 2


@dataclass
class TangentOptions:
    """One tangent comparison (the command line's ``--tangents`` run)."""

    height_path: str
    out_dir: str
    methods: tuple = METHODS
    meshes: tuple = MESHES
    height_scale: float = 0.05
    resolution: int = 96
    overwrite: bool = False
    progress: object = None

    def check(self):
        if not self.methods:
            raise BumpKitError("--tangents: no method given")
        check_choices(self.methods, METHODS, "tangent method")
        check_choices(self.meshes, MESHES, "mesh")
        if not (math.isfinite(self.height_scale) and self.height_scale > 0.0):
            raise BumpKitError(f"height scale {self.height_scale} must be a finite number > 0")
        if not 16 <= self.resolution <= 2048:
            raise BumpKitError(f"resolution {self.resolution} px is outside 16 to 2048")
        return self


def rows(options):
    """(method, space, decoder) of every render, in table order; decoder 'bumpkit' or 'blender'."""
    out = [("NONE", "-", "mesh normal")]
    for method in options.methods:
        for space in SPACES:
            blender = method == "MIKKTSPACE" and space == "TANGENT"
            out.append((method, space, "blender" if blender else "bumpkit"))
    return out


def render_name(mesh, method, space):
    return f"tangents_{mesh}_{method.lower()}_{'none' if space == '-' else space.lower()}.png"


def output_names(options):
    return [render_name(k, m, s) for k in options.meshes for m, s, _d in rows(options)] + list(OUTPUTS)


# ---------------------------------------------------------------------------
# meshes
# ---------------------------------------------------------------------------
def _grid(name, n, uv_of):
    """A 2 x 2 plane of n x n quads whose corner UVs are ``uv_of(x, y)`` (arrays)."""
    xs = np.linspace(-1.0, 1.0, n + 1)
    X, Y = np.meshgrid(xs, xs)
    pos = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    i = np.arange(n)[None, :] + (n + 1) * np.arange(n)[:, None]
    quads = np.stack([i, i + 1, i + n + 2, i + n + 1], axis=-1).reshape(-1)
    uv = np.stack(uv_of(pos[quads, 0], pos[quads, 1]), axis=-1)
    return mesh_glue.new_mesh(name, pos, quads, np.full(n * n, 4), uvs=uv, smooth=True)


def make_mesh(kind, name):
    """The mesh of ``kind`` (see the module docstring), smooth shaded, with a UV map."""
    if kind == "sheared":
        return _grid(name, 8, lambda x, y: ((x + 1) / 2 + SHEAR * (y + 1) / 2, (y + 1) / 2))
    if kind == "mirrored":
        return _grid(name, 8, lambda x, y: (1.0 - np.abs(x), (y + 1) / 2))
    if kind == "sphere":
        bm = bmesh.new()
        bm.loops.layers.uv.new("UVMap")
        try:
            bmesh.ops.create_uvsphere(bm, u_segments=48, v_segments=24, radius=1.0, calc_uvs=True)
            me = bpy.data.meshes.new(name)
            bm.to_mesh(me)
        finally:
            bm.free()
        me.shade_smooth()
        return me
    raise BumpKitError(f"unknown mesh {kind!r}")


def _camera(scene, kind):
    data = bpy.data.cameras.new(f"BumpKit Tangents Camera {kind}")
    data.type = "ORTHO"
    data.ortho_scale = 2.3 if kind == "sphere" else 2.0
    cam = bpy.data.objects.new(data.name, data)
    if kind == "sphere":
        cam.matrix_world = _scene.camera_matrix((0, 0, 0), (0, 0, 1), (0, -1, 0), 40.0, 5.0)
    else:
        cam.matrix_world = Matrix.Translation((0.0, 0.0, 5.0))
    scene.collection.objects.link(cam)
    scene.camera = cam


# ---------------------------------------------------------------------------
# materials: every surface emits its world-space shading normal as (n + 1) / 2
# ---------------------------------------------------------------------------
def _emit_normal(name, normal_of):
    mat = compat.new_material(name)
    tree = mat.node_tree
    tree.nodes.clear()
    enc = tree.nodes.new("ShaderNodeVectorMath")
    enc.operation = "MULTIPLY_ADD"
    enc.inputs[1].default_value = (0.5, 0.5, 0.5)
    enc.inputs[2].default_value = (0.5, 0.5, 0.5)
    tree.links.new(normal_of(tree), enc.inputs[0])
    emit = tree.nodes.new("ShaderNodeEmission")
    tree.links.new(enc.outputs["Vector"], emit.inputs["Color"])
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    return mat


def _geometry_normal(tree):
    return tree.nodes.new("ShaderNodeNewGeometry").outputs["Normal"]


def _mapped_normal(nimg, uv_map, space, decoder, size):
    def build(tree):
        uv = tree.nodes.new("ShaderNodeUVMap")
        uv.uv_map = uv_map
        tex = tree.nodes.new("ShaderNodeTexImage")
        tex.image = nimg
        tex.interpolation = "Linear"
        tree.links.new(uv.outputs["UV"], tex.inputs["Vector"])
        if decoder == "blender":
            node = tree.nodes.new("ShaderNodeNormalMap")
            node.space = "TANGENT"
            node.uv_map = uv_map
        else:
            node = tree.nodes.new("ShaderNodeGroup")
            node.node_tree = normal_map.ensure_normal_map_group(space)
            node.inputs["Baked Size"].default_value = size
        tree.links.new(tex.outputs["Color"], node.inputs["Color"])
        return node.outputs["Normal"]
    return build


def _assign(obj, mat):
    obj.data.materials.clear()
    obj.data.materials.append(mat)


# ---------------------------------------------------------------------------
# renders and scores
# ---------------------------------------------------------------------------
def _configure(scene, resolution):
    standard_film(scene, resolution, resolution)
    exact_cycles(scene)
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"


def _render(scene, show, objects, path):
    for obj in objects:
        obj.hide_render = obj is not show
    scene.render.filepath = path
    result = bpy.ops.render.render(write_still=True, scene=scene.name)
    if "FINISHED" not in result or not os.path.isfile(path):
        raise BumpKitError(f"tangent comparison: the render to {path} failed")
    return imageio.read_image(path).pixels.astype(np.float64)


def _inside(a, b):
    """Pixels covered in both renders, ``EDGE_PX`` pixels away from either outline."""
    cover = (a[..., 3] > 0.999) & (b[..., 3] > 0.999)
    keep = cover.copy()
    for axis in (0, 1):
        for shift in range(1, EDGE_PX + 1):
            for sign in (1, -1):
                keep &= np.roll(cover, sign * shift, axis=axis)
    return keep


def angle_errors(got, truth):
    """Degrees between two normal renders ((n + 1) / 2 in RGB) where both cover the pixel."""
    mask = _inside(got, truth)
    a = got[mask][:, :3] * 2.0 - 1.0
    b = truth[mask][:, :3] * 2.0 - 1.0
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0)))


def _row(kind, method, space, decoder, err):
    if err.size == 0:
        raise BumpKitError(f"tangent comparison: no pixel of the {kind} mesh is covered ({method}, {space})")
    return {"mesh": kind, "method": method, "space": space, "decoder": decoder,
            "median_deg": float(np.median(err)), "p95_deg": float(np.percentile(err, 95)),
            "max_deg": float(np.max(err)), "pixels": int(err.size)}


def _say(options, message):
    if options.progress is not None:
        options.progress(message)


def _compare_mesh(scene, kind, height, options, folder):
    """Render the truth and every row on the mesh of ``kind``; returns the result rows."""
    me = make_mesh(kind, f"BumpKit Tangents {kind}")
    obj = bpy.data.objects.new(me.name, me)
    scene.collection.objects.link(obj)
    _camera(scene, kind)
    truth_obj = materials.add_displace_copy(obj, height, height_scale=options.height_scale, midlevel=0.5)
    for coll in list(truth_obj.users_collection):
        coll.objects.unlink(truth_obj)
    scene.collection.objects.link(truth_obj)
    truth_obj.data.shade_smooth()
    _assign(truth_obj, _emit_normal("BumpKit Tangents truth", _geometry_normal))
    objects = (obj, truth_obj)
    truth = _render(scene, truth_obj, objects, os.path.join(folder, f"{kind}_truth.exr"))
    uv_map = mesh_glue.uv_map_name(me)
    texel = materials.texel_size(me, height, uv_map)
    nimg = materials.baked_normal_image(height, options.height_scale / texel)
    materials.full_precision(nimg)
    size = (texel * height.size[0], texel * height.size[1], 0.0)
    out = []
    for method, space, decoder in rows(options):
        _say(options, f"tangents: {kind} {method} {space}")
        if method == "NONE":
            mat = _emit_normal("BumpKit Tangents none", _geometry_normal)
        else:
            mesh_glue.store_tangents(me, method, space)
            mat = _emit_normal(f"BumpKit Tangents {method} {space}", _mapped_normal(nimg, uv_map, space, decoder,
                                                                                     size))
        _assign(obj, mat)
        exr = os.path.join(folder, f"{kind}_{method}_{space}.exr")
        got = _render(scene, obj, objects, exr)
        out.append(_row(kind, method, space, decoder, angle_errors(got, truth)))
        out[-1]["png"] = render_name(kind, method, space)
        out[-1]["_pixels"] = got
    return out


# ---------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------
def table(results):
    """The Markdown table of the results (degrees from the Displace modifier's normals)."""
    lines = ["| mesh | method | space | decoder | median deg | p95 deg | max deg |",
             "|---|---|---|---|---:|---:|---:|"]
    for r in results:
        lines.append(f"| {r['mesh']} | {r['method']} | {r['space']} | {r['decoder']} | {r['median_deg']:.2f} | "
                     f"{r['p95_deg']:.2f} | {r['max_deg']:.2f} |")
    return "\n".join(lines) + "\n"


def check_outputs(options):
    if options.overwrite:
        return
    existing = [n for n in output_names(options) if os.path.exists(os.path.join(options.out_dir, n))]
    if existing:
        raise OutputExistsError(f"{os.path.join(options.out_dir, existing[0])}: exists; refusing to overwrite "
                                "(ask with --overwrite)")


def run_tangent_comparison(options):
    """Render and score every (mesh, method, space); write the outputs; returns the result rows."""
    options.check()
    check_outputs(options)
    before = _scene.snapshot()
    scene = bpy.data.scenes.new("BumpKit Tangents")
    results = []
    try:
        height = bk_images.load_image(options.height_path, non_color=True, check_existing=False)
        if tuple(height.size) == (0, 0):
            raise ImageReadError(f"{options.height_path}: Blender cannot read its pixels")
        _configure(scene, options.resolution)
        folder = atomic.private_temp_folder("tangents")
        for kind in options.meshes:
            for obj in list(scene.collection.objects):
                scene.collection.objects.unlink(obj)
            results += _compare_mesh(scene, kind, height, options, folder)
    finally:
        _scene.remove_created(before)
    os.makedirs(options.out_dir, exist_ok=True)
    for r in results:
        rgba = np.clip(r.pop("_pixels"), 0.0, 1.0).astype(np.float32)
        imageio.write_image(os.path.join(options.out_dir, r["png"]), rgba, bits=8, overwrite=options.overwrite)
    doc = {"heightmap": os.path.abspath(options.height_path), "height_scale": options.height_scale,
           "resolution": options.resolution, "results": results}
    atomic.write_text(os.path.join(options.out_dir, "tangents.json"), json.dumps(doc, indent=2) + "\n",
                      overwrite=options.overwrite)
    atomic.write_text(os.path.join(options.out_dir, "tangents.md"), table(results), overwrite=options.overwrite)
    return results
