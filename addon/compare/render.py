# SPDX-License-Identifier: GPL-3.0-or-later
"""Render settings and the render loop of the comparison.

Renders are deterministic: fixed seed, no animated seed, no adaptive
sampling, no denoiser, Standard view transform, fixed resolution, film
transparent (alpha gives the coverage mask of the metrics). Each render is
written under a partial name (``report.Staging``) and read back.
"""

import os
import time

import bpy
import numpy as np

from ..core.errors import BumpKitError
from ..io import imageio
from .options import GROUND_TRUTH, angle_label, columns, render_name
from .report import signals_deferred
from .scene import set_exact_cells


def eevee_engine_id():
    """'BLENDER_EEVEE_NEXT' on 4.2-4.5, 'BLENDER_EEVEE' on 5.0."""
    items = [e.identifier for e in bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items]
    return "BLENDER_EEVEE_NEXT" if "BLENDER_EEVEE_NEXT" in items else "BLENDER_EEVEE"


def standard_film(scene, width, height):
    """``width`` x ``height`` pixels at 100 %, transparent film (alpha = coverage) and
    the Standard view transform with no look, exposure 0 and gamma 1."""
    r = scene.render
    r.resolution_x = int(width)
    r.resolution_y = int(height)
    r.resolution_percentage = 100
    r.film_transparent = True
    vs = scene.view_settings
    vs.view_transform = "Standard"
    vs.look = "None"
    vs.exposure = 0.0
    vs.gamma = 1.0


def exact_cycles(scene):
    """Cycles for exactness renders: CPU, one sample through a 0.01 px box filter
    (within about 0.05 px of the pixel centres), no adaptive sampling, no denoiser,
    no bounces."""
    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.device = "CPU"
    cy.samples = 1
    cy.use_adaptive_sampling = False
    cy.use_denoising = False
    cy.pixel_filter_type = "BOX"
    cy.filter_width = 0.01
    cy.max_bounces = 0


def configure_render(scene, engine, resolution, samples):
    """Deterministic, small, transparent renders to 8-bit RGBA PNG."""
    standard_film(scene, resolution, resolution)
    r = scene.render
    r.use_persistent_data = False
    r.image_settings.file_format = "PNG"
    r.image_settings.color_mode = "RGBA"
    r.image_settings.color_depth = "8"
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


def _reset_peak():
    """Reset the process's peak resident memory (Linux); False where the system cannot."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def _peak_mb():
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return None


def _show_only(cs, tech):
    for name, obj in cs.objects.items():
        obj.hide_render = name != tech


def render_one(cs, engine, angle, tech, path):
    """Render one technique at one angle to ``path``; returns (seconds, peak MB or None)."""
    scene = cs.scene
    scene.camera = cs.cameras[angle]
    _show_only(cs, tech)
    scene.render.filepath = path
    measured = _reset_peak()
    with signals_deferred():  # a stop request waits for the end of this render
        t0 = time.perf_counter()
        result = bpy.ops.render.render(write_still=True, scene=scene.name)
        seconds = time.perf_counter() - t0
    if "FINISHED" not in result or not os.path.isfile(path):
        raise BumpKitError(f"render of {tech} ({engine}, {angle} deg) failed: no {path}")
    return seconds, (_peak_mb() if measured else None)


def read_rgba(path):
    """A render as float ``(H, W, 4)`` in [0, 1], straight alpha (opaque where the file has none)."""
    data = imageio.read_image(path)
    px = data.pixels.astype(np.float64)
    px = px / (255.0 if data.bits == 8 else 65535.0) if not data.is_float else px
    if px.shape[2] == 3:
        px = np.concatenate([px, np.ones(px.shape[:2] + (1,))], axis=2)
    return px


def warm_up(cs, tech, angle, path):
    """Render once at 8 px (Eevee's process start-up) to the scratch ``path``; returns the seconds."""
    scene = cs.scene
    keep = scene.render.resolution_x, scene.render.resolution_y
    scene.render.resolution_x = scene.render.resolution_y = 8
    try:
        t0 = time.perf_counter()
        scene.camera = cs.cameras[angle]
        _show_only(cs, tech)
        scene.render.filepath = path
        with signals_deferred():
            bpy.ops.render.render(write_still=True, scene=scene.name)
        return time.perf_counter() - t0
    finally:
        scene.render.resolution_x, scene.render.resolution_y = keep
        if os.path.exists(path):
            os.unlink(path)


def iter_renders(cs, options, staging):
    """Generator: render every (engine, angle, technique), yielding ``(fraction, message)``.

    Each render goes to ``staging.path(final name)``. Returns (through
    ``StopIteration.value`` / ``yield from``) the rows, the pixels
    ``{(engine, angle, technique): (H, W, 4) float}``, the untimed
    start-up seconds and the Displace plane rendered once more with another
    seed (:data:`NOISE_SEED`, Cycles) ``{(engine, angle): (H, W, 4) float}``.

    That second render gives the noise floor (scoring.noise_floors: scored
    against the reference's own render, how far its sampling noise reaches;
    the timed renders share seed 0, so part of a technique's noise cancels
    against the reference's and it can score above the floor) and each
    technique's distance from the reference's seed-averaged render
    (scoring.from_mean), where that share no longer counts.
    """
    rows = []
    pixels = {}
    startup = {}
    again = {}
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
            startup["(eevee start-up)"] = warm_up(cs, todo[engine][0], options.angles[0],
                                                  staging.scratch("eevee-warm-up.png"))
        for angle in options.angles:
            for tech in todo[engine]:
                path = staging.path(render_name(engine, angle, tech))
                # Announce before rendering, so a progress display names the render under way.
                yield 0.05 + 0.85 * done / total, f"rendering {engine} {angle_label(angle)} deg {tech}"
                if tech == "exact":
                    set_exact_cells(cs, options, angle)  # the cells this camera's rays can cross
                seconds, peak = render_one(cs, engine, angle, tech, path)
                done += 1
                pixels[engine, angle, tech] = read_rgba(path)
                rows.append({"technique": tech, "engine": engine, "angle": angle,
                             "render_seconds": seconds, "peak_memory_mb": peak,
                             "vertices": cs.vertices.get(tech)})
                if tech == GROUND_TRUTH and engine == "cycles":
                    yield 0.05 + 0.85 * done / total, f"rendering {engine} {angle_label(angle)} deg {tech}, seed {NOISE_SEED}"
                    again[engine, angle] = second_seed(cs, engine, angle,
                                                       staging.scratch(f"noise-{engine}-{angle_label(angle)}.png"))
    return rows, pixels, startup, again


#: The seed of the Displace plane's second render (the noise floor); the timed renders use seed 0.
NOISE_SEED = 1


def second_seed(cs, engine, angle, path):
    """The Displace plane rendered with :data:`NOISE_SEED`: its pixels (the render is not kept)."""
    scene = cs.scene
    scene.cycles.seed = NOISE_SEED
    try:
        render_one(cs, engine, angle, GROUND_TRUTH, path)
        again = read_rgba(path)
    finally:
        scene.cycles.seed = 0
        if os.path.exists(path):
            os.unlink(path)
    return again
