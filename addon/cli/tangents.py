# SPDX-License-Identifier: GPL-3.0-or-later
"""Command ``tangents``: write BumpKit tangent frames into a .blend file.

    python -m addon tangents IN.blend --object NAME [--method LENGYEL] [--space TANGENT]
                             [--uv-map NAME] (-o OUT.blend [--overwrite] | --in-place)

The input is never written unless ``--in-place``; an existing ``-o`` file is
refused without ``--overwrite``. The result is saved to a temporary file
beside the target and renamed over it, so a failure never leaves half a file.
Exit status: 0 written, 1 bad input (missing file or object, no UVs, ...),
2 usage error.
"""

import os
import sys

METHODS = ("LENGYEL", "APPROXIMATE", "CHEAT", "MIKKTSPACE")
SPACES = ("TANGENT", "TEXTURE")


def add_parser(subparsers):
    p = subparsers.add_parser(
        "tangents",
        help="compute tangent frames of a mesh object in a .blend file",
        description="Store CORNER attributes bumpkit_tangent / bumpkit_bitangent (object space) on a mesh.",
    )
    p.add_argument("file", metavar="FILE.blend", help="input .blend file")
    p.add_argument("--object", required=True, help="name of the mesh object")
    p.add_argument("--method", default="LENGYEL", choices=METHODS, type=str.upper)
    p.add_argument("--space", default="TANGENT", choices=SPACES, type=str.upper)
    p.add_argument("--uv-map", default=None, help="UV map name (default: the active render UV map)")
    out = p.add_mutually_exclusive_group(required=True)
    out.add_argument("-o", "--output", help="new .blend file to write")
    out.add_argument("--in-place", action="store_true", help="write the result into FILE.blend itself")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --output file")
    p.set_defaults(func=run)
    return p


def _error(message):
    print(f"bumpkit tangents: error: {message}", file=sys.stderr)
    return 1


def run(args):
    """Execute the command; returns the exit status."""
    from ..core.errors import BumpKitError

    src = os.path.abspath(args.file)
    if not os.path.isfile(src):
        return _error(f"no such file: {args.file}")
    target = src if args.in_place else os.path.abspath(args.output)
    if not args.in_place:
        if target == src:
            return _error("--output is the input file; use --in-place to write into it")
        if os.path.exists(target) and not args.overwrite:
            return _error(f"{args.output} exists; pass --overwrite to replace it")
        if not os.path.isdir(os.path.dirname(target)):
            return _error(f"folder of {args.output} does not exist")

    import bpy

    from ..blender import mesh as mesh_glue

    try:
        bpy.ops.wm.open_mainfile(filepath=src, load_ui=False)
    except RuntimeError as exc:
        return _error(f"cannot open {args.file}: {exc}")
    obj = bpy.data.objects.get(args.object)
    if obj is None:
        names = ", ".join(o.name for o in bpy.data.objects if o.type == "MESH") or "none"
        return _error(f"{args.file} has no object '{args.object}' (mesh objects: {names})")
    if obj.type != "MESH":
        return _error(f"object '{args.object}' is a {obj.type.lower()}, not a mesh")
    try:
        uv = mesh_glue.store_tangents(obj.data, args.method, args.space, args.uv_map)
    except BumpKitError as exc:
        return _error(f"{args.object}: {exc}")

    tmp = f"{target}.bumpkit-{os.getpid()}.tmp.blend"
    try:
        bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True, compress=False)
        os.replace(tmp, target)
    except (RuntimeError, OSError) as exc:
        if os.path.exists(tmp):
            os.remove(tmp)
        return _error(f"cannot write {target}: {exc}")
    print(f"{args.object}: {args.method} {args.space.lower()}-space frames from UV map '{uv}' "
          f"on {len(obj.data.loops)} corners -> {target}")
    return 0
