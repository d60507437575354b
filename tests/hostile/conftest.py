# SPDX-License-Identifier: GPL-3.0-or-later
"""Hostile-input tests: the real Blender of the bpy wheel, as tests/blender.

Every case builds its own small inputs (noise, broken files, FIFOs, tiny
full file systems) under ``tmp_path``; subprocess cases run the real entry
point ``python -m addon`` and send real signals.
"""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
HERE = os.path.dirname(os.path.abspath(__file__))
for _p in (ROOT, os.path.join(ROOT, "tests", "support"), HERE):
    if _p not in sys.path:
        sys.path.insert(0, _p)

from blender_setup import _registered, clean_blender  # noqa: E402,F401  (fixtures; set-up on import)
