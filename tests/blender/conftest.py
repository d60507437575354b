# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender test set-up: these tests run on the real Blender of the bpy wheel.

The bundled OpenImageIO / oslquery folder is put on sys.path here (tests may
set paths; the add-on may not), the repository root is importable as
``addon``, and every test starts from factory settings with BumpKit
registered.
"""

import glob
import os
import sys
import sysconfig

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


def _bundle_path():
    purelib = sysconfig.get_paths()["purelib"]
    found = sorted(glob.glob(os.path.join(purelib, "bpy", "*", "python", "lib", "python3*", "site-packages")))
    return found[-1] if found else None


_bundle = _bundle_path()
if _bundle and _bundle not in sys.path:
    sys.path.append(_bundle)

import bpy  # noqa: E402

import addon  # noqa: E402

SAMPLES = os.path.join(ROOT, "samples")


@pytest.fixture(scope="session", autouse=True)
def _registered():
    addon.register()
    yield
    addon.unregister()


def _reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    for group in list(bpy.data.node_groups):
        bpy.data.node_groups.remove(group)


@pytest.fixture(autouse=True)
def clean_blender():
    """Every Blender test starts and ends on factory settings with no node
    groups and BumpKit registered (autouse; tests may still name it)."""
    _reset()
    yield
    _reset()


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
