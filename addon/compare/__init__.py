# SPDX-License-Identifier: GPL-3.0-or-later
"""Comparison renders of every technique against Blender's Displace modifier.

One height map and one height scale ``H`` / midlevel ``m`` (conventions.md)
drive every technique's material (``materials.build_material``) and the
ground truth (``materials.add_displace_copy``: the surface subdivided to at
least one quad per height texel with a Displace modifier, strength H,
mid_level m). Cycles' material displacement (Displacement Only, fine
subdivision) is a second reference, row technique ``cycles_displacement``,
to show how far Blender's own two references are apart.

Scene (a new scene, removed again afterwards with everything it created):
one object per technique, all copies of the same surface, only one visible
per render; one camera per view angle, aimed at the same point, placed at
``elevation`` degrees above the surface's tangent plane at a fixed azimuth;
one sun and one world; the same colour texture (by default Blender's
generated Color Grid, which makes UV shifts visible) through each
technique's shifted UV. Renders are deterministic: fixed seed, no animated
seed, no adaptive sampling, no denoiser, Standard view transform, fixed
resolution, film transparent (alpha gives the coverage mask of the metrics).

Entry points: :func:`run_comparison` (the command line and the operator)
and :func:`iter_comparison`, the same work as a generator of
``(fraction, message)`` steps, one render each, for a progress bar
(``jobs.py``); closing it early cleans up like finishing does.
``--shading emission`` (``CompareOptions.shading``) swaps each material's
lighting for an Emission of its base colour, measuring only where each
technique's UV lands.

Outputs in the folder (never replaced without ``overwrite``):
``{engine}_{angle}_{technique}.png`` per render, ``contact_sheet.png``,
``error_sheet.png``, ``metrics.json``, ``metrics.md``.

``metrics.json`` is exactly ``{"heightmap", "height_scale", "midlevel",
"resolution", "samples", "results": [...]}``, one result per render:
``{"technique", "engine", "angle", "psnr", "ssim", "rmse",
"render_seconds", "peak_memory_mb", "vertices"}``. PSNR of identical
images is infinite; JSON has no infinity, so it is written as the string
``"inf"`` (``float("inf")`` reads it back). ``peak_memory_mb`` is the peak
resident memory of the process during that render (Linux ``VmHWM`` after
resetting it through ``/proc/self/clear_refs``), ``null`` where the system
cannot measure it. ``vertices`` counts the evaluated mesh of the rendered
object (modifiers applied). Shader build times (the Python build of each
material) are in ``metrics.md``; shader compiles happen inside the first
render of each technique and count in its ``render_seconds``. Eevee's
process start-up (OpenGL, engine shaders) is kept out of the table by one
untimed 8 px render.
"""

import json
import math
import os
import shlex
import sys
import tempfile
import time
from dataclasses import dataclass, field

import bmesh
import bpy
import numpy as np
from mathutils import Matrix, Vector

from ..core import metrics as M
from ..core.errors import BumpKitError, ImageReadError, OutputExistsError
from ..blender import images as bk_images
from ..io import imageio

ENGINES = ("cycles", "eevee")
TECHNIQUES = ("flat", "bump", "normal_map", "parallax", "parallax_limited", "relief", "pom", "ppdm", "cone")
GROUND_TRUTH = "displace"
CYCLES_DISPLACEMENT = "cycles_displacement"
SURFACES = ("plane", "sphere", "cylinder")
# Self-shadowing of the parallax family and PPDM toward the scene's sun.
SHADOWS = ("NONE", "HARD", "SOFT")
# LIT: the materials as built (Principled BSDF under the sun and world).
# EMISSION: each material's base colour as emission, so a render shows only
# where each pixel's UV lands (the UV accuracy of the technique, no shading).
SHADINGS = ("LIT", "EMISSION")
DEFAULT_ANGLES = (90, 60, 45, 30, 15)
# The error sheet maps |difference| (mean over RGB, display values) linearly
# from 0 to this value, the same for every tile, so tiles compare by eye.
ERROR_SCALE = 0.5
# metrics.md also gives the PSNR inside both outlines, this many pixels in,
# which separates silhouette errors from errors within the surface.
INSIDE_RADIUS = 3
# Toward-the-sun direction, world space: high and to the side, so that bumps
# and carved grooves get visible light and shadow from every camera.
SUN_DIRECTION = (-0.45, -0.35, 0.82)
LENS_MM = 50.0
SENSOR_MM = 36.0
# Where the camera looks and which way is "up" on each surface: look-at point,
# surface normal there, horizontal direction toward the camera, and the
# distance that frames the whole surface.
_VIEW = {
    "plane": ((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0), 3.0),
    "sphere": ((0.0, 0.0, 1.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0), 5.0),
    "cylinder": ((0.0, 0.0, 1.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0), 5.0),
}
OUTPUT_FILES = ("contact_sheet.png", "error_sheet.png", "metrics.json", "metrics.md")
RESULT_KEYS = ("technique", "engine", "angle", "psnr", "ssim", "rmse",
               "render_seconds", "peak_memory_mb", "vertices")


@dataclass
class CompareOptions:
    """Everything one comparison needs (the command line's options)."""

    height_path: str
    out_dir: str
    engines: tuple = ("cycles",)
    angles: tuple = DEFAULT_ANGLES
    techniques: tuple = TECHNIQUES
    height_scale: float = 0.05
    midlevel: float = 1.0
    uv_scale: float = 1.0
    surface: str = "plane"
    resolution: int = 64
    samples: int = 4
    color_path: str = None
    overwrite: bool = False
    steps: int = 32
    min_steps: int = 8
    refine_steps: int = 6
    cycles_displacement: bool = True
    shadow: str = "NONE"
    shading: str = "LIT"
    keep_scene: bool = False
    progress: object = None

    def check(self):
        """Raise BumpKitError for options that cannot work (before any render)."""
        if not self.engines:
            raise BumpKitError("no engine given; use cycles, eevee or both")
        for e in self.engines:
            if e not in ENGINES:
                raise BumpKitError(f"unknown engine {e!r}; use one of {', '.join(ENGINES)} or both")
        if not self.angles:
            raise BumpKitError("no view angle given")
        for a in self.angles:
            if not (0.0 < float(a) <= 90.0):
                raise BumpKitError(f"view angle {a} is not an elevation in (0, 90] degrees")
        if len(set(self.angles)) != len(self.angles):
            raise BumpKitError(f"view angles repeat: {list(self.angles)}")
        for t in self.techniques:
            if t not in TECHNIQUES:
                raise BumpKitError(f"unknown technique {t!r}; use some of {', '.join(TECHNIQUES)}")
        if self.shadow not in SHADOWS:
            raise BumpKitError(f"unknown shadow {self.shadow!r}; use one of {', '.join(SHADOWS)}")
        if self.shading not in SHADINGS:
            raise BumpKitError(f"unknown shading {self.shading!r}; use one of {', '.join(SHADINGS)}")
        if self.surface not in SURFACES:
            raise BumpKitError(f"unknown surface {self.surface!r}; use one of {', '.join(SURFACES)}")
        if not (math.isfinite(self.height_scale) and self.height_scale >= 0.0):
            raise BumpKitError(f"height scale {self.height_scale} must be a finite number >= 0")
        if not (0.0 <= self.midlevel <= 1.0):
            raise BumpKitError(f"midlevel {self.midlevel} is not in [0, 1]")
        if not (math.isfinite(self.uv_scale) and self.uv_scale > 0.0):
            raise BumpKitError(f"UV scale {self.uv_scale} must be > 0")
        if not (8 <= self.resolution <= 4096):
            raise BumpKitError(f"resolution {self.resolution} px is outside 8 to 4096")
        if not (1 <= self.samples <= 4096):
            raise BumpKitError(f"samples {self.samples} is outside 1 to 4096")


def _say(options, message):
    if options.progress is not None:
        options.progress(message)


def render_name(engine, angle, technique):
    """File name of one render, e.g. ``cycles_45_pom.png``."""
    return f"{engine}_{_angle_label(angle)}_{technique}.png"


def _angle_label(angle):
    a = float(angle)
    return f"{int(a):02d}" if a == int(a) else f"{a:g}".replace(".", "p")


def columns(options):
    """Techniques per engine in sheet order: ground truth first."""
    out = {}
    for engine in options.engines:
        cols = [GROUND_TRUTH]
        if engine == "cycles" and options.cycles_displacement:
            cols.append(CYCLES_DISPLACEMENT)
        cols.extend(options.techniques)
        out[engine] = cols
    return out


def planned_outputs(options):
    """Every file the comparison will write, as absolute paths."""
    paths = [os.path.join(options.out_dir, f) for f in OUTPUT_FILES]
    for engine, cols in columns(options).items():
        for angle in options.angles:
            for tech in cols:
                paths.append(os.path.join(options.out_dir, render_name(engine, angle, tech)))
    return paths


def check_outputs(options):
    """Refuse to replace any existing output unless ``overwrite`` (nothing is touched)."""
    if os.path.exists(options.out_dir) and not os.path.isdir(options.out_dir):
        raise OutputExistsError(f"{options.out_dir}: exists and is not a folder")
    if options.overwrite:
        return
    existing = [p for p in planned_outputs(options) if os.path.exists(p)]
    if existing:
        more = f" and {len(existing) - 1} more" if len(existing) > 1 else ""
        raise OutputExistsError(
            f"{existing[0]}{more}: exists; refusing to overwrite (ask with --overwrite)"
        )


# --------------------------------------------------------------------------
# Scene
# --------------------------------------------------------------------------

def _surface_mesh(kind, uv_scale, name):
    """A new mesh with a UV map: 2 x 2 plane, unit sphere, or unit cylinder along x."""
    bm = bmesh.new()
    # calc_uvs fills an existing UV layer only.
    bm.loops.layers.uv.new("UVMap")
    try:
        if kind == "plane":
            bmesh.ops.create_grid(bm, x_segments=1, y_segments=1, size=1.0, calc_uvs=True)
        elif kind == "sphere":
            bmesh.ops.create_uvsphere(bm, u_segments=48, v_segments=24, radius=1.0, calc_uvs=True)
        elif kind == "cylinder":
            bmesh.ops.create_cone(bm, cap_ends=False, cap_tris=False, segments=48, radius1=1.0,
                                  radius2=1.0, depth=2.0, calc_uvs=True)
            # One ring of tall quads would make the per-texel subdivision of the
            # references subdivide around the axis just as finely as along it;
            # 16 rings give nearly square quads (48 x 16 over 2 pi x 2 units).
            along = [e for e in bm.edges if abs(e.verts[0].co.z - e.verts[1].co.z) > 1e-6]
            bmesh.ops.subdivide_edges(bm, edges=along, cuts=15, use_grid_fill=False)
            # Axis along x, so the curved direction runs toward the camera.
            bmesh.ops.rotate(bm, verts=bm.verts, cent=(0, 0, 0), matrix=Matrix.Rotation(math.pi / 2, 3, "Y"))
        else:  # pragma: no cover - checked by CompareOptions.check
            raise BumpKitError(f"unknown surface {kind!r}")
        mesh = bpy.data.meshes.new(name)
        bm.to_mesh(mesh)
    finally:
        bm.free()
    if kind != "plane":
        mesh.shade_smooth()
    if uv_scale != 1.0:
        uv = mesh.uv_layers.active.data
        buf = np.empty(len(uv) * 2, dtype=np.float32)
        uv.foreach_get("uv", buf)
        uv.foreach_set("uv", buf * np.float32(uv_scale))
    return mesh


def subdivision_levels(mesh, texels):
    """Simple-subdivision levels so that every face spans at most one texel.

    Parameters
    ----------
    mesh : bpy.types.Mesh with an active UV map
    texels : int, the height map's larger side

    Returns
    -------
    int: ``ceil(log2(largest UV edge length * texels))``, at least 0.
    """
    uv = mesh.uv_layers.active.data
    n = len(uv)
    coords = np.empty(n * 2, dtype=np.float64)
    uv.foreach_get("uv", coords)
    coords = coords.reshape(n, 2)
    starts = np.empty(len(mesh.polygons), dtype=np.int64)
    counts = np.empty(len(mesh.polygons), dtype=np.int64)
    mesh.polygons.foreach_get("loop_start", starts)
    mesh.polygons.foreach_get("loop_total", counts)
    # The next corner of each corner within its polygon.
    poly_of = np.repeat(np.arange(len(starts)), counts)
    local = np.arange(n) - starts[poly_of]
    nxt = starts[poly_of] + (local + 1) % counts[poly_of]
    longest = float(np.max(np.linalg.norm(coords[nxt] - coords, axis=1)))
    spans = longest * texels
    # float32 UVs: an edge of exactly 8 texels may read 8.0000005; no extra level for that.
    return max(0, int(math.ceil(math.log2(max(spans, 1.0)) - 1e-4)))


def camera_matrix(target, normal, toward, elevation, distance):
    """World matrix of a camera ``elevation`` degrees above the tangent plane.

    The camera sits at ``target + distance * (cos(e) * toward + sin(e) * normal)``,
    looks at ``target``, and keeps the surface's far side at the top of the
    image (also at 90 degrees, where the view is straight down).

    Returns
    -------
    mathutils.Matrix 4 x 4
    """
    n = Vector(normal).normalized()
    a = Vector(toward).normalized()
    e = math.radians(float(elevation))
    offset = a * math.cos(e) + n * math.sin(e)
    location = Vector(target) + offset * distance
    forward = -offset
    up = n * math.cos(e) - a * math.sin(e)
    right = forward.cross(up).normalized()
    up = right.cross(forward).normalized()
    mat = Matrix.Identity(4)
    for i in range(3):
        mat[i][0] = right[i]
        mat[i][1] = up[i]
        mat[i][2] = -forward[i]
        mat[i][3] = location[i]
    return mat


def eevee_engine_id():
    """'BLENDER_EEVEE_NEXT' on 4.2-4.5, 'BLENDER_EEVEE' on 5.0."""
    items = [e.identifier for e in bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items]
    return "BLENDER_EEVEE_NEXT" if "BLENDER_EEVEE_NEXT" in items else "BLENDER_EEVEE"


def configure_render(scene, engine, resolution, samples):
    """Deterministic, small, transparent renders to 8-bit RGBA PNG."""
    r = scene.render
    r.resolution_x = r.resolution_y = int(resolution)
    r.resolution_percentage = 100
    r.film_transparent = True
    r.use_persistent_data = False
    r.image_settings.file_format = "PNG"
    r.image_settings.color_mode = "RGBA"
    r.image_settings.color_depth = "8"
    vs = scene.view_settings
    vs.view_transform = "Standard"
    vs.look = "None"
    vs.exposure = 0.0
    vs.gamma = 1.0
    scene.display_settings.display_device = "sRGB"
    if engine == "cycles":
        r.engine = "CYCLES"
        c = scene.cycles
        c.device = "CPU"
        c.samples = int(samples)
        c.seed = 0
        c.use_animated_seed = False
        c.use_adaptive_sampling = False
        c.use_denoising = False
        c.max_bounces = 4
        c.time_limit = 0.0
    else:
        r.engine = eevee_engine_id()
        ee = scene.eevee
        ee.taa_render_samples = int(samples)
        # Screen-space ray tracing adds noise that differs per technique;
        # the comparison is about the surface, not the reflections.
        if hasattr(ee, "use_raytracing"):
            ee.use_raytracing = False


def _materials():
    """The node engineer's module, or None with the reason it is not usable."""
    try:
        from ..blender import materials
    except ImportError as exc:
        return None, f"addon/materials.py is not importable ({exc})"
    missing = [f for f in ("build_material", "add_displace_copy") if not hasattr(materials, f)]
    if missing:
        return None, f"addon/materials.py has no {', '.join(missing)}"
    return materials, ""


@dataclass
class CompareScene:
    """What :func:`build_scene` made; ``objects`` maps technique to object."""

    scene: object
    height_image: object
    color_image: object
    surface: object
    objects: dict = field(default_factory=dict)
    cameras: dict = field(default_factory=dict)
    sun: object = None
    build_seconds: dict = field(default_factory=dict)
    unavailable: dict = field(default_factory=dict)
    vertices: dict = field(default_factory=dict)
    created: dict = field(default_factory=dict)


_TRACKED = ("objects", "meshes", "materials", "cameras", "lights", "worlds", "images",
            "node_groups", "textures", "scenes", "collections")


def _snapshot():
    return {k: set(getattr(bpy.data, k)[:]) for k in _TRACKED}


def remove_created(before):
    """Remove every datablock that is not in the ``_snapshot()`` ``before``."""
    # Scenes and objects first, so the data they use loses its users.
    for key in ("scenes", "objects", "collections", "meshes", "materials", "cameras", "lights",
                "worlds", "node_groups", "textures", "images"):
        coll = getattr(bpy.data, key)
        for block in [b for b in coll[:] if b not in before[key]]:
            try:
                coll.remove(block)
            except (ReferenceError, RuntimeError):  # already gone with its owner
                pass


def _load_color(options):
    if options.color_path:
        return bk_images.load_image(options.color_path, non_color=False, check_existing=False)
    return bk_images.array_to_image("BumpKit Compare UV Checker", uv_checker(), non_color=False)


def uv_checker(size=256, cells=8):
    """The default colour texture: a UV checker, float ``(size, size, 3)`` in file row order.

    Hue follows ``s``, brightness alternates per cell and dark lines mark the
    cell borders, so any UV shift moves visible edges. Coarse on purpose:
    tiny comparison renders of a fine pattern would measure aliasing, not
    the techniques.
    """
    n = size // cells
    yy, xx = np.mgrid[0:size, 0:size]
    col = xx // n
    row = yy // n
    hue = (col + 3 * row) % cells / cells
    value = np.where((col + row) % 2 == 0, 0.9, 0.55)
    # HSV to RGB with saturation 0.65.
    k = (np.stack([5.0, 3.0, 1.0])[:, None, None] + hue[None] * 6.0) % 6.0
    rgb = value[None] - value[None] * 0.65 * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)
    rgb = np.moveaxis(rgb, 0, -1)
    line = ((xx % n) < 2) | ((yy % n) < 2)
    rgb[line] = 0.08
    return rgb


def _cycles_displacement_material(mat_module, obj, height_image, color_image, options):
    """A flat-colour material plus true displacement (Cycles: Displacement Only)."""
    mat = mat_module.build_material(obj, "FLAT", height_image, height_scale=options.height_scale,
                                    midlevel=options.midlevel, color_image=color_image,
                                    name=f"BumpKit Compare {CYCLES_DISPLACEMENT}")
    tree = mat.node_tree
    out = next((n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.is_active_output),
               None) or next(n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    uv = tree.nodes.new("ShaderNodeUVMap")
    uv.uv_map = obj.data.uv_layers.active.name
    tex = tree.nodes.new("ShaderNodeTexImage")
    tex.image = height_image
    tex.interpolation = "Linear"
    tex.extension = "REPEAT"
    tree.links.new(uv.outputs["UV"], tex.inputs["Vector"])
    disp = tree.nodes.new("ShaderNodeDisplacement")
    disp.space = "OBJECT"
    disp.inputs["Midlevel"].default_value = options.midlevel
    disp.inputs["Scale"].default_value = options.height_scale
    tree.links.new(tex.outputs["Color"], disp.inputs["Height"])
    tree.links.new(disp.outputs["Displacement"], out.inputs["Displacement"])
    mat.displacement_method = "DISPLACEMENT"
    return mat


def _copy_surface(surface, scene, name):
    obj = surface.copy()
    obj.data = surface.data.copy()
    obj.name = name
    obj.data.name = name
    obj.data.materials.clear()
    scene.collection.objects.link(obj)
    return obj


def build_scene(options):
    """Build the comparison scene (a new bpy scene) for ``options``.

    Raises BumpKitError when the height map cannot be loaded or the ground
    truth cannot be built; a technique that cannot be built is recorded in
    ``unavailable`` (technique -> reason) and not rendered.
    """
    mat_module, why = _materials()
    if mat_module is None:
        raise BumpKitError(f"cannot build the comparison: {why}")
    scene = bpy.data.scenes.new("BumpKit Compare")
    height_image = bk_images.load_image(options.height_path, non_color=True, check_existing=False)
    w, h = height_image.size
    if w == 0 or h == 0:
        raise ImageReadError(f"{options.height_path}: Blender cannot read its pixels")
    color_image = _load_color(options)

    mesh = _surface_mesh(options.surface, options.uv_scale, f"BumpKit Compare {options.surface}")
    surface = bpy.data.objects.new(f"BumpKit Compare {options.surface}", mesh)
    cs = CompareScene(scene=scene, height_image=height_image, color_image=color_image, surface=surface)

    # Sun and world, fixed for every render.
    sun_data = bpy.data.lights.new("BumpKit Compare Sun", "SUN")
    sun_data.energy = 3.0
    sun = bpy.data.objects.new("BumpKit Compare Sun", sun_data)
    light_dir = Vector(SUN_DIRECTION).normalized()
    sun.rotation_euler = light_dir.to_track_quat("Z", "Y").to_euler()
    scene.collection.objects.link(sun)
    cs.sun = sun
    world = bpy.data.worlds.new("BumpKit Compare World")
    if world.node_tree is None:  # before 5.0 a new world has no node tree until asked
        world.use_nodes = True
    bg = next((n for n in world.node_tree.nodes if n.bl_idname == "ShaderNodeBackground"), None)
    if bg is not None:
        bg.inputs["Color"].default_value = (0.25, 0.25, 0.25, 1.0)
        bg.inputs["Strength"].default_value = 1.0
    scene.world = world

    # Cameras: one per angle, all aimed at the same point.
    target, normal, toward, distance = _VIEW[options.surface]
    for angle in options.angles:
        cam_data = bpy.data.cameras.new(f"BumpKit Compare Camera {_angle_label(angle)}")
        cam_data.lens = LENS_MM
        cam_data.sensor_width = SENSOR_MM
        cam_data.clip_start = 0.01
        cam_data.clip_end = 100.0
        cam = bpy.data.objects.new(cam_data.name, cam_data)
        cam.matrix_world = camera_matrix(target, normal, toward, angle, distance)
        scene.collection.objects.link(cam)
        cs.cameras[angle] = cam

    common = dict(height_scale=options.height_scale, midlevel=options.midlevel, color_image=color_image)

    # Ground truth: the node engineer's Displace-modifier copy, coloured flat.
    t0 = time.perf_counter()
    # At least one quad per height texel (the node engineer's default caps the
    # level for interactive use; the reference must not be coarser).
    levels = subdivision_levels(mesh, max(w, h))
    gt = mat_module.add_displace_copy(surface, height_image, height_scale=options.height_scale,
                                      midlevel=options.midlevel, subdivisions=levels)
    if gt.name not in scene.collection.all_objects:
        for coll in list(gt.users_collection):
            coll.objects.unlink(gt)
        scene.collection.objects.link(gt)
    if not gt.data.materials:
        mat_module.build_material(gt, "FLAT", height_image, name="BumpKit Compare displace", **common)
    cs.build_seconds[GROUND_TRUTH] = time.perf_counter() - t0
    cs.objects[GROUND_TRUTH] = gt

    if "cycles" in options.engines and options.cycles_displacement:
        t0 = time.perf_counter()
        obj = _copy_surface(surface, scene, f"BumpKit Compare {CYCLES_DISPLACEMENT}")
        mod = obj.modifiers.new("BumpKit fine subdivision", "SUBSURF")
        mod.subdivision_type = "SIMPLE"
        mod.levels = mod.render_levels = levels
        if hasattr(mod, "uv_smooth"):
            mod.uv_smooth = "NONE"
        try:
            _cycles_displacement_material(mat_module, obj, height_image, color_image, options)
            cs.objects[CYCLES_DISPLACEMENT] = obj
            cs.build_seconds[CYCLES_DISPLACEMENT] = time.perf_counter() - t0
        except (BumpKitError, ValueError, KeyError, RuntimeError, TypeError, StopIteration) as exc:
            cs.unavailable[CYCLES_DISPLACEMENT] = str(exc)
            bpy.data.objects.remove(obj)

    for tech in options.techniques:
        obj = _copy_surface(surface, scene, f"BumpKit Compare {tech}")
        t0 = time.perf_counter()
        try:
            mat_module.build_material(
                obj, tech.upper(), height_image, steps=options.steps, min_steps=options.min_steps,
                refine_steps=options.refine_steps, light_direction=tuple(light_dir),
                # CONE has no self-shadowing: it runs unshadowed rather than not at all.
                shadow=options.shadow if tech != "cone" else "NONE",
                name=f"BumpKit Compare {tech}", **common)
        except (BumpKitError, ValueError, KeyError, NotImplementedError, RuntimeError, TypeError,
                ImportError, AttributeError) as exc:
            cs.unavailable[tech] = f"{type(exc).__name__}: {exc}"
            bpy.data.objects.remove(obj)
            continue
        cs.build_seconds[tech] = time.perf_counter() - t0
        cs.objects[tech] = obj

    if options.shading == "EMISSION":
        for obj in cs.objects.values():
            for mat in obj.data.materials:
                if mat is not None:
                    emission_only(mat)
    cs.vertices = evaluated_vertices(scene, cs.objects)
    return cs


def emission_only(mat):
    """Rewire ``mat`` so that its surface is an Emission of the Principled BSDF's base colour.

    The base colour keeps whatever drives it (the technique's shifted UV);
    the normal, the shadow factor multiplied into it stays, lighting goes.
    Displacement stays connected.
    """
    tree = mat.node_tree
    outs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"]
    fallback = next((n for n in tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled"), None)
    if not outs or fallback is None:
        raise BumpKitError(f"material {mat.name!r} has no Principled BSDF to turn into emission")
    emit = None
    for out in outs:
        # Each output (one per engine in the marched materials) keeps its own base colour.
        bsdf = _upstream_principled(out) or fallback
        emit = tree.nodes.new("ShaderNodeEmission")
        emit.inputs["Strength"].default_value = 1.0
        base = bsdf.inputs["Base Color"]
        if base.is_linked:
            tree.links.new(base.links[0].from_socket, emit.inputs["Color"])
        else:
            emit.inputs["Color"].default_value = base.default_value
        tree.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    return emit


def _upstream_principled(out):
    """The Principled BSDF that feeds ``out``'s Surface, through mix shaders; None if none."""
    todo = [link.from_node for link in out.inputs["Surface"].links]
    while todo:
        node = todo.pop()
        if node.bl_idname == "ShaderNodeBsdfPrincipled":
            return node
        todo.extend(link.from_node for sock in node.inputs for link in sock.links
                    if sock.type == "SHADER")
    return None


def evaluated_vertices(scene, objects):
    """Vertex count of each object's evaluated mesh (modifiers at render levels)."""
    out = {}
    with bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0]):
        depsgraph = bpy.context.evaluated_depsgraph_get()
        for tech, obj in objects.items():
            out[tech] = len(obj.evaluated_get(depsgraph).data.vertices)
    return out


# --------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------

def _reset_peak():
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def _peak_mb():
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


def _show_only(cs, tech):
    for name, obj in cs.objects.items():
        obj.hide_render = name != tech


def render_one(cs, engine, angle, tech, path):
    """Render one technique at one angle; returns (seconds, peak MB or None)."""
    scene = cs.scene
    scene.camera = cs.cameras[angle]
    _show_only(cs, tech)
    scene.render.filepath = path
    measured = _reset_peak()
    t0 = time.perf_counter()
    result = bpy.ops.render.render(write_still=True, scene=scene.name)
    seconds = time.perf_counter() - t0
    if "FINISHED" not in result or not os.path.isfile(path):
        raise BumpKitError(f"render of {tech} ({engine}, {angle} deg) failed: no {path}")
    return seconds, (_peak_mb() if measured else None)


def _read_rgba(path):
    data = imageio.read_image(path)
    px = data.pixels.astype(np.float64)
    px = px / (255.0 if data.bits == 8 else 65535.0) if not data.is_float else px
    if px.shape[2] == 3:
        px = np.concatenate([px, np.ones(px.shape[:2] + (1,))], axis=2)
    return px


def _warm_up(cs, engine, tech, angle):
    """Eevee compiles each material's shaders on first use: render once tiny and time it."""
    scene = cs.scene
    keep = scene.render.resolution_x, scene.render.resolution_y
    scene.render.resolution_x = scene.render.resolution_y = 8
    fd, tmp = tempfile.mkstemp(suffix=".png", prefix="bumpkit-warm-")
    os.close(fd)
    try:
        t0 = time.perf_counter()
        scene.camera = cs.cameras[angle]
        _show_only(cs, tech)
        scene.render.filepath = tmp
        bpy.ops.render.render(write_still=True, scene=scene.name)
        return time.perf_counter() - t0
    finally:
        scene.render.resolution_x, scene.render.resolution_y = keep
        if os.path.exists(tmp):
            os.unlink(tmp)


def iter_renders(cs, options):
    """Generator: render every (engine, angle, technique), yielding ``(fraction, message)``.

    Returns (through ``StopIteration.value`` / ``yield from``) the rows, the
    pixels ``{(engine, angle, technique): (H, W, 4) float}`` and the
    untimed start-up seconds.
    """
    os.makedirs(options.out_dir, exist_ok=True)
    rows = []
    pixels = {}
    compile_seconds = {}
    cols = columns(options)
    todo = {e: [t for t in cols[e] if t in cs.objects] for e in options.engines}
    total = max(1, sum(len(t) * len(options.angles) for t in todo.values()))
    done = 0
    for engine in options.engines:
        configure_render(cs.scene, engine, options.resolution, options.samples)
        if engine == "eevee" and todo[engine]:
            # The first Eevee render of a process sets up OpenGL and the
            # engine's own shaders (a minute on software GL); keep that out
            # of the first technique's time. Each material's own shader
            # compile stays in its first render's time.
            yield 0.05 + 0.85 * done / total, "eevee: warming up"
            compile_seconds["(eevee start-up)"] = _warm_up(cs, engine, todo[engine][0], options.angles[0])
        for angle in options.angles:
            for tech in todo[engine]:
                path = os.path.join(options.out_dir, render_name(engine, angle, tech))
                if os.path.exists(path) and not options.overwrite:
                    raise OutputExistsError(f"{path}: exists; refusing to overwrite (ask with --overwrite)")
                if os.path.exists(path):
                    os.unlink(path)
                # Announce before rendering, so a progress display names the render under way.
                yield 0.05 + 0.85 * done / total, f"rendering {engine} {_angle_label(angle)} deg {tech}"
                seconds, peak = render_one(cs, engine, angle, tech, path)
                done += 1
                pixels[engine, angle, tech] = _read_rgba(path)
                rows.append({"technique": tech, "engine": engine, "angle": angle,
                             "render_seconds": seconds, "peak_memory_mb": peak,
                             "vertices": cs.vertices.get(tech)})
    return rows, pixels, compile_seconds


def score(rows, pixels):
    """Add psnr, ssim, rmse (against the same engine's and angle's ground truth) to each row."""
    for row in rows:
        ref = pixels.get((row["engine"], row["angle"], GROUND_TRUTH))
        test = pixels[row["engine"], row["angle"], row["technique"]]
        if ref is None:
            row.update(psnr=None, ssim=None, rmse=None, psnr_inside=None)
            continue
        m = M.compare_images(test, ref)
        row.update(psnr=m["psnr"], ssim=m["ssim"], rmse=m["rmse"],
                   psnr_inside=M.interior_psnr(test, ref, INSIDE_RADIUS))
    return rows


# --------------------------------------------------------------------------
# Sheets
# --------------------------------------------------------------------------

_label_cache = {}


def text_image(text, height=14, size=11):
    """White text on black, float ``(height, width)`` in file row order (Blender's blf)."""
    key = (text, height, size)
    if key in _label_cache:
        return _label_cache[key]
    import blf
    import imbuf

    width = max(8, int(len(text) * size * 0.62) + 6)
    ib = imbuf.new((width, height))
    fd, tmp = tempfile.mkstemp(suffix=".png", prefix="bumpkit-label-")
    os.close(fd)
    try:
        with blf.bind_imbuf(0, ib):
            blf.size(0, size)
            blf.color(0, 1.0, 1.0, 1.0, 1.0)
            blf.position(0, 2, max(2, (height - size) // 2 + 1), 0)
            blf.draw_buffer(0, text)
        ib.filepath = tmp
        imbuf.write(ib)
        px = imageio.read_image(tmp).pixels.astype(np.float64) / 255.0
        img = px[:, :, :3].max(axis=2)
    except Exception:  # noqa: BLE001 - a label is decoration; an empty one keeps the sheet
        img = np.zeros((height, width))
    finally:
        ib.free()
        if os.path.exists(tmp):
            os.unlink(tmp)
    _label_cache[key] = img
    return img


def _paste_text(canvas, text, y, x, width, height=14):
    t = text_image(text, height)
    t = t[:, :max(0, min(t.shape[1], width))]
    y1 = min(canvas.shape[0], y + t.shape[0])
    x1 = min(canvas.shape[1], x + t.shape[1])
    region = canvas[y:y1, x:x1]
    alpha = t[: y1 - y, : x1 - x, None]
    canvas[y:y1, x:x1] = region * (1 - alpha) + alpha


def _grid(tiles, row_labels, col_labels, tile, background=0.12, footer=None):
    """Labelled grid of ``(tile, tile, 3)`` images; ``tiles[r][c]`` may be None."""
    label_h = 16
    left = 96
    n_rows, n_cols = len(row_labels), len(col_labels)
    widths = [max(tile, text_image(n).shape[1]) for n in col_labels]
    starts = left + np.concatenate([[0], np.cumsum(np.asarray(widths) + 4)])
    height = label_h + n_rows * (tile + 4) + (label_h + 10 if footer is not None else 0)
    width = int(max(starts[-1], left + 300 if footer is not None else 0))
    canvas = np.full((height, width, 3), background)
    for c, name in enumerate(col_labels):
        _paste_text(canvas, name, 1, int(starts[c]), widths[c])
    for r, name in enumerate(row_labels):
        y = label_h + r * (tile + 4)
        _paste_text(canvas, name, y + tile // 2 - 7, 2, left - 4)
        for c in range(n_cols):
            x = int(starts[c]) + (widths[c] - tile) // 2
            img = tiles[r][c]
            if img is None:
                canvas[y:y + tile, x:x + tile] = 0.3
                _paste_text(canvas, "n/a", y + tile // 2 - 7, x + 4, tile - 4)
            else:
                canvas[y:y + tile, x:x + tile] = img
    if footer is not None:
        footer(canvas, height - label_h - 8, left)
    return canvas


def _over_checker(rgba, cell=8):
    """Composite a render over a grey checkerboard so transparency reads as background."""
    h, w = rgba.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]
    board = np.where(((yy // cell) + (xx // cell)) % 2 == 0, 0.18, 0.24)[:, :, None]
    a = rgba[:, :, 3:4]
    return rgba[:, :, :3] * a + board * (1 - a)


def error_colors(err, scale=ERROR_SCALE):
    """Map |difference| to colours (black, purple, orange, yellow-white), ``(H, W, 3)``."""
    x = np.clip(np.asarray(err, dtype=np.float64) / scale, 0.0, 1.0)
    stops = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    colors = np.array([[0, 0, 0], [0.35, 0.05, 0.5], [0.8, 0.2, 0.35], [1.0, 0.6, 0.1], [1.0, 1.0, 0.75]])
    return np.stack([np.interp(x, stops, colors[:, i]) for i in range(3)], axis=-1)


def _sheet_layout(options, pixels):
    cols = columns(options)
    all_cols = []
    for engine in options.engines:
        for t in cols[engine]:
            if t not in all_cols:
                all_cols.append(t)
    row_keys = [(e, a) for e in options.engines for a in options.angles]
    row_labels = [f"{e} {_angle_label(a)} deg" for e, a in row_keys]
    return all_cols, row_keys, row_labels


def contact_sheet(options, pixels):
    """Rows: (engine, angle); columns: techniques, ground truth first. ``(H, W, 3)``."""
    all_cols, row_keys, row_labels = _sheet_layout(options, pixels)
    tiles = [[(_over_checker(pixels[e, a, t]) if (e, a, t) in pixels else None) for t in all_cols]
             for e, a in row_keys]
    return _grid(tiles, row_labels, all_cols, options.resolution)


def error_sheet(options, pixels):
    """|render - ground truth| per tile on one colour scale (0 to ERROR_SCALE), with a legend."""
    all_cols, row_keys, row_labels = _sheet_layout(options, pixels)
    tiles = []
    for e, a in row_keys:
        ref = pixels.get((e, a, GROUND_TRUTH))
        row = []
        for t in all_cols:
            test = pixels.get((e, a, t))
            row.append(None if test is None or ref is None else error_colors(M.error_image(test, ref)))
        tiles.append(row)

    def legend(canvas, y, x):
        width = min(256, canvas.shape[1] - x - 8)
        ramp = error_colors(np.linspace(0, ERROR_SCALE, width)[None, :].repeat(10, axis=0))
        canvas[y:y + 10, x:x + width] = ramp
        _paste_text(canvas, "0", y + 10, x, 40)
        _paste_text(canvas, f"|diff| {ERROR_SCALE:g}", y + 10, x + max(0, width - 80), 90)

    return _grid(tiles, row_labels, all_cols, options.resolution, footer=legend)


# --------------------------------------------------------------------------
# Reports
# --------------------------------------------------------------------------

def _json_number(v):
    if v is None:
        return None
    v = float(v)
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if math.isnan(v):
        return None
    return v


def metrics_document(options, rows):
    """The ``metrics.json`` object (exactly the agreed keys)."""
    results = []
    for r in rows:
        results.append({
            "technique": r["technique"],
            "engine": r["engine"],
            "angle": float(r["angle"]),
            "psnr": _json_number(r["psnr"]),
            "ssim": _json_number(r["ssim"]),
            "rmse": _json_number(r["rmse"]),
            "render_seconds": round(float(r["render_seconds"]), 4),
            "peak_memory_mb": None if r["peak_memory_mb"] is None else round(float(r["peak_memory_mb"]), 1),
            "vertices": None if r["vertices"] is None else int(r["vertices"]),
        })
    return {
        "heightmap": options.height_path,
        "height_scale": float(options.height_scale),
        "midlevel": float(options.midlevel),
        "resolution": int(options.resolution),
        "samples": int(options.samples),
        "results": results,
    }


def _fmt(v, digits):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, str) or math.isinf(v):
        return "inf"
    return f"{v:.{digits}f}"


def metrics_markdown(options, rows, cs_info, command=None):
    """The readable table (``metrics.md``)."""
    build, compile_s, unavailable = cs_info
    lines = [
        "# BumpKit comparison against the Displace modifier",
        "",
        f"Height map `{options.height_path}`, height scale H = {options.height_scale:g}, "
        f"midlevel m = {options.midlevel:g}, surface {options.surface}, UV scale {options.uv_scale:g}, "
        f"{options.resolution} x {options.resolution} px, {options.samples} samples.",
        "Metrics against the same engine's and angle's Displace-modifier render (`displace`), on the "
        "pixels where either render shows the surface; PSNR and RMSE on RGB display values (peak 1), "
        "SSIM on luminance (Wang et al. 2004, Gaussian 11 / 1.5).",
        "",
    ]
    if command:
        lines += ["Command:", "", "```", command, "```", ""]
    lines += [
        f"PSNR inside: the same on the pixels that both renders cover, at least {INSIDE_RADIUS} px from "
        "either outline (silhouette errors left out; not in metrics.json).",
        "",
        "| engine | angle | technique | PSNR dB | SSIM | RMSE | PSNR inside dB | render s | peak MB | vertices |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['engine']} | {_angle_label(r['angle'])} | {r['technique']} | {_fmt(r['psnr'], 2)} | "
            f"{_fmt(r['ssim'], 4)} | {_fmt(r['rmse'], 4)} | {_fmt(r.get('psnr_inside'), 2)} | "
            f"{_fmt(r['render_seconds'], 2)} | "
            f"{_fmt(r['peak_memory_mb'], 0)} | {r['vertices'] if r['vertices'] is not None else '-'} |")
    lines += ["", "Shader build time (the Python build of each material and its node groups; GPU/OSL "
              "compiles happen inside the first render of each technique and count in its render time):",
              "", "| technique | build s |", "|---|---:|"]
    for tech, secs in build.items():
        lines.append(f"| {tech} | {secs:.3f} |")
    for what, secs in compile_s.items():
        lines += ["", f"Eevee start-up (one 8 px render before the timed ones, not in the table): {secs:.1f} s"]
    if unavailable:
        lines += ["", "Not available (not rendered):", ""]
        for tech, why in unavailable.items():
            lines.append(f"- `{tech}`: {why}")
    lines.append("")
    return "\n".join(lines)


def _readable(path):
    """Temporary files are created 0600; give the results the user's usual mode."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def _write_text(path, text, overwrite):
    imageio.check_writable(path, overwrite)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".bumpkit-", dir=folder)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(tmp, path)
    _readable(path)


@dataclass
class CompareResult:
    document: dict
    rows: list
    unavailable: dict
    out_dir: str
    contact_sheet: str
    error_sheet: str
    metrics_json: str
    metrics_md: str


def command_line(options):
    """The ``python -m addon compare`` command that repeats this comparison."""
    q = shlex.quote
    parts = ["python -m addon compare", q(options.height_path), "--out", q(options.out_dir),
             "--engine", "both" if len(options.engines) == 2 else options.engines[0],
             "--angles", ",".join(_angle_label(a).replace("p", ".") for a in options.angles),
             "--techniques", ",".join(options.techniques) if options.techniques else "''",
             "--height-scale", f"{options.height_scale:g}", "--midlevel", f"{options.midlevel:g}",
             "--uv-scale", f"{options.uv_scale:g}", "--surface", options.surface,
             "--resolution", str(options.resolution), "--samples", str(options.samples),
             "--steps", str(options.steps), "--min-steps", str(options.min_steps),
             "--refine-steps", str(options.refine_steps)]
    if options.color_path:
        parts += ["--color", q(options.color_path)]
    if not options.cycles_displacement:
        parts.append("--no-cycles-displacement")
    if options.shadow != "NONE":
        parts += ["--shadow", options.shadow.lower()]
    if options.shading != "LIT":
        parts += ["--shading", options.shading.lower()]
    return " ".join(parts)


def iter_comparison(options, command=None):
    """Generator: the whole comparison in steps of one render, yielding ``(fraction, message)``.

    Its return value (``StopIteration.value``, or the value of
    ``yield from``) is the :class:`CompareResult`. Closing the generator
    early (a UI's Esc) removes the comparison scene and everything it
    created, as finishing does; files already rendered stay in the folder.
    """
    options.check()
    if not os.path.isfile(options.height_path):
        raise ImageReadError(f"{options.height_path}: no such file")
    if options.color_path and not os.path.isfile(options.color_path):
        raise ImageReadError(f"{options.color_path}: no such file")
    check_outputs(options)
    before = _snapshot()
    try:
        yield 0.0, "building the scene"
        cs = build_scene(options)
        for tech, why in cs.unavailable.items():
            yield 0.05, f"technique {tech} unavailable: {why}"
        rows, pixels, compile_s = yield from iter_renders(cs, options)
        unavailable = dict(cs.unavailable)
        build_seconds = dict(cs.build_seconds)
    finally:
        if not options.keep_scene:
            remove_created(before)
    yield 0.92, "scoring and writing the sheets"
    score(rows, pixels)
    out = options.out_dir
    sheet_path = os.path.join(out, "contact_sheet.png")
    err_path = os.path.join(out, "error_sheet.png")
    imageio.write_image(sheet_path, np.clip(contact_sheet(options, pixels), 0, 1), bits=8, overwrite=options.overwrite)
    imageio.write_image(err_path, np.clip(error_sheet(options, pixels), 0, 1), bits=8, overwrite=options.overwrite)
    _readable(sheet_path)
    _readable(err_path)
    doc = metrics_document(options, rows)
    json_path = os.path.join(out, "metrics.json")
    md_path = os.path.join(out, "metrics.md")
    _write_text(json_path, json.dumps(doc, indent=2) + "\n", options.overwrite)
    _write_text(md_path, metrics_markdown(options, rows, (build_seconds, compile_s, unavailable),
                                          command or command_line(options)),
                options.overwrite)
    return CompareResult(document=doc, rows=rows, unavailable=unavailable, out_dir=out,
                         contact_sheet=sheet_path, error_sheet=err_path, metrics_json=json_path,
                         metrics_md=md_path)


def run_comparison(options, command=None):
    """Build, render, score and write everything; returns a CompareResult.

    The comparison happens in a new scene; everything it creates in
    ``bpy.data`` is removed at the end (unless ``keep_scene``), so the
    user's file is left as it was. Progress messages go to
    ``options.progress``.
    """
    steps = iter_comparison(options, command)
    while True:
        try:
            _fraction, message = next(steps)
        except StopIteration as stop:
            return stop.value
        _say(options, message)


def stderr_progress(message):
    print(f"bumpkit compare: {message}", file=sys.stderr, flush=True)
