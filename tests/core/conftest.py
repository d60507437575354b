# SPDX-License-Identifier: GPL-3.0-or-later
"""The core tests run on numpy alone: importing bpy (or Blender's mathutils)
here is an error, so a core module that reaches for Blender fails loudly.
``python -m pytest tests/core`` passes in a venv without bpy."""

import importlib.abc
import sys


class _NoBlender(importlib.abc.MetaPathFinder):
    BLOCKED = ("bpy", "mathutils", "bmesh")

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in self.BLOCKED:
            raise ImportError(f"tests/core must not import {name}: the core is numpy only")
        return None


if not any(name.split(".")[0] == "bpy" for name in sys.modules):
    sys.meta_path.insert(0, _NoBlender())
