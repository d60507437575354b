# SPDX-License-Identifier: GPL-3.0-or-later
"""The batch loop shared by the baking commands.

Each input is processed on its own: a bad one is reported and the rest go on;
two inputs that map to one output are refused; a summary closes the run.
Exit status: 0 all succeeded, 1 any failed, 2 usage error (from ``plan``).
"""

import os
import sys

from ..core.errors import BumpKitError
from . import farm


class UsageError(BumpKitError):
    """Arguments that do not make a valid command (exit status 2)."""


def run_batch(command, args, plan, bake_one, complete=None):
    """Run ``bake_one(src, dst, options) -> str`` (a one-line result) for every planned pair.

    ``plan(args)`` returns ``(pairs, options)`` or raises :class:`UsageError`.
    Progress goes to stderr (unless ``args.quiet``), the summary to stdout.
    With ``--scheduler``, ``--workers`` or ``--resume`` (:func:`farm.add_options`)
    the pairs go to :func:`farm.run`; ``complete(dst) -> bool`` tells it whether
    an existing output is whole (default :func:`farm.image_complete`).
    """

    def progress(msg):
        if not getattr(args, "quiet", False):
            print(msg, file=sys.stderr, flush=True)

    try:
        pairs, options = plan(args)
        distributed = farm.wanted(args)
    except UsageError as exc:
        print(f"bumpkit {command}: error: {exc}", file=sys.stderr)
        return 2
    out_dir = getattr(args, "out_dir", None)
    if out_dir and not os.path.isdir(out_dir):
        if os.path.exists(out_dir):
            print(f"bumpkit {command}: error: {out_dir}: exists and is not a folder", file=sys.stderr)
            return 2
        os.makedirs(out_dir, exist_ok=True)
    if distributed:
        return farm.run(command, args, pairs, options, bake_one, complete, progress)
    ok, failed = [], []
    seen = {}
    total = len(pairs)
    for i, (src, dst) in enumerate(pairs, 1):
        progress(f"[{i}/{total}] {src} -> {dst}")
        key = os.path.normcase(os.path.abspath(dst))
        if key in seen:
            msg = f"{dst}: same output as input {seen[key]}; rename one of them"
            progress(f"[{i}/{total}] FAILED: {msg}")
            failed.append((src, msg))
            continue
        seen[key] = src
        try:
            result = bake_one(src, dst, options)
        except BumpKitError as exc:
            msg = str(exc)
        except MemoryError:
            msg = f"{src}: not enough memory for this image"
        else:
            progress(f"[{i}/{total}] ok: {result}")
            ok.append(dst)
            continue
        progress(f"[{i}/{total}] FAILED: {msg}")
        failed.append((src, msg))
    print(f"{command}: {len(ok)} of {total} baked, {len(failed)} failed")
    for _src, msg in failed:
        print(f"  failed: {msg}")
    return 1 if failed else 0
