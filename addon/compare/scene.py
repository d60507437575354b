# SPDX-License-Identifier: GPL-3.0-or-later
"""The comparison scene: one surface copy per technique, the references, cameras, sun and world.

Everything here is created in a new bpy scene and recorded, so that
:func:`remove_created` leaves the user's file as it was. This module is the
only place of the comparison that calls ``materials.build_material``
(:func:`_build`).
"""

import math
import time
from dataclasses import dataclass, field

import bmesh
import bpy
import numpy as np
from mathutils import Matrix, Vector

from .. import techniques
from ..blender import images as bk_images
from ..blender import material_sources, materials, uv_measure
from ..blender.nodes.exact import MAX_CELLS
from ..blender.mesh import quad_grid
from ..core import exact as core_exact, sheets
from ..core.exact import walk_cells
from ..core.heightmap import range_note
from ..io.imageio import image_channels
from ..core.errors import BumpKitError, ImageReadError
from ..spec import HYBRID_HEIGHT_CHANNEL, Lighting, March, MaterialSpec, NormalSource, Shadow
from .options import CYCLES_DISPLACEMENT, GROUND_TRUTH, REFERENCES, angle_label, reference_shading
from .emission import emission_only  # noqa: F401 - public here too (the benchmark patches it here)

# Toward-the-sun direction, world space: high and to the side, so that bumps
# and carved grooves get visible light and shadow from every camera.
SUN_DIRECTION = (-0.45, -0.35, 0.82)
SUN_ENERGY = 3.0
WORLD_GREY = 0.25
LENS_MM = 50.0
SENSOR_MM = 36.0
# Where the camera looks and which way is "up" on each surface: look-at point,
# surface normal there, horizontal direction toward the camera, and the
# distance that frames the whole surface.
VIEW = {
    "plane": ((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0), 3.0),
    "sphere": ((0.0, 0.0, 1.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0), 5.0),
    "cylinder": ((0.0, 0.0, 1.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0), 5.0),
}
TRACKED = ("objects", "meshes", "materials", "cameras", "lights", "worlds", "images",
           "node_groups", "textures", "scenes", "collections")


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
    world: object = None
    build_seconds: dict = field(default_factory=dict)
    unavailable: dict = field(default_factory=dict)
    vertices: dict = field(default_factory=dict)
    #: The hybrid map the comparison runs from (``options.hybrid``); ``height_image`` is then its height.
    hybrid_image: object = None
    #: Lines for metrics.md about what the scores mean here (:func:`other_diagonal_share`).
    notes: list = field(default_factory=list)
    #: EXACT's search step in cells (0: none), chosen once for the lowest camera (:func:`exact_search_cells`).
    exact_search: int = 0


def snapshot():
    """The datablocks that exist now, per ``bpy.data`` collection."""
    return {k: set(getattr(bpy.data, k)[:]) for k in TRACKED}


def remove_created(before):
    """Remove every datablock that is not in the :func:`snapshot` ``before``; returns how many."""
    removed = 0
    # Scenes and objects first, so the data they use loses its users.
    for key in ("scenes", "objects", "collections", "meshes", "materials", "cameras", "lights",
                "worlds", "node_groups", "textures", "images"):
        coll = getattr(bpy.data, key)
        for block in [b for b in coll[:] if b not in before[key]]:
            coll.remove(block)
            removed += 1
    return removed


def surface_mesh(kind, uv_scale, name):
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
        else:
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


def texel_quads(mesh, size):
    """``(nx, ny)``: the quads of a single-quad ``mesh`` whose vertices land on the texel corners of
    an image of ``size = (columns, rows)``, one quad per texel (``columns`` times the quad's span in
    s, ``rows`` times its span in t); None for any other mesh or where a span does not hold a
    whole number of texels (float32 UVs: within 1e-4 of one)."""
    if len(mesh.polygons) != 1 or len(mesh.loops) != 4:
        return None
    uv = np.empty(8, dtype=np.float64)
    mesh.uv_layers.active.data.foreach_get("uv", uv)
    uv = uv.reshape(4, 2)
    spans = (uv.max(axis=0) - uv.min(axis=0)) * np.asarray(size, dtype=np.float64)
    cells = np.rint(spans)
    if np.any(cells < 1) or np.any(np.abs(spans - cells) > 1e-4):
        return None
    return int(cells[0]), int(cells[1])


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


def lowest_elevation(cs, options, angle):
    """Degrees: the lowest elevation of the camera at ``angle`` over the surface. On the
    plane, the least over its corners (a perspective camera sees the far edge lower than
    the look-at point: 10 to 15 degrees lower here); on the sphere and cylinder, whose
    limbs go to 0, the camera's own elevation."""
    if options.surface != "plane":
        return float(angle)
    cam = cs.cameras[angle].matrix_world.translation
    mw = cs.surface.matrix_world
    normal = (mw.to_3x3() @ Vector(VIEW["plane"][1])).normalized()
    low = 90.0
    for v in cs.surface.data.vertices:
        to_cam = (cam - mw @ v.co).normalized()
        low = min(low, math.degrees(math.asin(max(-1.0, min(1.0, to_cam.dot(normal))))))
    return max(low, 1.0)


def exact_cells(obj, image, options, elevation):
    """EXACT's cell budget for rays ``elevation`` degrees above the surface: at least
    ``--steps``, and every cell such a ray can cross (the descent over H spans
    H / tan(elevation) object units; a diagonal ray visits up to sqrt(2) cells per texel
    of travel), at most the group's MAX_CELLS. In Cycles the node group runs its
    constant count, so fewer cells would leave the rays into deep grooves unfinished
    (measured on samples/bricks.png at 30 deg, emission: 26.9 dB inside with 32 cells,
    exact with 128). The material is built for the lowest of all cameras;
    :func:`set_exact_cells` sets each camera's own count before its render."""
    texel = uv_measure.texel_size(obj.data, image)
    travel = options.height_scale / math.tan(math.radians(elevation)) / texel
    need = math.ceil(math.sqrt(2.0) * travel) + 2
    return int(min(max(int(options.steps), need), MAX_CELLS))


#: The least search step (cells) that auto turns the search on for: below it the search saves little.
MIN_SEARCH_CELLS = 2


def pixel_width(options):
    """Object units one pixel spans across the view at the cameras' look-at point (all cameras
    stand at one distance, with LENS_MM over SENSOR_MM)."""
    distance = VIEW[options.surface][3]
    return distance * SENSOR_MM / LENS_MM / options.resolution


#: Rays of the probe that auto's search step must keep on their hits (core.exact.choose_search).
SEARCH_PROBE_RAYS = 4096


def largest_search_cells(obj, image, options):
    """Half the texels one pixel spans (auto's first search step), 0 under MIN_SEARCH_CELLS: on
    the comparison's 256 and 512 px maps at 160 px a pixel spans under 4 texels, so auto is off."""
    cells = int(pixel_width(options) / uv_measure.texel_size(obj.data, image) / 2.0)
    return cells if cells >= MIN_SEARCH_CELLS else 0


def exact_search_cells(obj, image, options, elevation, channel=None):
    """EXACT's search step in cells (0: no search): ``--exact-search`` as given, or with auto
    :func:`largest_search_cells`, halved until a probe of SEARCH_PROBE_RAYS rays at ``elevation``
    (random places and headings on the Displace plane's own triangles) lands within a pixel's
    texels of the plain walk's hit on all but core.exact.SEARCH_TOLERANCE of them
    (core.exact.choose_search): a map of thin tall walls gets no search, relief without them
    keeps half a pixel's texels per step."""
    if options.exact_search >= 0:
        return int(options.exact_search)
    largest = largest_search_cells(obj, image, options)
    if not largest:
        return 0
    height, _ = bk_images.height_of_image(image, channel=channel)
    return core_exact.probe_search(height, options.height_scale, options.midlevel, options.wrap.lower(),
                                   uv_measure.uv_size(obj.data), elevation, exact_cells(obj, image, options, elevation),
                                   largest, MIN_SEARCH_CELLS, rays=SEARCH_PROBE_RAYS)


def exact_march_counts(obj, image, options, elevation, per_step):
    """``(steps, search_steps)`` of EXACT for rays ``elevation`` degrees above the surface with a
    search step of ``per_step`` cells (0: none)."""
    steps = exact_cells(obj, image, options, elevation)
    # at least the search steps that leave the walk within MAX_CELLS (walk_cells adds 3)
    return steps, (max(-(-steps // per_step), -(-steps // (MAX_CELLS - 3))) if per_step else 0)


def set_exact_cells(cs, options, angle):
    """Set the EXACT material's cell count (its groups' unlinked Steps, a constant for
    Cycles) to what the camera at ``angle`` needs, and with a search its Search Steps and
    Walk Cells; returns the cells (None without EXACT). Unrolled groups (Blender 4.x) keep
    the counts they were built with for the lowest camera: their loops are that long."""
    obj = cs.objects.get("exact")
    if obj is None or obj.active_material is None:
        return None
    image = cs.height_image or cs.hybrid_image
    cells, search = exact_march_counts(obj, image, options, lowest_elevation(cs, options, angle), cs.exact_search)
    for node in obj.active_material.node_tree.nodes:
        tree = getattr(node, "node_tree", None)
        if tree is None or tree.get("bumpkit_technique") != "EXACT" or "Steps" not in node.inputs:
            continue
        if "Search Steps" in node.inputs:
            if tree.get("bumpkit_loop") != "REPEAT":
                continue
            node.inputs["Search Steps"].default_value = search
            node.inputs["Walk Cells"].default_value = walk_cells(cells, search)
        node.inputs["Steps"].default_value = cells
    return cells


def _build(cs, obj, technique, options, name):
    """The comparison's one call of ``materials.build_material``: the spec of ``technique``."""
    row = techniques.get(technique)
    # Techniques without self-shadowing (CONE) run unshadowed rather than not at all.
    # The scene's sun is the shadows' light: the material follows it (direction, angle, strength) by drivers.
    # Emission shading has no light: the sun disc and the world's occlusion (weights on the light) are off there.
    lit = options.shading != "EMISSION"
    mode = options.shadow if row.uses("shadow") and (lit or options.shadow != "DISC") else "NONE"
    shadow = Shadow(mode, steps=options.shadow_steps, direction=tuple(Vector(SUN_DIRECTION).normalized()),
                    light=cs.sun)
    lighting = Lighting(occlusion=options.occlusion if row.marches and lit else "NONE", bounce=options.relief_light)
    steps, search = options.steps, 0
    if row.id == "EXACT":
        lowest = min(lowest_elevation(cs, options, a) for a in options.angles)
        image = cs.height_image or cs.hybrid_image
        channel = HYBRID_HEIGHT_CHANNEL.get(options.hybrid) if cs.height_image is None else None
        cs.exact_search = exact_search_cells(obj, image, options, lowest, channel)
        steps, search = exact_march_counts(obj, image, options, lowest, cs.exact_search)
    march = March(steps=steps, min_steps=options.min_steps, refine_steps=options.refine_steps, search_steps=search)
    height, normal = cs.height_image, NormalSource()
    if cs.hybrid_image is not None and row.uses("hybrid_image"):
        # The one texture: the marching techniques read the hybrid's height and shade with its normal.
        height, normal = None, NormalSource(hybrid_image=cs.hybrid_image, hybrid_channel=options.hybrid)
    spec = MaterialSpec(row.id, height, height_scale=options.height_scale, midlevel=options.midlevel,
                        color_image=cs.color_image, wrap=options.wrap, march=march, shadow=shadow, name=name,
                        normal=normal, dicing_rate=options.dicing_rate, lighting=lighting)
    return materials.build_material(obj, spec)


def _add_lights(cs, options):
    """One sun and one world; ``lighting`` switches either off (hidden sun, black world)."""
    scene = cs.scene
    sun_data = bpy.data.lights.new("BumpKit Compare Sun", "SUN")
    sun_data.energy = SUN_ENERGY
    sun = bpy.data.objects.new("BumpKit Compare Sun", sun_data)
    sun.rotation_euler = Vector(SUN_DIRECTION).normalized().to_track_quat("Z", "Y").to_euler()
    sun.hide_render = options.lighting == "WORLD"
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("BumpKit Compare World")
    if world.node_tree is None:  # before 5.0 a new world has no node tree until asked
        world.use_nodes = True
    bg = next(n for n in world.node_tree.nodes if n.bl_idname == "ShaderNodeBackground")
    bg.inputs["Color"].default_value = (WORLD_GREY, WORLD_GREY, WORLD_GREY, 1.0)
    bg.inputs["Strength"].default_value = 0.0 if options.lighting == "SUN" else 1.0
    scene.world = world
    cs.sun, cs.world = sun, world


def _add_cameras(cs, options):
    """One camera per angle, all aimed at the same point."""
    target, normal, toward, distance = VIEW[options.surface]
    for angle in options.angles:
        cam_data = bpy.data.cameras.new(f"BumpKit Compare Camera {angle_label(angle)}")
        cam_data.lens = LENS_MM
        cam_data.sensor_width = SENSOR_MM
        cam_data.clip_start = 0.01
        cam_data.clip_end = 100.0
        cam = bpy.data.objects.new(cam_data.name, cam_data)
        cam.matrix_world = camera_matrix(target, normal, toward, angle, distance)
        cs.scene.collection.objects.link(cam)
        cs.cameras[angle] = cam


def _copy_surface(surface, scene, name):
    obj = surface.copy()
    obj.data = surface.data.copy()
    obj.name = name
    obj.data.name = name
    obj.data.materials.clear()
    scene.collection.objects.link(obj)
    return obj


def _height_texture_extension(options):
    return "EXTEND" if options.wrap == "CLAMP" else "REPEAT"


def _cycles_displacement(cs, obj, options):
    """A flat-colour material plus true displacement (Cycles: Displacement Only)."""
    mat = _build(cs, obj, "flat", options, f"BumpKit Compare {CYCLES_DISPLACEMENT}")
    tree = mat.node_tree
    out = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.is_active_output)
    uv = tree.nodes.new("ShaderNodeUVMap")
    uv.uv_map = obj.data.uv_layers.active.name
    tex = tree.nodes.new("ShaderNodeTexImage")
    tex.image = cs.height_image
    tex.interpolation = "Linear"
    tex.extension = _height_texture_extension(options)
    tree.links.new(uv.outputs["UV"], tex.inputs["Vector"])
    disp = tree.nodes.new("ShaderNodeDisplacement")
    disp.space = "OBJECT"
    disp.inputs["Midlevel"].default_value = options.midlevel
    disp.inputs["Scale"].default_value = options.height_scale
    tree.links.new(tex.outputs["Color"], disp.inputs["Height"])
    tree.links.new(disp.outputs["Displacement"], out.inputs["Displacement"])
    mat.displacement_method = "DISPLACEMENT"
    return mat


def _add_references(cs, options, levels, quads=None):
    """The Displace-modifier ground truth and (Cycles) the material-displacement reference: the
    surface cut into ``quads`` (one per texel, :func:`texel_quads`) where given, else simple
    subdivided ``levels`` times."""
    scene, surface = cs.scene, cs.surface
    if quads == (2 ** levels, 2 ** levels):
        quads = None  # the same quads, simple-subdivided when the render evaluates them
    t0 = time.perf_counter()
    gt = materials.add_displace_copy(surface, cs.height_image, height_scale=options.height_scale,
                                     midlevel=options.midlevel, subdivisions=levels, quads=quads)
    for coll in list(gt.users_collection):
        coll.objects.unlink(gt)
    scene.collection.objects.link(gt)
    gt.modifiers["BumpKit Displace"].texture.extension = _height_texture_extension(options)
    _build(cs, gt, "flat", options, "BumpKit Compare displace")
    cs.build_seconds[GROUND_TRUTH] = time.perf_counter() - t0
    cs.objects[GROUND_TRUTH] = gt
    if "cycles" in options.engines and options.cycles_displacement:
        t0 = time.perf_counter()
        obj = _copy_surface(surface, scene, f"BumpKit Compare {CYCLES_DISPLACEMENT}")
        if quads is not None:
            flat = obj.data
            obj.data = quad_grid(flat, quads, obj.name)
            bpy.data.meshes.remove(flat)
        else:
            mod = obj.modifiers.new("BumpKit fine subdivision", "SUBSURF")
            mod.subdivision_type = "SIMPLE"
            mod.levels = mod.render_levels = levels
            mod.uv_smooth = "NONE"
        _cycles_displacement(cs, obj, options)
        cs.objects[CYCLES_DISPLACEMENT] = obj
        cs.build_seconds[CYCLES_DISPLACEMENT] = time.perf_counter() - t0
    for name in REFERENCES:
        obj = cs.objects.get(name)
        if obj is None:
            continue
        if reference_shading(options) == "FLAT":
            obj.data.shade_flat()
        else:
            obj.data.shade_smooth()
        # Shadow rays off: the reference casts no shadow, onto itself either (sun and world alike).
        obj.visible_shadow = bool(options.reference_shadows)


def _add_techniques(cs, options):
    """One surface copy per technique; a documented refusal (BumpKitError) is recorded, anything else raises."""
    for tech in options.techniques:
        obj = _copy_surface(cs.surface, cs.scene, f"BumpKit Compare {tech}")
        t0 = time.perf_counter()
        try:
            _build(cs, obj, tech, options, f"BumpKit Compare {tech}")
        except BumpKitError as exc:
            cs.unavailable[tech] = str(exc)
            bpy.data.objects.remove(obj)
            continue
        cs.build_seconds[tech] = time.perf_counter() - t0
        cs.objects[tech] = obj


def load_color(options):
    """The colour texture: ``color_path`` (colour managed), or the UV checker of :func:`sheets.uv_checker`."""
    if options.color_path:
        return bk_images.load_image(options.color_path, non_color=False, check_existing=False)
    name, n = "BumpKit Compare UV Checker", 1
    while name in bpy.data.images:  # a kept comparison scene's checker stays the user's
        name, n = f"BumpKit Compare UV Checker {n}", n + 1
    return bk_images.array_to_image(name, sheets.uv_checker(), non_color=False)


def build_scene(options):
    """Build the comparison scene (a new bpy scene) for ``options``; returns a CompareScene.

    Raises BumpKitError when an image cannot be loaded; a technique whose
    material refuses the options (BumpKitError from ``build_material``) is
    recorded in ``unavailable`` (technique -> reason) and not rendered; any
    other failure propagates.
    """
    scene = bpy.data.scenes.new("BumpKit Compare")
    height_image = bk_images.load_image(options.height_path, non_color=True, check_existing=False,
                                        alpha_mode="CHANNEL_PACKED" if options.hybrid == "ALPHA" else None)
    w, h = height_image.size
    if w == 0 or h == 0:
        raise ImageReadError(f"{options.height_path}: Blender cannot read its pixels")
    hybrid_image = None
    if options.hybrid:
        # The references (Displace modifier, material displacement) read a plain image of its height.
        hybrid_image = height_image
        height_image = material_sources.hybrid_height_image(hybrid_image, HYBRID_HEIGHT_CHANNEL[options.hybrid])
    elif image_channels(options.height_path) in (2, 4):
        # A height map with alpha: every render reads a plain float image of its height (the
        # luminance, alpha left out, conventions.md); the Displace modifier's image texture would
        # fold the alpha into its intensity (31 dB from every other render on a map with holes).
        height_image = material_sources.hybrid_height_image(height_image, None)
    color_image = load_color(options)
    if tuple(color_image.size) == (0, 0):
        raise ImageReadError(f"{options.color_path}: Blender cannot read its pixels (colour image)")
    mesh = surface_mesh(options.surface, options.uv_scale, f"BumpKit Compare {options.surface}")
    surface = bpy.data.objects.new(f"BumpKit Compare {options.surface}", mesh)
    cs = CompareScene(scene=scene, height_image=height_image, color_image=color_image, surface=surface,
                      hybrid_image=hybrid_image)
    _add_lights(cs, options)
    _add_cameras(cs, options)
    # One quad per height texel on the plane, the surface EXACT intersects (vertices on the texel
    # corners at any size and whole-texel tiling); elsewhere at least one quad per texel (the
    # interactive default caps the level; the reference must not).
    _add_references(cs, options, subdivision_levels(mesh, max(w, h)),
                    texel_quads(mesh, (w, h)) if options.surface == "plane" else None)
    _add_techniques(cs, options)
    if options.shading == "EMISSION":
        for obj in cs.objects.values():
            for mat in obj.data.materials:
                emission_only(mat)
    cs.vertices = evaluated_vertices(scene, cs.objects)
    span = bk_images.height_range(height_image)
    note = None if span is None else range_note(*span, options.height_scale, options.midlevel)
    if note:
        cs.notes.append(note[0].upper() + note[1:] + ".")
    if "exact" in options.techniques and GROUND_TRUTH in cs.objects:
        share = other_diagonal_share(scene, cs.objects[GROUND_TRUTH])
        if share > 0.0:
            cs.notes.append(f"EXACT: Blender splits {100.0 * share:.1f} % of the Displace plane's quads on their "
                            "other diagonal (where the first diagonal's two triangles face more than 90 degrees "
                            "apart, core/exact.Grid.flips); EXACT splits the same cells the same way.")
    if "exact" in cs.objects and cs.exact_search:
        how = "auto: the largest step from half a pixel's texels that a probe at the lowest camera kept on its " \
              "hits" if options.exact_search < 0 else "--exact-search"
        cs.notes.append(f"EXACT: searched its descent every {cs.exact_search} cells before walking the cells "
                        f"({how}; core/exact.search_start); a feature thinner than that along a ray can be missed.")
    return cs


def other_diagonal_share(scene, obj):
    """The share of ``obj``'s evaluated quads that Blender tessellates on the diagonal from their
    second corner to their fourth (not the first to the third)."""
    with bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0]):
        mesh = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
        tris = mesh.loop_triangles
        n = len(tris)
        if n == 0:
            return 0.0
        loops = np.empty(3 * n, np.int64)
        tris.foreach_get("loops", loops)
        poly = np.empty(n, np.int64)
        tris.foreach_get("polygon_index", poly)
        starts = np.empty(len(mesh.polygons), np.int64)
        mesh.polygons.foreach_get("loop_start", starts)
        totals = np.empty(len(mesh.polygons), np.int64)
        mesh.polygons.foreach_get("loop_total", totals)
    rel = loops.reshape(n, 3) - starts[poly][:, None]
    quad = totals[poly] == 4
    other = quad & ~(np.any(rel == 0, axis=1) & np.any(rel == 2, axis=1))
    quads = int(np.count_nonzero(totals == 4))
    return 0.0 if quads == 0 else len(np.unique(poly[other])) / quads


def evaluated_vertices(scene, objects):
    """Vertex count of each object's evaluated mesh (modifiers at render levels)."""
    out = {}
    with bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0]):
        depsgraph = bpy.context.evaluated_depsgraph_get()
        for tech, obj in objects.items():
            out[tech] = len(obj.evaluated_get(depsgraph).data.vertices)
    return out
