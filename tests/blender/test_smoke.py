# SPDX-License-Identifier: GPL-3.0-or-later
import ast
import os

import bpy

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_blender_version():
    assert bpy.app.version >= (4, 2, 0)


def test_core_never_imports_bpy():
    core = os.path.join(ROOT, "addon", "core")
    for name in os.listdir(core):
        if not name.endswith(".py"):
            continue
        tree = ast.parse(open(os.path.join(core, name), encoding="utf-8").read())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            else:
                continue
            for n in names:
                assert n.split(".")[0] not in ("bpy", "bmesh", "mathutils", "OpenImageIO"), (name, n)


def test_manifest_version_matches_code():
    import tomllib

    import addon

    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as fh:
        manifest = tomllib.load(fh)
    assert manifest["id"] == "bumpkit"
    assert tuple(int(x) for x in manifest["version"].split(".")) == addon.VERSION
