# SPDX-License-Identifier: GPL-3.0-or-later
"""BumpKit add-on package.

``core/`` is numpy only (never imports bpy). The modules beside it are the
Blender glue, the operators, the UI and the command line. ``register`` imports
the Blender-facing modules lazily so that ``python -m addon`` and the core can
be used without bpy.
"""

import importlib

VERSION = (0, 1, 0)

# Blender-facing modules, in registration order. Each defines register() and
# unregister(). A module that fails to import is an error, never skipped.
_MODULES = (
    "ui.preferences",
    "ops.bake",
    "ops.tangents",
    "ops.material",
    "ops.distance",
    "ops.compare",
    "ops.bake_maps",
    "ui.panels",
    "ui.menus",
    "cli.blender",
)

_loaded = []


def base_package():
    """The package name Blender knows this extension by (preferences use it)."""
    pkg = __package__
    return pkg[: -len(".addon")] if pkg.endswith(".addon") else pkg


def register():
    if _loaded:
        return
    for name in _MODULES:
        mod = importlib.import_module("." + name, __package__)
        mod.register()
        _loaded.append(mod)


def unregister():
    while _loaded:
        _loaded.pop().unregister()
