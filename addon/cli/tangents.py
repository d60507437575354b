# SPDX-License-Identifier: GPL-3.0-or-later
"""Command ``tangents``: write BumpKit tangent frames into a .blend file.

    python -m addon tangents IN.blend --object NAME [--method LENGYEL] [--space TANGENT]
                             [--uv-map NAME] (-o OUT.blend [--overwrite] | --in-place)

The .blend is opened with its scripts disabled (no Python drivers, no
registered text blocks), whatever the preferences say. The input is never
written unless ``--in-place``; an existing ``-o`` file is refused without
``--overwrite``. The result is saved to a temporary beside the target
(``.NAME.bumpkit-tmp-PID.blend``), read back, and only then renamed over it,
so a failure or an interrupt never leaves half a file and never loses the
original. ``--in-place`` follows a symbolic link to the real file and keeps
its compression and permissions; ``-o`` gets the umask's permissions.
Exit status: 0 written, 1 bad input (missing file or object, no UVs, an
unwritable target, ...), 2 usage error, 130 / 143 interrupted.
"""

import os
import stat
import sys

METHODS = ("LENGYEL", "APPROXIMATE", "CHEAT", "MIKKTSPACE")
SPACES = ("TANGENT", "TEXTURE")
#: First bytes of a .blend: plain, zstd-compressed (Blender 3+), gzip-compressed (older).
BLEND_MAGIC = (b"BLENDER", b"\x28\xb5\x2f\xfd", b"\x1f\x8b")


def add_parser(subparsers):
    p = subparsers.add_parser(
        "tangents",
        help="compute tangent frames of a mesh object in a .blend file",
        description="Store CORNER attributes bumpkit_tangent / bumpkit_bitangent (object space) on a mesh.",
    )
    p.add_argument("file", metavar="FILE.blend", help="input .blend file (opened with scripts disabled)")
    p.add_argument("--object", required=True, help="name of the mesh object")
    p.add_argument("--method", default="LENGYEL", choices=METHODS, type=str.upper)
    p.add_argument("--space", default="TANGENT", choices=SPACES, type=str.upper)
    p.add_argument("--uv-map", default=None, help="UV map name (default: the active render UV map)")
    out = p.add_mutually_exclusive_group(required=True)
    out.add_argument("-o", "--output", help="new .blend file to write")
    out.add_argument("--in-place", action="store_true",
                     help="write the result into FILE.blend itself (its real file, compression and mode kept)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --output file")
    p.set_defaults(func=run)
    return p


def _error(message):
    print(f"bumpkit tangents: error: {message}", file=sys.stderr)
    return 1


def check_blend(path):
    """Refuse, before Blender reads it, a path that is not a regular, non-empty .blend file.

    Returns the first bytes (to tell a compressed file). Raises BumpKitError.
    """
    from ..core.errors import BumpKitError
    from ..io.atomic import check_name, describe_oserror

    check_name(path)
    try:
        info = os.stat(path)
    except OSError as exc:
        raise BumpKitError(describe_oserror(path, exc)) from exc
    if stat.S_ISDIR(info.st_mode):
        raise BumpKitError(f"{path}: is a folder, not a .blend file")
    if not stat.S_ISREG(info.st_mode):
        raise BumpKitError(f"{path}: not a regular file (a FIFO, device or socket); refusing to read it")
    if info.st_size == 0:
        raise BumpKitError(f"{path}: the file is empty (0 bytes)")
    try:
        with open(path, "rb") as fh:
            head = fh.read(12)
    except OSError as exc:
        raise BumpKitError(describe_oserror(path, exc)) from exc
    if not head.startswith(BLEND_MAGIC):
        raise BumpKitError(f"{path}: not a .blend file (unknown header {head[:7]!r})")
    return head


def verify_blend(path, shown, object_name):
    """Read a saved .blend back (its block list) and find ``object_name`` in it."""
    import bpy

    from ..core.errors import OutputWriteError

    # A plain file ends with its ENDB block; a compressed one is decoded whole below.
    if check_blend(path).startswith(BLEND_MAGIC[0]):
        with open(path, "rb") as fh:
            fh.seek(max(0, os.path.getsize(path) - 64))
            if b"ENDB" not in fh.read():
                raise OutputWriteError(f"{shown}: the saved file has no end block (disk full?)")
    try:
        with bpy.data.libraries.load(path) as (data_from, _data_to):
            names = list(data_from.objects)
    except OSError as exc:
        raise OutputWriteError(f"{shown}: the saved file does not read back ({exc}; disk full?)") from exc
    if object_name not in names:
        raise OutputWriteError(f"{shown}: the saved file does not hold object '{object_name}'")


def _target(args, src):
    """``(target path, mode or None, compress)``, or raises BumpKitError."""
    from ..core.errors import BumpKitError
    from ..io import atomic

    head = check_blend(src)
    if args.in_place:
        real = os.path.realpath(src)  # a symbolic link stays a link to the updated file
        return real, stat.S_IMODE(os.stat(real).st_mode), not head.startswith(BLEND_MAGIC[0])
    target = os.path.abspath(args.output)
    if os.path.realpath(target) == os.path.realpath(src):
        raise BumpKitError("--output is the input file; use --in-place to write into it")
    atomic.check_writable(target, args.overwrite)
    return target, None, False


def run(args):
    """Execute the command; returns the exit status."""
    from ..core.errors import BumpKitError, Interrupted
    from ..io import atomic

    src = os.path.abspath(args.file)
    try:
        target, mode, compress = _target(args, src)
    except BumpKitError as exc:
        return _error(str(exc))
    try:
        return _run(args, src, target, mode, compress)
    except BumpKitError as exc:
        return _error(str(exc))
    except OSError as exc:
        return _error(atomic.describe_oserror(exc.filename or target, exc))
    except (Interrupted, KeyboardInterrupt) as exc:
        exc.progress = (0, 1)
        raise


def _run(args, src, target, mode, compress):
    import bpy

    from ..blender import mesh as mesh_glue
    from ..core.errors import BumpKitError, OutputWriteError
    from ..io import atomic

    try:
        # Scripts off whatever the preferences say: a .blend must run no code here.
        bpy.ops.wm.open_mainfile(filepath=src, load_ui=False, use_scripts=False)
    except RuntimeError as exc:
        raise BumpKitError(f"cannot open {args.file}: {exc}") from exc
    obj = bpy.data.objects.get(args.object)
    if obj is None:
        names = ", ".join(o.name for o in bpy.data.objects if o.type == "MESH") or "none"
        raise BumpKitError(f"{args.file} has no object '{args.object}' (mesh objects: {names})")
    if obj.type != "MESH":
        raise BumpKitError(f"object '{args.object}' is a {obj.type.lower()}, not a mesh")
    try:
        uv = mesh_glue.store_tangents(obj.data, args.method, args.space, args.uv_map)
    except BumpKitError as exc:
        raise BumpKitError(f"{args.object}: {exc}") from exc
    shown = atomic.printable(target)
    with atomic.outputs([target], overwrite=True if args.in_place else args.overwrite,
                        verify=[lambda tmp: verify_blend(tmp, shown, args.object)], modes=[mode]) as (tmp,):
        try:
            bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True, compress=compress)
        except RuntimeError as exc:
            raise OutputWriteError(f"{shown}: cannot save ({exc})") from exc
    print(f"{args.object}: {args.method} {args.space.lower()}-space frames from UV map '{uv}' "
          f"on {len(obj.data.loops)} corners -> {shown}")
    return 0
