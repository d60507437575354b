# SPDX-License-Identifier: GPL-3.0-or-later
"""One render in a fresh process, for bench_scale.py and bench_eevee.py.

``python bench/scale_driver.py prep CONFIG_JSON`` writes a height map of the
requested size (brick-like relief plus noise, generated here), bakes the
distance atlas and cone map the requested techniques need, and saves it all
into one .blend, so that no render process pays for (or counts the memory
of) a bake.

``python bench/scale_driver.py render CONFIG_JSON`` opens that .blend, builds
exactly one object (the Displace-modifier plane, or the 2 x 2 plane with one
technique's material), renders it and prints one JSON line (prefix
``RESULT``) with the render seconds and the process's peak memory.

The scene: a 2 x 2 plane with UV tiling ``tiling`` (UVs 0..tiling), a camera
45 degrees above it (tests/support/parallax_harness.build_plane_scene), a sun
and a grey world, lit Principled shading, transparent film.

Every call of the material builder and of the Displace copy is in
:func:`build_object`.
"""

import json
import math
import os
import resource
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests", "support"))
import common  # noqa: E402,F401  (paths)

import bpy  # noqa: E402
import numpy as np  # noqa: E402
from mathutils import Vector  # noqa: E402

import parallax_harness as ph  # noqa: E402
from addon import techniques  # noqa: E402
from addon.blender import materials  # noqa: E402
from addon.blender.images import load_image  # noqa: E402
from addon.io.distance_maps import ensure_cone_map, ensure_distance_atlas  # noqa: E402
from addon.io.imageio import write_image  # noqa: E402
from addon.blender import osl  # noqa: E402
from addon.spec import March, MaterialSpec  # noqa: E402

GEOMETRY = "DISPLACE_MODIFIER"
HEIGHT_NAME = "bench_height"
SUN_DIRECTION = (0.4, -0.3, 0.87)   # toward the light


# ---------------------------------------------------------------------------
# height maps (generated, tileable)
# ---------------------------------------------------------------------------
def _periodic_noise(n, cells, rng):
    """(n, n) float64 bilinear value noise on a ``cells`` x ``cells`` periodic grid, in [0, 1]."""
    grid = rng.random((cells, cells))
    x = np.arange(n) * (cells / n)
    i0 = np.floor(x).astype(np.int64)
    f = x - i0
    i1 = (i0 + 1) % cells
    rows = grid[i0][:, i0] * (1 - f)[None, :] + grid[i0][:, i1] * f[None, :]
    rows1 = grid[i1][:, i0] * (1 - f)[None, :] + grid[i1][:, i1] * f[None, :]
    return rows * (1 - f)[:, None] + rows1 * f[:, None]


def brick_height(n, seed=7):
    """A tileable brick-like (n, n) float32 height in [0, 1]: 8 courses of 4 bricks, bevelled mortar, noise.

    The same bricks at every size (in UV units); larger maps add finer noise.
    """
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float64) / n      # UV units, rows top-down
    course = np.floor(yy * 8)
    xs = xx * 4 + 0.5 * (course % 2)
    col = np.floor(xs) % 4
    # Distance to the nearest joint, in UV units; mortar 1/128 wide, bevel 1/128.
    dy = np.minimum(yy * 8 - course, 1 - (yy * 8 - course)) / 8
    dx = np.minimum(xs - np.floor(xs), 1 - (xs - np.floor(xs))) / 4
    d = np.minimum(dx, dy)
    bevel = np.clip((d - 1 / 256) * 128, 0.0, 1.0)
    tops = rng.uniform(0.78, 1.0, size=(8, 4))[course.astype(np.int64), col.astype(np.int64)]
    noise = np.zeros((n, n))
    octaves = [c for c in (8, 32, 128, 512, 1024) if c <= n // 2]
    for k, cells in enumerate(octaves):
        noise += _periodic_noise(n, cells, rng) * 0.5 ** k
    noise /= sum(0.5 ** k for k in range(len(octaves)))
    h = 0.12 + bevel * (tops - 0.12 - 0.1 * noise) + 0.05 * noise
    return np.clip(h, 0.0, 1.0).astype(np.float32)


def prep(cfg):
    """Height map file + baked maps in one .blend (``cfg['blend']``)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    size = int(cfg["size"])
    path = os.path.join(cfg["folder"], f"height_{size}.png")
    write_image(path, brick_height(size), bits=16, overwrite=True)
    image = load_image(path, non_color=True, check_existing=False)
    image.name = HEIGHT_NAME
    image.pack()
    rows = [techniques.get(t) for t in cfg["techniques"]]
    t0 = time.perf_counter()
    if any(r.needs_distance_map for r in rows):
        ensure_distance_atlas(image, slices=16, wrap="repeat")
    if any(r.needs_cone_map for r in rows):
        ensure_cone_map(image, radius=materials.CONE_RADIUS, wrap="repeat")
    bake = time.perf_counter() - t0
    for img in bpy.data.images:     # no user yet: kept in the file only with a fake user
        img.use_fake_user = True
    bpy.ops.wm.save_as_mainfile(filepath=cfg["blend"], compress=False)
    return {"bake_seconds": bake}


# ---------------------------------------------------------------------------
# one object, one render
# ---------------------------------------------------------------------------
def displace_levels(size, tiling):
    """Simple-subdivision levels for one quad per texel of the tiled map on the single-quad plane."""
    return max(0, math.ceil(math.log2(size * tiling) - 1e-9))


def build_object(cfg, plane, image):
    """The one object to render: (object, material). Every builder call of the benchmarks is here.

    ``cfg['march_engine']`` (default the spec's) is the March engine: NODES, OSL or AUTO;
    OSL switches the scene to Cycles' OSL shading system on the CPU first.
    """
    technique = cfg["technique"]
    height_scale, midlevel = float(cfg["height_scale"]), float(cfg["midlevel"])
    if technique == GEOMETRY:
        obj = materials.add_displace_copy(plane, image, height_scale=height_scale, midlevel=midlevel,
                                          subdivisions=displace_levels(image.size[0], cfg["tiling"]))
        mat = materials.build_material(obj, MaterialSpec("FLAT", image, height_scale=height_scale,
                                                         midlevel=midlevel))
        plane.hide_render = True
        return obj, mat
    row = techniques.get(technique)
    if row.family == techniques.GEOMETRY:  # DISPLACE_ADAPTIVE: Cycles dices the plane at render time
        spec = MaterialSpec(technique, image, height_scale=height_scale, midlevel=midlevel,
                            dicing_rate=float(cfg.get("dicing_rate", 1.0)))
        return plane, materials.build_material(plane, spec)
    engine = cfg.get("march_engine") or March().engine
    if not row.uses("engine"):
        engine = "NODES"
    if cfg.get("scene_osl"):
        osl.enable_osl(bpy.context.scene)
    march = March(steps=int(cfg["steps"]), min_steps=int(cfg["min_steps"]),
                  refine_steps=int(cfg["refine_steps"]), engine=engine)
    spec = MaterialSpec(technique, image, height_scale=height_scale, midlevel=midlevel, march=march)
    return plane, materials.build_material(plane, spec)


def _images_of(tree, seen):
    for node in tree.nodes:
        if node.bl_idname == "ShaderNodeGroup" and node.node_tree is not None and node.node_tree.name not in seen:
            seen.add(node.node_tree.name)
            yield from _images_of(node.node_tree, seen)
        image = getattr(node, "image", None)
        if image is not None:
            yield image


def texture_bytes(obj, mat):
    """{image name: bytes of its pixel buffer} for the data images ``obj`` needs (colour image left out).

    Bytes = width x height x channels x (4 for float buffers, 1 for byte buffers),
    which is what Blender holds and what a renderer uploads at full precision.
    """
    images = {img.name: img for img in _images_of(mat.node_tree, set())}
    for mod in obj.modifiers:
        tex = getattr(mod, "texture", None)
        if tex is not None and getattr(tex, "image", None) is not None:
            images[tex.image.name] = tex.image
    images.pop(materials.GRID_NAME, None)
    return {name: int(img.size[0] * img.size[1] * img.channels * (4 if img.is_float else 1))
            for name, img in images.items()}


def _lights(scene):
    sun_data = bpy.data.lights.new("bench sun", "SUN")
    sun_data.energy = 3.0
    sun = bpy.data.objects.new("bench sun", sun_data)
    sun.rotation_euler = Vector(SUN_DIRECTION).normalized().to_track_quat("Z", "Y").to_euler()
    scene.collection.objects.link(sun)
    for node in scene.world.node_tree.nodes:
        if node.bl_idname == "ShaderNodeBackground":
            node.inputs["Color"].default_value = (0.25, 0.25, 0.25, 1.0)
            node.inputs["Strength"].default_value = 1.0


def _engine(scene, cfg):
    res = cfg["resolution"]
    scene.render.resolution_x, scene.render.resolution_y = (res, res) if isinstance(res, int) else res
    scene.render.use_persistent_data = False
    if cfg["engine"] == "CYCLES":
        scene.render.engine = "CYCLES"
        cy = scene.cycles
        cy.device = "CPU"
        cy.samples = int(cfg["samples"])
        cy.seed = 0
        cy.use_adaptive_sampling = False
        cy.use_denoising = False
        cy.max_bounces = 4
        cy.time_limit = 0.0
    else:
        scene.render.engine = ph.eevee_engine()
        scene.eevee.taa_render_samples = int(cfg["samples"])
        if hasattr(scene.eevee, "use_raytracing"):
            scene.eevee.use_raytracing = False


def _reset_peak():
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")


def _vm_hwm_mb():
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmHWM in /proc/self/status")


def _render(scene, path, cpu=None):
    """Wall seconds of one render; its CPU seconds (all threads) appended to ``cpu`` when given."""
    scene.render.filepath = path
    c0 = time.process_time()
    t0 = time.perf_counter()
    result = bpy.ops.render.render(write_still=True)
    seconds = time.perf_counter() - t0
    if cpu is not None:
        cpu.append(time.process_time() - c0)
    if "FINISHED" not in result or not os.path.isfile(path):
        raise RuntimeError(f"render failed: no {path}")
    return seconds


def render(cfg):
    """Build one object, render (warm-up, then ``repeat`` timed renders); the measurements as a dict."""
    bpy.ops.wm.open_mainfile(filepath=cfg["blend"], load_ui=False, use_scripts=False)
    image = bpy.data.images[HEIGHT_NAME]
    ps = ph.build_plane_scene(45.0, azimuth_deg=20.0, resolution=(8, 8), uv_repeat=(cfg["tiling"],) * 2)
    scene = ps.scene
    _lights(scene)
    _engine(scene, cfg)
    out = {}
    stem = os.path.join(cfg["folder"], f"{cfg['engine'].lower()}_{cfg['technique'].lower()}_{cfg['size']}"
                                       f"_x{cfg['tiling']}")
    if cfg["engine"] != "CYCLES":
        # Eevee's own start-up (engine shaders, GL context, world) is kept out of the
        # technique's first render: one render with the plane hidden.
        ps.plane.hide_render = True
        out["startup_seconds"] = _render(scene, stem + "_startup.png")
        import gpu  # available once Eevee has made its GL context

        out["gpu"] = f"{gpu.platform.vendor_get()} {gpu.platform.renderer_get()}"
        ps.plane.hide_render = False
    t0 = time.perf_counter()
    obj, mat = build_object(cfg, ps.plane, image)
    out["build_seconds"] = time.perf_counter() - t0
    _engine(scene, cfg)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    out["vertices"] = len(obj.evaluated_get(depsgraph).data.vertices)
    out["texture_bytes"] = texture_bytes(obj, mat)
    _reset_peak()
    out["before_render_mb"] = _vm_hwm_mb()
    out["first_render_seconds"] = _render(scene, stem + "_first.png")
    cpu = []
    times = [_render(scene, stem + f"_{i}.png", cpu) for i in range(int(cfg["repeat"]))]
    out["render_seconds"] = min(times)
    out["render_times"] = times
    out["render_cpu_seconds"] = min(cpu)
    out["render_peak_mb"] = _vm_hwm_mb()
    out["process_peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    out["image"] = stem + f"_{int(cfg['repeat']) - 1}.png"
    return out


def main(argv):
    mode, cfg = argv[0], json.loads(argv[1])
    result = prep(cfg) if mode == "prep" else render(cfg)
    print("RESULT " + json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
