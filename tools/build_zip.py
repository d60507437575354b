# SPDX-License-Identifier: GPL-3.0-or-later
"""Validate the manifest and build the extension zip with Blender's own tooling.

    .venv/bin/python tools/build_zip.py [--output-dir dist] [--blender-ext PATH]

Uses the ``blender_ext.py`` command line shipped inside Blender (in the bpy
wheel: ``bpy/<version>/scripts/addons_core/bl_pkg/cli/blender_ext.py``): first
``validate`` on the source folder, then ``build``, then a check of the zip
itself (manifest version equals ``addon.VERSION``; no tests, caches, virtual
environments, benchmarks, samples or tools inside). Prints the zip's path;
exit status 0 on success, 1 on any failure.
"""

import argparse
import glob
import os
import re
import subprocess
import sys
import sysconfig
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Top-level folders / name parts that must never ship (the user installs only the add-on).
FORBIDDEN_PARTS = ("tests", "bench", "samples", "tools", "docs", ".venv", ".venv-compat", "__pycache__",
                   ".ci", ".git", "out", "dist", "build", ".pytest_cache")
FORBIDDEN_SUFFIXES = (".pyc", ".pyo", ".blend1", ".zip", ".whl")
# The optional farm dependencies (requirements-farm.txt: dask distributed) never ship.
FORBIDDEN_PACKAGES = ("dask", "distributed")


class BuildError(Exception):
    pass


def find_blender_ext():
    """Path of Blender's extension command line in this environment's bpy wheel."""
    purelib = sysconfig.get_paths()["purelib"]
    found = sorted(glob.glob(os.path.join(purelib, "bpy", "*", "scripts", "addons_core", "bl_pkg", "cli",
                                          "blender_ext.py")))
    if not found:
        raise BuildError(f"Blender's blender_ext.py not found under {purelib}/bpy (is the bpy wheel installed?)")
    return found[-1]


def manifest_version(text):
    """The ``version = "x.y.z"`` of a blender_manifest.toml text, as a tuple of ints."""
    m = re.search(r'^version\s*=\s*"([0-9]+)\.([0-9]+)\.([0-9]+)"', text, re.M)
    if not m:
        raise BuildError("blender_manifest.toml has no version = \"x.y.z\"")
    return tuple(int(g) for g in m.groups())


def code_version(root=ROOT):
    """``VERSION`` from addon/__init__.py, read as text (no bpy import needed)."""
    with open(os.path.join(root, "addon", "__init__.py"), encoding="utf-8") as fh:
        m = re.search(r"^VERSION\s*=\s*\(([^)]*)\)", fh.read(), re.M)
    if not m:
        raise BuildError("addon/__init__.py has no VERSION = (x, y, z)")
    return tuple(int(p) for p in m.group(1).replace(" ", "").split(",") if p)


def _run(cmd):
    proc = subprocess.run(cmd, capture_output=True, text=True)
    out = (proc.stdout + proc.stderr).strip()
    if proc.returncode != 0:
        raise BuildError(f"{' '.join(os.path.basename(c) for c in cmd[1:3])} failed:\n{out}")
    return out


def forbidden_entries(names):
    """Entries of a zip listing that must not ship; ``names`` is a list of str."""
    bad = []
    for name in names:
        parts = name.rstrip("/").split("/")
        if (any(p in FORBIDDEN_PARTS or p in FORBIDDEN_PACKAGES for p in parts)
                or name.endswith(FORBIDDEN_SUFFIXES) or parts[-1].startswith("requirements")):
            bad.append(name)
    return bad


def check_zip(path, root=ROOT):
    """Check a built zip; returns its entry names. Raises BuildError."""
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        if "blender_manifest.toml" not in names:
            raise BuildError(f"{path}: no blender_manifest.toml at the top")
        zipped = manifest_version(zf.read("blender_manifest.toml").decode("utf-8"))
    for needed in ("__init__.py", "addon/__init__.py"):
        if needed not in names:
            raise BuildError(f"{path}: {needed} is missing")
    bad = forbidden_entries(names)
    if bad:
        raise BuildError(f"{path}: holds files that must not ship: {', '.join(bad[:10])}")
    code = code_version(root)
    if zipped != code:
        raise BuildError(f"manifest version {zipped} differs from addon.VERSION {code}")
    return names


def build(output_dir, source_dir=ROOT, blender_ext=None, python=sys.executable):
    """Validate, build and check; returns the path of the zip."""
    blender_ext = blender_ext or find_blender_ext()
    manifest = os.path.join(source_dir, "blender_manifest.toml")
    if not os.path.isfile(manifest):
        raise BuildError(f"{manifest}: missing")
    with open(manifest, encoding="utf-8") as fh:
        version = manifest_version(fh.read())
    if version != code_version(source_dir):
        raise BuildError(f"manifest version {version} differs from addon.VERSION {code_version(source_dir)}")
    _run([python, blender_ext, "validate", source_dir])
    os.makedirs(output_dir, exist_ok=True)
    with open(manifest, encoding="utf-8") as fh:
        ext_id = re.search(r'^id\s*=\s*"([^"]+)"', fh.read(), re.M).group(1)
    target = os.path.join(os.path.abspath(output_dir), f"{ext_id}-{'.'.join(map(str, version))}.zip")
    if os.path.exists(target):
        # A zip is a build output, rebuilt from source every time (never a user's file).
        os.unlink(target)
    _run([python, blender_ext, "build", "--source-dir", source_dir, "--output-filepath", target])
    if not os.path.isfile(target):
        raise BuildError(f"the build reported success but {target} is missing")
    check_zip(target, source_dir)
    return target


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output-dir", default=os.path.join(ROOT, "dist"))
    parser.add_argument("--blender-ext", default=None, help="path of blender_ext.py (default: the bpy wheel's)")
    parser.add_argument("--list", action="store_true", help="print the zip's entries")
    args = parser.parse_args(argv)
    try:
        path = build(args.output_dir, blender_ext=args.blender_ext)
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if args.list:
        with zipfile.ZipFile(path) as zf:
            for name in zf.namelist():
                print("  " + name)
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
