# SPDX-License-Identifier: GPL-3.0-or-later
"""Registers the command line for ``blender -b -c bumpkit ...``."""

import bpy

from ..blender import compat

_handle = None


def _run(argv):
    from . import main

    return main(argv)


def register():
    global _handle
    _handle = compat.register_cli_command("bumpkit", _run)


def unregister():
    global _handle
    if _handle is not None:
        bpy.utils.unregister_cli_command(_handle)
        _handle = None
