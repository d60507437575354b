# SPDX-License-Identifier: GPL-3.0-or-later
"""Hostile-input tests: the real Blender of the bpy wheel, as tests/blender.

Every case builds its own small inputs (noise, broken files, FIFOs, tiny
full file systems) under ``tmp_path``; subprocess cases run the real entry
point ``python -m addon`` and send real signals.
"""

import glob
import os
import sys
import sysconfig

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
HERE = os.path.dirname(os.path.abspath(__file__))
for _p in (ROOT, HERE):
    if _p not in sys.path:
        sys.path.insert(0, _p)


def _bundle_path():
    purelib = sysconfig.get_paths()["purelib"]
    found = sorted(glob.glob(os.path.join(purelib, "bpy", "*", "python", "lib", "python3*", "site-packages")))
    return found[-1] if found else None


_bundle = _bundle_path()
if _bundle and _bundle not in sys.path:
    sys.path.append(_bundle)

import bpy  # noqa: E402

import addon  # noqa: E402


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
    _reset()
    yield
    _reset()
