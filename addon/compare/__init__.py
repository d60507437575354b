# SPDX-License-Identifier: GPL-3.0-or-later
"""Comparison renders of every technique against Blender's Displace modifier.

One height map and one height scale ``H`` / midlevel ``m`` (docs/conventions.md)
drive every technique's material and the ground truth (the surface
subdivided to at least one quad per height texel with a Displace modifier,
strength H, mid_level m). Cycles' material displacement (Displacement Only,
fine subdivision) is a second reference, row ``cycles_displacement``.

The package, in the order a comparison runs:

- ``options``: :class:`CompareOptions` and its ``check()``, output names,
  the checks of both image inputs (before anything renders);
- ``scene``: the scene (a new bpy scene, removed again afterwards with
  everything it created): one surface copy per technique, one camera per
  view angle, one sun and one world (``lighting``), the references (their
  shadow rays and face shading as asked);
- ``render``: deterministic render settings and the render loop;
- ``scoring``: PSNR, SSIM, RMSE, overall and inside the outlines;
- ``report``: ``metrics.json``, ``metrics.md``, the sheets (composed by
  ``core.sheets``), and the partial names that make the outputs one set;
- ``labels``: sheet text drawn with Blender's font.

Entry points: :func:`run_comparison` (the command line and the operator)
and :func:`iter_comparison`, the same work as a generator of
``(fraction, message)`` steps, one render each, for a progress bar; closing
it early, an error, or an :class:`~addon.core.errors.Interrupted` cleans up
like finishing does and leaves no output under a final name.

Outputs in the folder (never replaced without ``overwrite``):
``{engine}_{angle}_{technique}.png`` per render, ``contact_sheet.png``,
``error_sheet.png``, ``metrics.json``, ``metrics.md``. ``metrics.json`` is
``{"heightmap", "height_scale", "midlevel", "resolution", "samples",
"results": [...]}`` with one result per render (``RESULT_KEYS``). PSNR of
identical images is written as the string ``"inf"``; a score with no
pixels to score (nothing inside) is ``null``. ``peak_memory_mb`` is the
peak resident memory of the process during that render (Linux ``VmHWM``
after resetting it), ``null`` where the system cannot measure it.
"""

import os
import sys

from ..core.errors import Interrupted
from ..core.sheets import ERROR_SCALE, error_colors
from . import labels, render, report, scene as _scene, scoring
from .options import (CYCLES_DISPLACEMENT, DEFAULT_ANGLES, ENGINES, GROUND_TRUTH, LIGHTINGS, OUTPUT_FILES,
                      REFERENCE_SHADINGS, RESULT_KEYS, SHADINGS, SHADOWS, SURFACES, TECHNIQUES, WRAPS,
                      CompareOptions, angle_label, check_inputs, check_outputs, columns, command_line,
                      planned_outputs, render_name)
from .render import read_rgba
from .report import CompareResult
from .scene import build_scene, camera_matrix, subdivision_levels

__all__ = [
    "CYCLES_DISPLACEMENT", "DEFAULT_ANGLES", "ENGINES", "ERROR_SCALE", "GROUND_TRUTH", "LIGHTINGS",
    "OUTPUT_FILES", "REFERENCE_SHADINGS", "RESULT_KEYS", "SHADINGS", "SHADOWS", "SURFACES", "TECHNIQUES",
    "WRAPS", "CompareOptions", "CompareResult", "angle_label", "build_scene", "camera_matrix",
    "check_inputs", "check_outputs", "columns", "command_line", "error_colors", "iter_comparison",
    "labels", "planned_outputs", "read_rgba", "render", "render_name", "report", "run_comparison",
    "scoring", "stderr_progress", "subdivision_levels",
]


def _say(options, message):
    if options.progress is not None:
        options.progress(message)


def _scene_and_renders(options, staging):
    """Generator: the scene and every render; returns (rows, pixels, the Displace plane's second-seed
    renders, (build, startup, unavailable, floors, notes))."""
    before = _scene.snapshot()
    try:
        yield 0.0, "building the scene"
        cs = _scene.build_scene(options)
        for tech, why in cs.unavailable.items():
            yield 0.05, f"technique {tech} unavailable: {why}"
        rows, pixels, startup, again = yield from render.iter_renders(cs, options, staging)
        floors = scoring.noise_floors(pixels, again)
        return rows, pixels, again, (dict(cs.build_seconds), startup, dict(cs.unavailable), floors, list(cs.notes))
    finally:
        if not options.keep_scene:
            with report.signals_deferred():
                _scene.remove_created(before)


def iter_comparison(options, command=None):
    """Generator: the whole comparison in steps of one render, yielding ``(fraction, message)``.

    Its return value (``StopIteration.value``, or the value of
    ``yield from``) is the :class:`CompareResult`. Every input is checked
    before the scene is built. Renders, sheets and metrics are written under
    partial names and renamed into place together at the end; closing the
    generator early, an error or an interrupt removes the comparison scene
    and every partial file, and leaves the folder as it was.
    """
    check_inputs(options)
    made_folder = not os.path.isdir(options.out_dir)
    os.makedirs(options.out_dir, exist_ok=True)
    leftovers = report.remove_leftovers(options.out_dir)
    if leftovers:
        yield 0.0, f"removed {len(leftovers)} partial file(s) that a stopped comparison left in {options.out_dir}"
    staging = report.Staging(options.out_dir)
    finished = False
    try:
        rows, pixels, again, info = yield from _scene_and_renders(options, staging)
        yield 0.92, "scoring and writing the sheets"
        scoring.score(rows, pixels, again)
        result = report.write_results(options, staging, rows, pixels, scoring.errors(pixels), info,
                                      command or command_line(options), labels.text_image)
        finished = True
        return result
    except Interrupted:
        rendered = len(staging.existing())
        _say(options, f"interrupted after {rendered} render(s); the comparison scene was removed, "
                      f"the partial files too: nothing new under {options.out_dir}")
        raise
    finally:
        if not finished:
            staging.discard()
            if made_folder and not os.listdir(options.out_dir):
                os.rmdir(options.out_dir)  # the folder this run made goes too


def run_comparison(options, command=None):
    """Build, render, score and write everything; returns a CompareResult.

    The comparison happens in a new scene; everything it creates in
    ``bpy.data`` is removed at the end (unless ``keep_scene``), so the
    user's file is left as it was. Progress messages go to
    ``options.progress``.
    """
    steps = iter_comparison(options, command)
    try:
        while True:
            try:
                _fraction, message = next(steps)
            except StopIteration as stop:
                return stop.value
            try:
                _say(options, message)
            except Interrupted as exc:
                # Stopped between two steps: the comparison cleans up, says so and raises it again.
                steps.throw(exc)
                raise
    finally:
        steps.close()


def stderr_progress(message):
    print(f"bumpkit compare: {message}", file=sys.stderr, flush=True)
