# SPDX-License-Identifier: GPL-3.0-or-later
"""Long work with Blender's progress indicator and ESC to cancel.

The pattern: a *job* is a generator function ``job(context, **options)`` that
does its work in small steps and ``yield``s ``(fraction, message)`` after
each (fraction in [0, 1]). It ``return``s a list of ``(level, message)``
reports ('INFO', 'WARNING', 'ERROR'), the same lines the command line prints.
It raises ``BumpKitError`` for bad input. Clean-up belongs in ``try/finally``
inside the job: cancelling closes the generator, which runs the ``finally``.

``bumpkit.run_job`` runs a registered job:

- ``invoke`` (a button, F3): modal, driven by a window-manager timer; each
  tick runs steps for up to ``SLICE_SECONDS`` so the UI stays responsive,
  updates ``wm.progress_update`` and the status bar; ESC or right-click
  cancels, reports "Cancelled", and returns ``{'CANCELLED'}``.
- ``execute`` (scripts, background mode, redo): runs every step at once.

Jobs built in here:

- ``bake_normal_map``: a height image to a new normal or hybrid map image,
  baked in bands of rows through ``core.heightmap.bake_normal_map`` (the
  same numbers as the whole-image bake; each band carries one extra row
  on either side for the 3x3 stencils).
- ``operator_per_object``: any BumpKit operator run once per selected mesh
  object (e.g. ``compute_tangents`` on many big meshes), one step each.
- ``operator``: one operator call as a single step (a comparison), so it at
  least shows in the status bar and reports like the others.

Other modules add jobs with ``@jobs.job("name", "Label")``.
"""

import json
import time

import bpy
import numpy as np
from bpy.props import StringProperty

from ..core.errors import BumpKitError

SLICE_SECONDS = 0.05
TIMER_SECONDS = 0.01

JOBS = {}


def job(name, label):
    """Decorator: register a generator function as the job ``name``."""
    def wrap(fn):
        JOBS[name] = (label, fn)
        return fn
    return wrap


class JobRun:
    """Steps a job's generator, remembering its progress, message and reports."""

    def __init__(self, name, context, options):
        if name not in JOBS:
            raise BumpKitError(f"unknown job {name!r}; known: {', '.join(sorted(JOBS))}")
        self.label, fn = JOBS[name]
        self.gen = fn(context, **options)
        self.fraction = 0.0
        self.message = self.label
        self.reports = []
        self.done = False

    def step(self):
        """Run one step; returns True when the job has finished."""
        try:
            self.fraction, self.message = next(self.gen)
        except StopIteration as stop:
            self.reports = list(stop.value or [])
            self.done = True
        return self.done

    def run_for(self, seconds):
        end = time.perf_counter() + seconds
        while not self.done and time.perf_counter() < end:
            self.step()
        return self.done

    def cancel(self):
        self.gen.close()  # GeneratorExit inside the job: its finally blocks clean up
        self.done = True


def run_sync(job_name, context, /, **options):
    """Run a job to the end without a UI; returns its reports. Raises BumpKitError."""
    run = JobRun(job_name, context, options)
    while not run.step():
        pass
    return run.reports


def _report_all(op, reports):
    for level, message in reports:
        op.report({level}, message)


class BUMPKIT_OT_run_job(bpy.types.Operator):
    """Run a long BumpKit task with a progress bar; press Esc to cancel"""

    bl_idname = "bumpkit.run_job"
    bl_label = "Run BumpKit Job"
    bl_options = {"REGISTER", "UNDO"}

    job: StringProperty(name="Job", description="Registered job name (see addon.jobs.JOBS)")
    options: StringProperty(name="Options", default="{}", description="Job options as a JSON object")

    _run = None
    _timer = None

    @classmethod
    def description(cls, context, properties):
        entry = JOBS.get(properties.job)
        return (entry[0] + ": runs with a progress bar, Esc cancels") if entry else cls.__doc__

    def _start(self, context):
        try:
            options = json.loads(self.options or "{}")
            if not isinstance(options, dict):
                raise ValueError("not a JSON object")
        except ValueError as exc:
            raise BumpKitError(f"job options must be a JSON object ({exc})") from exc
        return JobRun(self.job, context, options)

    def execute(self, context):
        try:
            run = self._start(context)
            while not run.step():
                pass
        except BumpKitError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        _report_all(self, run.reports)
        return {"CANCELLED"} if any(lvl == "ERROR" for lvl, _ in run.reports) else {"FINISHED"}

    def invoke(self, context, event):
        if context.window is None:  # no window (background, some scripts): just run
            return self.execute(context)
        try:
            self._run = self._start(context)
        except BumpKitError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        wm = context.window_manager
        wm.progress_begin(0, 1000)
        self._timer = wm.event_timer_add(TIMER_SECONDS, window=context.window)
        wm.modal_handler_add(self)
        self._status(context, self._run.label + " (Esc to cancel)")
        return {"RUNNING_MODAL"}

    def _status(self, context, text):
        ws = context.workspace
        if ws is not None:
            ws.status_text_set(text)

    def _finish(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        self._status(context, None)

    def modal(self, context, event):
        run = self._run
        if event.type in {"ESC", "RIGHTMOUSE"} and event.value == "PRESS":
            run.cancel()
            self._finish(context)
            self.report({"WARNING"}, f"{run.label}: cancelled at {run.fraction:.0%}")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            done = run.run_for(SLICE_SECONDS)
        except BumpKitError as exc:
            self._finish(context)
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        except Exception:
            self._finish(context)
            raise
        context.window_manager.progress_update(int(1000 * min(max(run.fraction, 0.0), 1.0)))
        self._status(context, f"{run.message} {run.fraction:.0%} (Esc to cancel)")
        if not done:
            return {"RUNNING_MODAL"}
        self._finish(context)
        _report_all(self, run.reports)
        return {"CANCELLED"} if any(lvl == "ERROR" for lvl, _ in run.reports) else {"FINISHED"}


def invoke_job(layout, job_name, text, icon="NONE", /, **options):
    """Draw a button that runs the job ``job_name`` modally with ``options``."""
    op = layout.operator(BUMPKIT_OT_run_job.bl_idname, text=text, icon=icon)
    op.job = job_name
    op.options = json.dumps(options)
    return op


# ---------------------------------------------------------------- built-in jobs


def _band_rows(height, r0, r1, wrap):
    """Rows r0-1 .. r1 of ``height`` (H, W), wrapped or clamped at the image edges."""
    idx = np.arange(r0 - 1, r1 + 1)
    idx = np.mod(idx, height.shape[0]) if wrap == "repeat" else np.clip(idx, 0, height.shape[0] - 1)
    return height[idx]


def bake_in_bands(height, rows_per_band=64, **bake_options):
    """Generator: bake ``height`` (H, W) band by band; yields (fraction, out) and returns out.

    ``out`` is (H, W, C) as ``core.heightmap.bake_normal_map`` returns it, and
    equal to the whole-image bake: every band is baked with one neighbour row
    above and below and those rows are dropped, so the 3x3 stencils see the
    same texels (wrapped or clamped at the true edges only).
    """
    from ..core import heightmap

    wrap = bake_options.get("wrap", "repeat")
    h = height.shape[0]
    out = None
    for r0 in range(0, h, rows_per_band):
        r1 = min(h, r0 + rows_per_band)
        band = heightmap.bake_normal_map(_band_rows(height, r0, r1, wrap), **bake_options)
        if out is None:
            out = np.empty((h,) + band.shape[1:], band.dtype)
        out[r0:r1] = band[1:-1]
        yield r1 / h, out
    return out


@job("bake_normal_map", "Bake Normal Map")
def bake_normal_map_job(context, image="", name="", method=None, strength=1.0, height_scale=None,
                        texel_size=None, wrap="repeat", invert=False, convention="opengl", hybrid="none",
                        bits=8, overwrite=False, channel=None):
    """Height image (a bpy.data.images name) to a new Non-Color normal/hybrid image ``name``.

    The same numbers as ``bumpkit.bake_normal_map`` with the same options (the
    height is read the same way, from the file when unchanged), in bands.
    """
    from ..blender import images
    from ..ui import preferences
    from ..core import heightmap
    from ..io.bake import resolve_strength

    src = bpy.data.images.get(image)
    if src is None:
        raise BumpKitError(f"no height image named {image!r} in this file")
    method = method or preferences.get(context).default_normal_method
    bits = int(bits)
    suffix = "_hybrid" if hybrid != "none" else "_normal"
    name = name or ((src.name.rsplit(".", 1)[0] if "." in src.name else src.name) + suffix)
    if name == src.name:
        raise BumpKitError(f"the output image {name!r} would replace the height image")
    if bpy.data.images.get(name) is not None and not overwrite:
        raise BumpKitError(f"image {name!r} already exists; refusing to replace it (turn on Overwrite)")
    # The same refusals as the operator and the command line, before any work.
    if height_scale is not None or texel_size is not None:
        strength = resolve_strength(None, height_scale, texel_size)
    else:
        strength = resolve_strength(strength)
    heightmap.check_options(method, wrap, convention, hybrid, bits)
    yield 0.0, f"Reading {src.name}"
    height, read_from = images.height_of_image(src, channel)
    out = None
    for fraction, out in bake_in_bands(height, method=method, strength=strength, wrap=wrap, invert=invert,
                                       convention=convention, hybrid=hybrid, bits=bits):
        yield 0.05 + 0.9 * fraction, f"Baking {name}"
    pixels = encoded_to_image_values(out, bits, hybrid)
    img = images.array_to_image(name, pixels, float_buffer=bits != 8, overwrite=overwrite,
                                alpha_mode="CHANNEL_PACKED" if hybrid == "alpha" else None)
    h, w = height.shape
    kind = "hybrid map" if hybrid != "none" else "normal map"
    return [("INFO", f"Baked {kind} {img.name!r} ({w}x{h}, {method}, {bits}-bit) "
                     f"from {src.name!r} (height from its {read_from})")]


def encoded_to_image_values(encoded, bits, hybrid):
    """Stored codes (H, W, C) as the float values a Blender image holds.

    Integer codes become code / top. Float maps store n unbiased (conventions),
    but an image feeding Blender's Normal Map node holds (n + 1) / 2, so the
    normal channels are biased; a hybrid map's height channel never is.
    """
    if bits != 32:
        return encoded.astype(np.float32) / np.float32(255.0 if bits == 8 else 65535.0)
    values = encoded.astype(np.float32, copy=True)
    k = 2 if hybrid == "blue" else 3
    values[:, :, :k] = values[:, :, :k] * np.float32(0.5) + np.float32(0.5)
    return values


def _call_operator(idname, context, props, override=None):
    module, name = idname.split(".", 1)
    op = getattr(getattr(bpy.ops, module), name)
    try:
        op.get_rna_type()
    except KeyError as exc:
        raise BumpKitError(f"operator {idname} is not available") from exc
    with context.temp_override(**(override or {})):
        return op("EXEC_DEFAULT", **props)


@job("operator_per_object", "Run per Object")
def operator_per_object_job(context, operator="bumpkit.compute_tangents", props=None):
    """Run ``operator`` (EXEC) once per selected mesh object, one step each."""
    objects = [o for o in context.selected_objects if o.type == "MESH"]
    if not objects:
        raise BumpKitError("select one or more mesh objects")
    reports = []
    for i, obj in enumerate(objects):
        yield i / len(objects), f"{operator} on {obj.name}"
        try:
            result = _call_operator(operator, context, props or {},
                                    {"active_object": obj, "object": obj, "selected_objects": [obj],
                                     "selected_editable_objects": [obj]})
        except RuntimeError as exc:  # the operator's own report of an error
            reports.append(("ERROR", f"{obj.name}: {str(exc).strip()}"))
            continue
        if "FINISHED" in result:
            reports.append(("INFO", f"{obj.name}: done"))
        else:
            reports.append(("WARNING", f"{obj.name}: cancelled"))
    yield 1.0, "Done"
    return reports


@job("operator", "Run Operator")
def operator_job(context, operator="bumpkit.compare", props=None):
    """One operator call as one step (its own reports go to the info log)."""
    yield 0.0, f"Running {operator}"
    try:
        result = _call_operator(operator, context, props or {})
    except RuntimeError as exc:
        return [("ERROR", str(exc).strip())]
    return [("INFO", f"{operator}: finished")] if "FINISHED" in result else [("WARNING", f"{operator}: cancelled")]


@job("compare", "Compare with Displace Modifier")
def compare_job(context, height_path="", out_dir="", engine="cycles", angles=(90, 60, 45, 30, 15),
                techniques=None, **options):
    """The comparison (``bumpkit.compare``'s options) with one render per step.

    ``engine``: cycles, eevee or both; ``angles`` and ``techniques``: lists or
    comma-separated strings; other keywords go to ``compare.CompareOptions``.
    Reports as ``bumpkit.compare`` and the command line do.
    """
    from .. import compare

    if not height_path:
        raise BumpKitError("no height map given")
    if not out_dir:
        raise BumpKitError("no output folder given")
    if isinstance(angles, str):
        angles = [a for a in angles.split(",") if a.strip()]
    try:
        angles = tuple(int(float(a)) if float(a) == int(float(a)) else float(a) for a in angles)
    except ValueError as exc:
        raise BumpKitError(f"angles must be numbers ({exc})") from exc
    if isinstance(techniques, str):
        techniques = [t.strip() for t in techniques.split(",") if t.strip()]
    opts = compare.CompareOptions(
        height_path=bpy.path.abspath(height_path), out_dir=bpy.path.abspath(out_dir),
        engines=("cycles", "eevee") if engine == "both" else (engine,), angles=angles,
        techniques=tuple(techniques) if techniques else compare.TECHNIQUES, **options)
    result = yield from compare.iter_comparison(opts)
    reports = [("WARNING", f"BumpKit compare: {tech} not rendered: {why}") for tech, why in result.unavailable.items()]
    reports.append(("INFO", f"BumpKit compare: results in {result.out_dir}"))
    return reports


classes = (BUMPKIT_OT_run_job,)

register, unregister = bpy.utils.register_classes_factory(classes)
