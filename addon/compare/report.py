# SPDX-License-Identifier: GPL-3.0-or-later
"""What a comparison writes: renders, sheets, ``metrics.json`` and ``metrics.md``, as one set.

Every file is first written under a partial name in the output folder,
``.bumpkit-compare-PID.NAME`` (:class:`Staging`), and renamed to ``NAME`` only
when the whole set and its metrics are written, with SIGINT/SIGTERM held
back during the renames. A stopped run removes its partial files; a killed
one leaves them, and the next comparison into the same folder removes every
partial file whose process is gone (:func:`remove_leftovers`).
"""

import contextlib
import json
import math
import os
import signal
import threading
from dataclasses import dataclass

import numpy as np

from ..core import sheets
from ..core.errors import BumpKitError, OutputExistsError
from ..io import atomic, imageio
from .options import angle_label, columns, reference_shading
from .scoring import INSIDE_RADIUS

PARTIAL_PREFIX = ".bumpkit-compare-"
_HELD = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def signals_deferred():
    """SIGINT and SIGTERM that arrive during the block are handled when it ends.

    Inside the block a Python handler only records them; at the end the
    previous handlers come back and the first signal recorded is raised
    again, so the command's own handler (``cli.signals``) acts on it in this
    frame. Used around renders (a Python exception raised inside the render
    engine's own callbacks would be swallowed by Blender) and around the
    renames that make the outputs one set. Outside the main thread (where
    Python runs no signal handler) it does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = {s: signal.getsignal(s) for s in _HELD}
    for s in _HELD:
        signal.signal(s, lambda signum, _frame: caught.append(signum))
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if caught:
            signal.raise_signal(caught[0])


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def remove_leftovers(out_dir):
    """Remove the partial files of comparisons into ``out_dir`` whose process is gone; returns their names."""
    if not os.path.isdir(out_dir):
        return []
    removed = []
    for name in sorted(os.listdir(out_dir)):
        if not name.startswith(PARTIAL_PREFIX):
            continue
        pid = name[len(PARTIAL_PREFIX):].split(".", 1)[0]
        if pid.isdigit() and (int(pid) == os.getpid() or not _alive(int(pid))):
            os.unlink(os.path.join(out_dir, name))
            removed.append(name)
    return removed


def _readable(path):
    """Results get the mode the user's umask gives (temporary files are created 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


class Staging:
    """Partial names for one run's outputs in ``out_dir``; :meth:`commit` renames them into place."""

    def __init__(self, out_dir):
        self.out_dir = out_dir
        self.prefix = f"{PARTIAL_PREFIX}{os.getpid()}."
        self.names = []
        self.scratch_names = []
        self.committed = []

    def _partial(self, name):
        return os.path.join(self.out_dir, self.prefix + name)

    def path(self, name):
        """The partial path of the output ``name`` (renamed to ``name`` by :meth:`commit`)."""
        if name not in self.names:
            self.names.append(name)
        return self._partial(name)

    def scratch(self, name):
        """A partial path that is never committed (removed by :meth:`discard`)."""
        self.scratch_names.append(name)
        return self._partial(name)

    def existing(self):
        """Names of this run's outputs whose partial file is written."""
        return [n for n in self.names if os.path.isfile(self._partial(n))]

    def commit(self, overwrite):
        """Rename every partial file to its final name (all of them, or none when one would be replaced)."""
        finals = [os.path.join(self.out_dir, n) for n in self.names]
        missing = [n for n in self.names if not os.path.isfile(self._partial(n))]
        if missing:
            raise BumpKitError(f"{self.out_dir}: the partial file of {missing[0]} is gone; nothing was renamed")
        if not overwrite:
            taken = [p for p in finals if os.path.exists(p)]
            if taken:
                raise OutputExistsError(f"{taken[0]}: appeared during the run; refusing to overwrite "
                                        "(ask with --overwrite); nothing was renamed")
        with signals_deferred():
            for name, final in zip(self.names, finals):
                os.replace(self._partial(name), final)
                _readable(final)
                self.committed.append(final)

    def discard(self):
        """Remove this run's partial files that are still there; returns how many."""
        count = 0
        with signals_deferred():
            for name in self.names + self.scratch_names:
                path = self._partial(name)
                if os.path.exists(path):
                    os.unlink(path)
                    count += 1
        return count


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
            "psnr_inside": _json_number(r["psnr_inside"]),
            "ssim_inside": _json_number(r["ssim_inside"]),
            "psnr_inside_mean": _json_number(r.get("psnr_inside_mean")),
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


def metrics_markdown(options, rows, build, startup, unavailable, command, floors=None, notes=None):
    """The readable table (``metrics.md``); ``floors``: ``{(engine, angle): PSNR inside}`` of the
    Displace plane rendered again with another seed (render.noise_floor); ``notes``: lines on what
    the scores mean for this map (compare/scene.py)."""
    lines = [
        "# BumpKit comparison against the Displace modifier",
        "",
        f"Height map `{options.height_path}`, height scale H = {options.height_scale:g}, "
        f"midlevel m = {options.midlevel:g}, surface {options.surface}, UV scale {options.uv_scale:g}, "
        f"{options.resolution} x {options.resolution} px, {options.samples} samples; shading "
        f"{options.shading.lower()}, lighting {options.lighting.lower()}, reference shadows "
        f"{'on' if options.reference_shadows else 'off'}, reference shading {reference_shading(options).lower()}, "
        f"wrap {options.wrap.lower()}.",
        "Metrics against the same engine's and angle's Displace-modifier render (`displace`), on the "
        "pixels where either render shows the surface; PSNR and RMSE on RGB display values (peak 1), "
        "SSIM on luminance (Wang et al. 2004, Gaussian 11 / 1.5).",
        "",
        "Command:", "", "```", command, "```", "",
        f"Inside: the same on the pixels that both renders cover, at least {INSIDE_RADIUS} px from either "
        "outline (silhouette errors left out).",
        "",
        "| engine | angle | technique | PSNR dB | SSIM | RMSE | PSNR inside dB | SSIM inside | inside vs mean dB "
        "| render s | peak MB | vertices |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['engine']} | {angle_label(r['angle'])} | {r['technique']} | {_fmt(r['psnr'], 2)} | "
            f"{_fmt(r['ssim'], 4)} | {_fmt(r['rmse'], 4)} | {_fmt(r['psnr_inside'], 2)} | "
            f"{_fmt(r['ssim_inside'], 4)} | {_fmt(r.get('psnr_inside_mean'), 2)} | {_fmt(r['render_seconds'], 2)} | "
            f"{_fmt(r['peak_memory_mb'], 0)} | {r['vertices'] if r['vertices'] is not None else '-'} |")
    if floors:
        lines += ["", "Noise floor: the Displace plane rendered again with another seed, against its own render "
                  "(PSNR inside): how far the reference's own sampling noise reaches at these samples. Every "
                  "render here shares the reference's seed, so part of a technique's noise cancels and it can "
                  "score above this; a score near it says more samples are needed to tell more.",
                  "",
                  "Inside vs mean: PSNR inside against the Displace plane's render averaged over seeds (its "
                  "converged render), estimated from its two renders here: mean((test - again)^2) - "
                  "mean((displace - again)^2) / 2 on the RGB display values (core/metrics.mse_from_mean). It "
                  "counts the technique's own sampling noise and no longer the noise it shares with the "
                  "reference: how far it is from true displacement at these samples. The displace row's own "
                  "value is its noise alone (the floor + 3.01 dB); `-` where the estimate is not above 0.",
                  ""]
        for engine in dict.fromkeys(e for e, _ in floors):
            shown = ", ".join(f"{angle_label(a)} deg {_fmt(v, 2)} dB" for (e, a), v in floors.items() if e == engine)
            lines.append(f"- {engine}: {shown}")
    for note in notes or ():
        lines += ["", note]
    lines += ["", "Shader build time (the Python build of each material and its node groups; GPU/OSL "
              "compiles happen inside the first render of each technique and count in its render time):",
              "", "| technique | build s |", "|---|---:|"]
    for tech, secs in build.items():
        lines.append(f"| {tech} | {secs:.3f} |")
    for secs in startup.values():
        lines += ["", f"Eevee start-up (one 8 px render before the timed ones, not in the table): {secs:.1f} s"]
    if unavailable:
        lines += ["", "Not available (not rendered):", ""]
        for tech, why in unavailable.items():
            lines.append(f"- `{tech}`: {why}")
    lines.append("")
    return "\n".join(lines)


def sheet_layout(options):
    """Row keys ``(engine, angle)``, their labels, and the columns (ground truth first) of both sheets."""
    cols = columns(options)
    all_cols = []
    for engine in options.engines:
        for t in cols[engine]:
            if t not in all_cols:
                all_cols.append(t)
    row_keys = [(e, a) for e in options.engines for a in options.angles]
    return row_keys, [f"{e} {angle_label(a)} deg" for e, a in row_keys], all_cols


def _by_row(images):
    return {((e, a), t): img for (e, a, t), img in images.items()}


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
    #: ``{(engine, angle): PSNR inside}``: the Displace plane again with another seed (Cycles).
    noise_floor: dict = None


def write_results(options, staging, rows, pixels, errors, info, command, label):
    """Sheets and metrics into ``staging``, then the whole set renamed into place; returns a CompareResult.

    ``info`` is ``(build seconds, start-up seconds, unavailable, noise floors, notes)``; ``label`` draws
    sheet text.
    """
    build, startup, unavailable, floors, notes = info
    row_keys, row_labels, cols = sheet_layout(options)
    contact = sheets.contact_sheet(_by_row(pixels), row_keys, row_labels, cols, options.resolution, label)
    error = sheets.error_sheet(_by_row(errors), row_keys, row_labels, cols, options.resolution, label)
    imageio.write_image(staging.path("contact_sheet.png"), np.clip(contact, 0, 1), bits=8, overwrite=True)
    imageio.write_image(staging.path("error_sheet.png"), np.clip(error, 0, 1), bits=8, overwrite=True)
    doc = metrics_document(options, rows)
    # Verified like every output (read back before its rename: a full disk is an error, never a short file).
    atomic.write_text(staging.path("metrics.md"), metrics_markdown(options, rows, build, startup, unavailable, command,
                                                                     floors, notes),
                      overwrite=True)
    # metrics.json last: its presence under the final name means the set is complete.
    atomic.write_text(staging.path("metrics.json"), json.dumps(doc, indent=2) + "\n", overwrite=True)
    staging.commit(options.overwrite)
    out = options.out_dir
    return CompareResult(document=doc, rows=rows, unavailable=dict(unavailable), out_dir=out,
                         contact_sheet=os.path.join(out, "contact_sheet.png"),
                         error_sheet=os.path.join(out, "error_sheet.png"),
                         metrics_json=os.path.join(out, "metrics.json"), metrics_md=os.path.join(out, "metrics.md"),
                         noise_floor=dict(floors))
