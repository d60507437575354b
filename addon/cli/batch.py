# SPDX-License-Identifier: GPL-3.0-or-later
"""The batch loop shared by the baking commands.

Each input is processed on its own: a bad one is reported and the rest go on;
two inputs that map to one output are refused; a summary closes the run.
Exit status: 0 all succeeded, 1 any failed, 2 usage error (from ``plan``, or
a run whose outputs would replace one of its own inputs: refused before any
work).

Every failure is reported, never a traceback: BumpKit's own errors, and any
OSError (a full disk, no permission, a name too long, a folder in the way)
with the path it concerns. An interrupt (SIGINT / SIGTERM, see
:mod:`addon.cli.signals`) stops after the current input; the summary of what
was done is printed and the interrupt goes on to :func:`addon.cli.main`,
which exits 130 / 143. Outputs are written atomically (:mod:`addon.io.atomic`),
so an interrupted input leaves nothing behind.
"""

import os
import sys

from ..core.errors import BumpKitError, Interrupted
from ..io.atomic import describe_oserror, printable


class UsageError(BumpKitError):
    """Arguments that do not make a valid command (exit status 2)."""


def _file_keys(path):
    """Keys that identify a file: its real path, and (device, inode) when it exists."""
    keys = {os.path.normcase(os.path.realpath(path))}
    try:
        info = os.stat(path)
    except (OSError, ValueError):
        return keys
    keys.add((info.st_dev, info.st_ino))
    return keys


def check_no_self_overwrite(pairs):
    """Raise UsageError when an output is one of the run's own inputs (by real
    path or same file): a second run of ``bake-normal maps/*.png --out-dir maps``
    would otherwise bake over the maps the first one made."""
    inputs = {}
    for src, _dst in pairs:
        for key in _file_keys(src):
            inputs.setdefault(key, src)
    for src, dst in pairs:
        for key in _file_keys(dst):
            if key in inputs:
                raise UsageError(
                    f"{printable(dst)} (the output of {printable(src)}) is also an input of this run "
                    f"({printable(inputs[key])}); refusing to replace an input: choose another "
                    "output folder or leave earlier outputs out of the inputs")


def _prepare_out_dir(out_dir):
    """Create ``out_dir``; returns None, or the message why it cannot be (a
    file in the way is a UsageError: an impossible option)."""
    if os.path.isdir(out_dir):
        return None
    if os.path.lexists(out_dir):
        raise UsageError(f"{printable(out_dir)}: exists and is not a folder")
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as exc:
        return f"cannot create the output folder {describe_oserror(exc.filename or out_dir, exc)}"
    return None


def _summary(command, ok, failed, total, interrupted=False):
    head = f"{command}: interrupted: {len(ok)} of {total} done" if interrupted else \
        f"{command}: {len(ok)} of {total} baked"
    print(f"{head}, {len(failed)} failed", flush=True)
    for _src, msg in failed:
        print(f"  failed: {msg}", flush=True)


def _bake_safely(bake_one, src, dst, options):
    """``(result, None)`` or ``(None, message)``: every reportable failure becomes a message."""
    try:
        return bake_one(src, dst, options), None
    except BumpKitError as exc:
        return None, str(exc)
    except MemoryError:
        return None, f"{printable(src)}: not enough memory for this image"
    except OSError as exc:
        return None, describe_oserror(exc.filename or dst, exc)


def run_batch(command, args, plan, bake_one):
    """Run ``bake_one(src, dst, options) -> str`` (a one-line result) for every planned pair.

    ``plan(args)`` returns ``(pairs, options)`` or raises :class:`UsageError`.
    Progress goes to stderr (unless ``args.quiet``), the summary to stdout.
    """

    def progress(msg):
        if not getattr(args, "quiet", False):
            print(msg, file=sys.stderr, flush=True)

    try:
        pairs, options = plan(args)
        check_no_self_overwrite(pairs)
        out_dir = getattr(args, "out_dir", None)
        problem = _prepare_out_dir(out_dir) if out_dir else None
    except UsageError as exc:
        print(f"bumpkit {command}: error: {exc}", file=sys.stderr)
        return 2
    ok, failed = [], []
    total = len(pairs)
    if problem:
        print(f"bumpkit {command}: error: {problem}", file=sys.stderr)
        failed = [(src, f"{printable(src)}: {problem}") for src, _dst in pairs]
        _summary(command, ok, failed, total)
        return 1
    seen = {}
    dst = None
    try:
        for i, (src, dst) in enumerate(pairs, 1):
            progress(f"[{i}/{total}] {printable(src)} -> {printable(dst)}")
            key = os.path.normcase(os.path.abspath(dst))
            if key in seen:
                msg = f"{printable(dst)}: same output as input {printable(seen[key])}; rename one of them"
                progress(f"[{i}/{total}] FAILED: {msg}")
                failed.append((src, msg))
                continue
            seen[key] = src
            result, msg = _bake_safely(bake_one, src, dst, options)
            # Counted before it is printed: an interrupt during the print still counts it.
            if msg is None:
                ok.append(dst)
                progress(f"[{i}/{total}] ok: {result}")
            else:
                failed.append((src, msg))
                progress(f"[{i}/{total}] FAILED: {msg}")
    except (Interrupted, KeyboardInterrupt) as exc:
        if dst is not None and dst not in ok and os.fspath(dst) in getattr(exc, "outputs_written", ()):
            ok.append(dst)  # the signal came just as its outputs were renamed into place
        _summary(command, ok, failed, total, interrupted=True)
        exc.progress = (len(ok), total)
        raise
    _summary(command, ok, failed, total)
    return 1 if failed else 0
