# SPDX-License-Identifier: GPL-3.0-or-later
"""The Blender test set-up of tests/blender and tests/hostile (their conftests import it).

Importing this module appends the bpy wheel's bundled site-packages (Blender's
own OpenImageIO and oslquery) to ``sys.path`` (tests may set paths; the
add-on may not) and imports bpy and the add-on. The fixtures register BumpKit
once per session and start and end every test on factory settings with no
node groups (autouse where a conftest imports them).
"""

import glob
import os
import sys
import sysconfig

import pytest


def bundle_path():
    """The bpy wheel's bundled site-packages folder, or None."""
    purelib = sysconfig.get_paths()["purelib"]
    found = sorted(glob.glob(os.path.join(purelib, "bpy", "*", "python", "lib", "python3*", "site-packages")))
    return found[-1] if found else None


_bundle = bundle_path()
if _bundle and _bundle not in sys.path:
    sys.path.append(_bundle)

import bpy  # noqa: E402

import addon  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def _registered():
    addon.register()
    yield
    addon.unregister()


def reset():
    """Factory settings (empty file) and no node groups."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    for group in list(bpy.data.node_groups):
        bpy.data.node_groups.remove(group)


@pytest.fixture(autouse=True)
def clean_blender():
    """Every Blender test starts and ends on factory settings with no node
    groups and BumpKit registered (autouse; tests may still name it)."""
    reset()
    yield
    reset()
