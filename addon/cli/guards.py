# SPDX-License-Identifier: GPL-3.0-or-later
"""The checks and reports around the batch loop (:mod:`addon.cli.batch`).

Refusing a run that would replace its own inputs, making the output folder,
turning every reportable failure of one input (BumpKit's errors, OSError,
MemoryError) into a message, and the closing summary.
"""

import os

from ..core.errors import BumpKitError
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


def prepare_out_dir(out_dir):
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


def print_summary(command, ok, failed, total, interrupted=False):
    head = f"{command}: interrupted: {len(ok)} of {total} done" if interrupted else \
        f"{command}: {len(ok)} of {total} baked"
    print(f"{head}, {len(failed)} failed", flush=True)
    for _src, msg in failed:
        print(f"  failed: {msg}", flush=True)


def bake_safely(bake_one, src, dst, options):
    """``(result, None)`` or ``(None, message)``: every reportable failure becomes a message."""
    try:
        return bake_one(src, dst, options), None
    except BumpKitError as exc:
        return None, str(exc)
    except MemoryError:
        return None, f"{printable(src)}: not enough memory for this image"
    except OSError as exc:
        return None, describe_oserror(exc.filename or dst, exc)
