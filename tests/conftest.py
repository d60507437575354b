# SPDX-License-Identifier: GPL-3.0-or-later
"""Paths for every test: the repository root is importable as ``addon``, the
shared helpers of ``tests/support`` as plain modules (benchmarks use them too).

``tests/core`` runs with plain numpy (no bpy); ``tests/blender`` on the real
Blender of the bpy wheel (its conftest sets that up)."""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for _p in (ROOT, os.path.join(ROOT, "tests", "support")):
    if _p not in sys.path:
        sys.path.insert(0, _p)
