# SPDX-License-Identifier: GPL-3.0-or-later
"""The core tests run on numpy alone. When pytest runs only ``tests/core``,
importing bpy (or Blender's mathutils / bmesh) is an error, so a core module
that reaches for Blender fails loudly; ``python -m pytest tests/core`` passes
in a venv without bpy. In a run that also collects Blender tests the blocker
stays off (those tests need bpy); the source scan of tests/blender/test_smoke.py
still guards the core there."""

import importlib.abc
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))


class _NoBlender(importlib.abc.MetaPathFinder):
    BLOCKED = ("bpy", "mathutils", "bmesh")

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in self.BLOCKED:
            raise ImportError(f"tests/core must not import {name}: the core is numpy only")
        return None


def _only_core(config):
    paths = [os.path.abspath(str(a).split("::")[0]) for a in config.args] or [os.getcwd()]
    return all(p == HERE or p.startswith(HERE + os.sep) for p in paths)


def pytest_configure(config):
    if _only_core(config) and "bpy" not in sys.modules:
        sys.meta_path.insert(0, _NoBlender())
