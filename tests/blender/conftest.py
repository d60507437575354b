# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender test set-up: these tests run on the real Blender of the bpy wheel.

The repository root is importable as ``addon``; tests/support/blender_setup.py
puts the bundled OpenImageIO / oslquery folder on sys.path (tests may set
paths; the add-on may not), and every test starts from factory settings with
BumpKit registered (its fixtures, shared with tests/hostile).
"""

import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
for _p in (ROOT, os.path.join(ROOT, "tests", "support")):
    if _p not in sys.path:
        sys.path.insert(0, _p)

from blender_setup import _registered, clean_blender  # noqa: E402,F401  (fixtures; set-up on import)

import bpy  # noqa: E402

SAMPLES = os.path.join(ROOT, "samples")


@pytest.fixture
def root():
    return ROOT


@pytest.fixture
def no_aniso():
    """Eevee's anisotropic filtering (a user preference, 2x by default) off for render comparisons."""
    prefs = bpy.context.preferences.system
    old = prefs.anisotropic_filter
    prefs.anisotropic_filter = "FILTER_0"
    yield
    prefs.anisotropic_filter = old
