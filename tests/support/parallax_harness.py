# SPDX-License-Identifier: GPL-3.0-or-later
"""Render-versus-reference harness for the parallax family (node groups and OSL).

Used by tests/test_osl.py and by the node-group tests. The workflow::

    scene = build_plane_scene(elevation_deg=45)             # plane, camera, attributes
    image, path = height_image(height_array, tmp_path)      # float EXR, Non-Color
    mat = ...  a material on scene.plane whose node gives the shifted UV ...
    rendered = render_emission(scene, mat, uv_socket, "CYCLES")   # (h, w, 4) file order
    ref = reference(scene, "POM", height_array, H, m, steps=..)   # same camera rays
    stats = compare_uv(rendered, ref)                       # errors on valid pixels

Curved meshes (sphere, cylinder), where the frame changes per pixel::

    scene = build_mesh_scene("SPHERE")                      # texture-space tangent attributes
    frame = rendered_frame(scene, tmp_path)                 # UV, S, T, N, E per pixel (Cycles: exact)
    ref = reference_from_frame(frame, "POM", height_array, H, m, steps=..)

Definitions
-----------
* The plane (object ``BumpKitPlane``) spans ``size = (sx, sy)`` object units
  centred on its origin in the XY plane, normal +Z, with UVs
  ``s = (x/sx + 1/2) * uv_repeat[0]``, ``t = (y/sy + 1/2) * uv_repeat[1]``: so
  ``S = (sx/us, 0, 0)``, ``T = (0, sy/ut, 0)`` (object space). The corner
  attributes ``bumpkit_tangent = S`` and ``bumpkit_bitangent = T`` are stored
  (texture-space mode of the shared contract), so shaders can be tested
  without the tangent baker. The object may be moved / rotated / scaled via
  ``obj_matrix``; the reference works in object space throughout.
* The camera looks at the plane's centre from ``elevation_deg`` above the
  plane and ``azimuth_deg`` around +Z (0 = from -Y), at ``distance``;
  ``angle`` is the field of view of the larger image side (sensor fit AUTO).
* Renders: emission only, black world, transparent film (alpha = coverage),
  view transform Standard, 32-bit float EXR, read back in file row order.
  Cycles: 1 sample, CPU, box filter 0.01 px, no denoising, no adaptive
  sampling, no bounces (lands within ~0.05 px of pixel centres). Eevee: 1 TAA
  sample (lands on pixel centres).
* Reference: the camera rays through pixel centres
  (:func:`addon.core.raymarch.camera_rays_to_plane`) marched with
  :func:`addon.core.raymarch.march` on the same height array.
* Eevee caveats (measured with bpy 5.0.1, checked in tests/test_osl.py):
  Eevee clamps negative emission to 0 and stores half floats (use
  ``render_emission(..., offset=1.0)`` where values may be negative), and an
  Image Texture node with *Linear* interpolation samples with mipmaps in
  Eevee (whatever the anisotropic filter preference), so at oblique views or
  at parallax-shifted UVs it is not the bilinear reference (height errors of
  0.03 to 0.3 on a 32 px map at 20 degrees); *Closest* samples the finest
  level exactly in both engines. Four Closest reads at the texel centres
  around ``(s*W - 0.5, t*H - 0.5)`` with the bilinear weights done in Math
  nodes reproduce the reference in Eevee (measured max 6e-4, the film's half
  float, against 0.07 to 0.36 with Linear on a 4x tiled 32 px map at 20
  degrees). Cycles' Linear is the bilinear reference.
* Excluded pixels (:func:`discontinuity_mask`): pixels whose ray misses the
  plane or whose 8 neighbours do not all hit it, and pixels on depth
  discontinuities, where the reference hit UV jumps between neighbours by
  more than ``factor`` times the jump of the unshifted UV (there a 0.05 px
  sampling offset changes the answer completely).
"""

import math
from dataclasses import dataclass
import os

import bpy
import numpy as np
from mathutils import Matrix, Vector

from addon.core import raymarch
from addon.io.imageio import read_image, write_image
from addon.blender.images import load_image
from addon.compare import render as compare_render

PLANE_NAME = "BumpKitPlane"

#: Eevee's engine id in this Blender ('BLENDER_EEVEE_NEXT' on 4.2-4.5, 'BLENDER_EEVEE' on 5.0).
eevee_engine = compare_render.eevee_engine_id


@dataclass(eq=False)
class PlaneScene:
    """What :func:`build_plane_scene` made; all the numbers the reference needs."""

    scene: object
    plane: object
    camera: object
    size: tuple
    uv_repeat: tuple
    resolution: tuple

    @property
    def S(self):
        return np.array([self.size[0] / self.uv_repeat[0], 0.0, 0.0])

    @property
    def T(self):
        return np.array([0.0, self.size[1] / self.uv_repeat[1], 0.0])

    @property
    def N(self):
        return np.array([0.0, 0.0, 1.0])

    def rays(self):
        """uv0 (h, w, 2), view_ts (h, w, 3), hit (h, w), cos_theta (h, w): see camera_rays_to_plane."""
        bpy.context.view_layer.update()
        origin = np.array([-0.5 * self.size[0], -0.5 * self.size[1], 0.0])
        uv0, view_ts, hit, cos_theta = raymarch.camera_rays_to_plane(
            np.array(self.camera.matrix_world), self.camera.data.angle, self.resolution,
            np.array(self.plane.matrix_world), origin, self.S, self.T, self.N)
        with np.errstate(invalid="ignore"):
            on = ((uv0[..., 0] >= 0) & (uv0[..., 0] <= self.uv_repeat[0])
                  & (uv0[..., 1] >= 0) & (uv0[..., 1] <= self.uv_repeat[1]))
        return uv0, view_ts, hit & on, cos_theta


def build_plane_scene(elevation_deg=45.0, azimuth_deg=20.0, resolution=(48, 48), size=(2.0, 2.0),
                      uv_repeat=(1.0, 1.0), distance=4.0, angle=None, obj_matrix=None):
    """A plane with UVs and tangent attributes and a camera; returns a :class:`PlaneScene`.

    Uses the current scene (call after factory settings, e.g. the clean_blender fixture).
    ``angle`` defaults to the one that frames the plane's diagonal.
    """
    scene = bpy.context.scene
    sx, sy = size
    us, ut = uv_repeat
    mesh = bpy.data.meshes.new(PLANE_NAME)
    verts = [(-sx / 2, -sy / 2, 0.0), (sx / 2, -sy / 2, 0.0), (sx / 2, sy / 2, 0.0), (-sx / 2, sy / 2, 0.0)]
    mesh.from_pydata(verts, [], [(0, 1, 2, 3)])
    uv = mesh.uv_layers.new(name="UVMap")
    uv.data.foreach_set("uv", np.array([0, 0, us, 0, us, ut, 0, ut], dtype=np.float32))
    S = (sx / us, 0.0, 0.0)
    T = (0.0, sy / ut, 0.0)
    for name, vec in (("bumpkit_tangent", S), ("bumpkit_bitangent", T)):
        attr = mesh.attributes.new(name, "FLOAT_VECTOR", "CORNER")
        attr.data.foreach_set("vector", np.tile(np.array(vec, dtype=np.float32), 4))
    mesh.update()
    plane = bpy.data.objects.new(PLANE_NAME, mesh)
    scene.collection.objects.link(plane)
    if obj_matrix is not None:
        plane.matrix_world = Matrix(np.asarray(obj_matrix).tolist())

    cam_data = bpy.data.cameras.new("BumpKitCamera")
    cam_data.sensor_fit = "AUTO"
    if angle is None:
        angle = 2.0 * math.atan(0.5 * math.hypot(sx, sy) * 0.85 / distance)
    cam_data.angle = angle
    cam_data.clip_start = 0.01
    cam = bpy.data.objects.new("BumpKitCamera", cam_data)
    scene.collection.objects.link(cam)
    el = math.radians(elevation_deg)
    az = math.radians(azimuth_deg)
    centre = Vector(plane.matrix_world.translation)
    offset = Vector((math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el))) * distance
    cam.location = centre + offset
    cam.rotation_euler = (-offset).to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam

    compare_render.standard_film(scene, *resolution)
    # A black world: emission is then the only light (5.0 worlds always have nodes).
    world = bpy.data.worlds.new("BumpKitWorld")
    world.color = (0.0, 0.0, 0.0)
    if world.node_tree is not None:
        for node in world.node_tree.nodes:
            if node.bl_idname == "ShaderNodeBackground":
                node.inputs["Strength"].default_value = 0.0
    scene.world = world
    bpy.context.view_layer.update()
    return PlaneScene(scene, plane, cam, tuple(size), tuple(uv_repeat), tuple(resolution))


def height_image(height, folder, name="height.exr"):
    """Write ``height`` (H, W) file order as a float EXR and load it Non-Color.

    Returns ``(image, path)``. A file-backed image serves both the Image
    Texture node and OSL's texture() (which reads files by path).
    """
    path = os.path.join(os.fspath(folder), name)
    write_image(path, np.asarray(height, dtype=np.float32), bits=32, overwrite=True)
    return load_image(path, non_color=True, check_existing=False), path


def assign_material(scene_info, material):
    """Make ``material`` the plane's only material."""
    mesh = scene_info.plane.data
    mesh.materials.clear()
    mesh.materials.append(material)


def render_emission(scene_info, material, socket, engine, path, shading_system=False, offset=0.0):
    """Render ``socket`` (any output socket of ``material``'s tree) as emission.

    An Emission node and an active Material Output are added to the material
    (the material is assigned to the plane). Returns float32 (h, w, 4) in file
    row order: RGB = the socket's value (a vector's x, y, z), A = coverage.

    Eevee clamps negative emission to 0 and keeps half floats (ulp 2^-11
    relative): pass ``offset`` (added to the value before the render and
    subtracted after) where values can go negative, e.g. shifted UVs at the
    plane's border; an offset of 1 costs precision (ulp 2^-10 in [1, 2)).
    Cycles keeps negatives and 32-bit floats.
    """
    scene = scene_info.scene
    tree = material.node_tree
    emit = tree.nodes.new("ShaderNodeEmission")
    emit.inputs["Strength"].default_value = 1.0
    if offset:
        add = tree.nodes.new("ShaderNodeVectorMath")
        add.operation = "ADD"
        add.inputs[1].default_value = (offset, offset, offset)
        tree.links.new(socket, add.inputs[0])
        socket = add.outputs["Vector"]
    # Other outputs are removed: which of several outputs is active is not
    # reliably settable from Python (a second output does not win in 5.0).
    for node in [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"]:
        tree.nodes.remove(node)
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    out.target = "ALL"
    tree.links.new(socket, emit.inputs["Color"])
    tree.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    assign_material(scene_info, material)
    configure_engine(scene, engine, shading_system=shading_system)
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = os.fspath(path)
    bpy.ops.render.render(write_still=True)
    pixels = read_image(os.fspath(path)).pixels.astype(np.float32)
    pixels[..., :3] -= np.float32(offset)
    return pixels


def configure_engine(scene, engine, shading_system=False):
    """Engine settings for exactness renders (see the module docstring)."""
    if engine == "CYCLES":
        compare_render.exact_cycles(scene)
        scene.cycles.shading_system = bool(shading_system)
    else:
        scene.render.engine = eevee_engine()
        scene.eevee.taa_render_samples = 1
        if hasattr(scene.render, "filter_size"):
            scene.render.filter_size = 0.01


@dataclass(eq=False)
class Reference:
    """Reference hits for every pixel: uv (h, w, 2), depth (h, w), mask (h, w), uv0, hit, valid."""

    uv: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    uv0: np.ndarray
    hit: np.ndarray
    valid: np.ndarray

    @property
    def excluded(self):
        """Pixels on the plane that the comparison leaves out (count them in reports)."""
        return int(np.count_nonzero(self.hit & ~self.valid))


def reference(scene_info, technique, height, height_scale, midlevel, steps=32, min_steps=8, refine_steps=6,
              wrap="repeat", factor=3.0):
    """March the camera rays of ``scene_info`` with the numpy reference."""
    uv0, view_ts, hit, cos_theta = scene_info.rays()

    def march(idx):
        return raymarch.march(
            technique, height, height_scale, midlevel, uv0.reshape(-1, 2)[idx], view_ts.reshape(-1, 3)[idx],
            steps=steps, min_steps=min_steps, refine_steps=refine_steps, cos_theta=cos_theta.ravel()[idx],
            wrap=wrap)

    return reference_from_hits(uv0, hit, march, factor)


def reference_from_hits(uv0, hit, march, factor=3.0):
    """A :class:`Reference` from ``march(idx)``, which returns ``(uv (n, 2), depth (n,), mask (n,))``
    for the pixels of the flat mask ``idx = hit.ravel()`` (called only when some pixel hits);
    uv and depth are NaN, mask 0 elsewhere. uv0 (h, w, 2), hit (h, w) bool."""
    h, w = hit.shape
    uv = np.full((h, w, 2), np.nan)
    depth = np.full((h, w), np.nan)
    mask = np.zeros((h, w))
    idx = hit.ravel()
    if idx.any():
        r_uv, r_depth, r_mask = march(idx)
        uv.reshape(-1, 2)[idx] = r_uv
        depth.reshape(-1)[idx] = r_depth
        mask.reshape(-1)[idx] = r_mask
    valid = ~discontinuity_mask(uv, uv0, hit, factor) & hit
    return Reference(uv, depth, mask, uv0, hit, valid)


def _neighbour_max(values, hit):
    """Largest |difference| to the 8 neighbours (values (h, w, c)); inf where a neighbour misses."""
    h, w = hit.shape
    pad_v = np.pad(values, ((1, 1), (1, 1), (0, 0)), constant_values=np.nan)
    pad_h = np.pad(hit, 1, constant_values=False)
    out = np.zeros((h, w))
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dx == 0 and dy == 0:
                continue
            nb = pad_v[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
            nh = pad_h[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
            d = np.max(np.abs(nb - values), axis=-1)
            d = np.where(nh & hit, d, np.inf)
            out = np.maximum(out, d)
    return out


def discontinuity_mask(uv, uv0, hit, factor=3.0):
    """True where a pixel must be excluded: plane border, or a jump of the hit UV.

    uv, uv0 (h, w, 2); hit (h, w) bool. A pixel is a discontinuity when its
    largest hit-UV difference to a neighbour exceeds ``factor`` times its
    largest start-UV difference (the parallax shift changing abruptly).
    """
    d_uv = _neighbour_max(np.nan_to_num(uv, nan=0.0), hit)
    d_0 = _neighbour_max(np.nan_to_num(uv0, nan=0.0), hit)
    return ~np.isfinite(d_uv) | (d_uv > factor * d_0)


def compare_uv(rendered, ref, use_mask=False):
    """Per-pixel UV errors on the valid pixels.

    rendered (h, w, >=2) float (R = s, G = t); ref a :class:`Reference`.
    With ``use_mask`` only pixels whose reference mask is 1 count.
    Returns a dict: max, median, p99 (UV units), valid, excluded, pixels (on the plane),
    and ``error`` (h, w) with NaN off the valid set.
    """
    valid = ref.valid.copy()
    if use_mask:
        valid &= ref.mask > 0.5
    err = np.full(valid.shape, np.nan)
    diff = np.max(np.abs(rendered[..., :2].astype(np.float64) - ref.uv), axis=-1)
    err[valid] = diff[valid]
    vals = diff[valid]
    return {
        "max": float(vals.max()) if vals.size else float("nan"),
        "median": float(np.median(vals)) if vals.size else float("nan"),
        "p99": float(np.percentile(vals, 99)) if vals.size else float("nan"),
        "valid": int(vals.size),
        "excluded": ref.excluded,
        "pixels": int(np.count_nonzero(ref.hit)),
        "error": err,
    }


def save_preview(path, rgb, scale=1.0):
    """Write an 8-bit PNG preview of a render or a reference (values * scale clipped to [0, 1])."""
    rgb = np.nan_to_num(np.asarray(rgb, dtype=np.float64), nan=0.0)
    if rgb.ndim == 3 and rgb.shape[2] == 2:
        rgb = np.concatenate([rgb, np.zeros(rgb.shape[:2] + (1,))], axis=2)
    write_image(os.fspath(path), np.clip(rgb[..., :3] * scale, 0.0, 1.0), bits=8, overwrite=True)


# --- curved meshes: the reference from the rendered inputs ------------------------------------

class MeshScene(PlaneScene):
    """A scene of :func:`build_mesh_scene`; ``plane`` is the mesh object (any shape)."""


def build_mesh_scene(kind="SPHERE", elevation_deg=30.0, azimuth_deg=20.0, resolution=(48, 48), distance=4.0,
                     tangent_method="LENGYEL"):
    """A UV sphere or cylinder (radius 1, smooth) with texture-space tangent attributes, and a camera.

    The tangents are BumpKit's own (``addon.blender.mesh.store_tangents`` with
    ``space='TEXTURE'``), so the stored S, T carry their lengths. Returns a
    :class:`MeshScene`; use :func:`rendered_frame` and :func:`reference_from_frame`
    for its reference (the frame differs per pixel).
    """
    from addon.blender import mesh as bk_mesh

    scene = bpy.context.scene
    if kind == "SPHERE":
        bpy.ops.mesh.primitive_uv_sphere_add(segments=32, ring_count=16, radius=1.0, calc_uvs=True)
    elif kind == "CYLINDER":
        bpy.ops.mesh.primitive_cylinder_add(vertices=32, radius=1.0, depth=2.0, end_fill_type="NOTHING",
                                            calc_uvs=True)
    else:
        raise ValueError(f"unknown mesh kind {kind!r}")
    obj = bpy.context.active_object
    for poly in obj.data.polygons:
        poly.use_smooth = True
    bk_mesh.store_tangents(obj.data, method=tangent_method, space="TEXTURE")
    half = 1.3 if kind == "SPHERE" else 1.75
    info = build_plane_scene(elevation_deg, azimuth_deg, resolution=resolution, distance=distance,
                             angle=2.0 * math.atan(half / distance))
    # build_plane_scene made a plane as well: drop it, keep its camera and settings.
    plane = info.plane
    bpy.data.objects.remove(plane)
    return MeshScene(scene, obj, info.camera, (2.0, 2.0), (1.0, 1.0), tuple(resolution))


def rendered_frame(scene_info, folder, engine="CYCLES"):
    """Per-pixel inputs of a parallax shader, rendered as emission (exact in Cycles).

    Renders, on ``scene_info.plane`` (any mesh with the tangent attributes):
    the UV, ``bumpkit_tangent`` (S), ``bumpkit_bitangent`` (T), the shading
    normal and the incoming vector (Geometry node, toward the eye), the last two
    turned to object space by Vector Transform nodes. Returns a dict of
    (h, w, 3) float64 arrays ``uv0`` (z = 0), ``S``, ``T``, ``N``, ``E`` and
    ``hit`` (h, w) bool (coverage).
    """
    mat = bpy.data.materials.new("BumpKit frame probe")
    tree = mat.node_tree
    uv = tree.nodes.new("ShaderNodeUVMap")
    geo = tree.nodes.new("ShaderNodeNewGeometry")
    sockets = {"uv0": uv.outputs["UV"]}
    for key, name in (("S", "bumpkit_tangent"), ("T", "bumpkit_bitangent")):
        attr = tree.nodes.new("ShaderNodeAttribute")
        attr.attribute_name = name
        sockets[key] = attr.outputs["Vector"]
    for key, output, vtype in (("N", "Normal", "NORMAL"), ("E", "Incoming", "VECTOR")):
        tr = tree.nodes.new("ShaderNodeVectorTransform")
        tr.vector_type = vtype
        tr.convert_from = "WORLD"
        tr.convert_to = "OBJECT"
        tree.links.new(geo.outputs[output], tr.inputs["Vector"])
        sockets[key] = tr.outputs["Vector"]
    out = {}
    offset = 0.0 if engine == "CYCLES" else 2.0
    for key, socket in sockets.items():
        pixels = render_emission(scene_info, mat, socket, engine, os.path.join(os.fspath(folder), f"frame_{key}.exr"),
                                 offset=offset)
        out[key] = pixels[..., :3].astype(np.float64)
        out["hit"] = pixels[..., 3] > 0.999
        # render_emission added an Emission and an Output: drop them for the next pass.
        for node in [n for n in tree.nodes if n.bl_idname in ("ShaderNodeEmission", "ShaderNodeOutputMaterial",
                                                               "ShaderNodeVectorMath")]:
            tree.nodes.remove(node)
    return out


def reference_from_frame(frame, technique, height, height_scale, midlevel, steps=32, min_steps=8, refine_steps=6,
                         wrap="repeat", factor=3.0):
    """:func:`reference` for per-pixel frames from :func:`rendered_frame` (any mesh)."""
    uv0 = frame["uv0"][..., :2].copy()

    def march(idx):
        E = frame["E"].reshape(-1, 3)[idx]
        N = frame["N"].reshape(-1, 3)[idx]
        view_ts = raymarch.view_to_texture(E, frame["S"].reshape(-1, 3)[idx], frame["T"].reshape(-1, 3)[idx], N)
        cos = np.abs(np.sum(E * N, axis=1) / (np.linalg.norm(E, axis=1) * np.linalg.norm(N, axis=1)))
        return raymarch.march(technique, height, height_scale, midlevel, uv0.reshape(-1, 2)[idx], view_ts,
                              steps=steps, min_steps=min_steps, refine_steps=refine_steps, cos_theta=cos, wrap=wrap)

    return reference_from_hits(uv0, frame["hit"], march, factor)


def on_flat_tops(height, uv, level=0.7, radius=1.5):
    """(n,) bool: every bilinear tap within ``radius`` texels of each uv (n, 2) reads a top
    texel (height >= ``level``): points whose light march starts on a flat top."""
    from addon.core.texture import sample_bilinear

    d = radius / height.shape[1]
    on_top = np.ones(len(uv), bool)
    for ds in (-d, 0.0, d):
        for dt in (-d, 0.0, d):
            on_top &= sample_bilinear(height, uv[:, 0] + ds, uv[:, 1] + dt, "repeat") >= level - 1e-6
    return on_top
