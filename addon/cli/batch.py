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

from ..core.errors import Interrupted
from ..io.atomic import printable
from . import farm
from .guards import UsageError, bake_safely, check_no_self_overwrite, prepare_out_dir, print_summary

__all__ = ("UsageError", "run_batch")


def run_batch(command, args, plan, bake_one, complete=None):
    """Run ``bake_one(src, dst, options) -> str`` (a one-line result) for every planned pair.

    ``plan(args)`` returns ``(pairs, options)`` or raises :class:`UsageError`.
    Progress goes to stderr (unless ``args.quiet``), the summary to stdout.
    With ``--scheduler``, ``--workers`` or ``--resume`` (:func:`farm.add_options`)
    the pairs go to :func:`farm.run` after the same refusals; ``complete(dst) ->
    bool`` tells it whether an existing output is whole (default
    :func:`farm.image_complete`).
    """

    def progress(msg):
        if not getattr(args, "quiet", False):
            print(msg, file=sys.stderr, flush=True)

    try:
        pairs, options = plan(args)
        check_no_self_overwrite(pairs)
        distributed = farm.wanted(args)  # impossible farm options are refused before anything is made
        out_dir = getattr(args, "out_dir", None)
        problem = prepare_out_dir(out_dir) if out_dir else None
    except UsageError as exc:
        print(f"bumpkit {command}: error: {exc}", file=sys.stderr)
        return 2
    ok, failed = [], []
    total = len(pairs)
    if problem:
        print(f"bumpkit {command}: error: {problem}", file=sys.stderr)
        failed = [(src, f"{printable(src)}: {problem}") for src, _dst in pairs]
        print_summary(command, ok, failed, total)
        return 1
    if distributed:
        return farm.run(command, args, pairs, options, bake_one, complete, progress)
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
            result, msg = bake_safely(bake_one, src, dst, options)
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
        print_summary(command, ok, failed, total, interrupted=True)
        exc.progress = (len(ok), total)
        raise
    print_summary(command, ok, failed, total)
    return 1 if failed else 0
