# SPDX-License-Identifier: GPL-3.0-or-later
"""Farm tests: a real Dask scheduler and workers on 127.0.0.1 (tests/support/farm_cluster.py).

They need the optional farm dependencies (requirements-farm.txt, installed by
``make test``) and OpenImageIO, never Blender: importing bpy here is an error
(unless another test folder of the same run loaded it already), so neither the
command's client nor the tests lean on it; the workers report it themselves.
"""

import importlib.abc
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


class _NoBlender(importlib.abc.MetaPathFinder):
    BLOCKED = ("bpy", "mathutils", "bmesh")

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in self.BLOCKED:
            raise ImportError(f"tests/farm must not import {name}: batch baking needs no Blender")
        return None


if not any(name.split(".")[0] == "bpy" for name in sys.modules):
    sys.meta_path.insert(0, _NoBlender())
