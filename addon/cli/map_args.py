# SPDX-License-Identifier: GPL-3.0-or-later
"""Arguments and planning shared by the baking commands.

Outputs, formats and bit depths work the same in every bake: ``-o`` for one
input or ``--out-dir`` for many (``<stem><suffix>.<format>``), PNG 8/16, TIFF
8/16/32, EXR 16/32; ``--overwrite`` to replace; ``-q`` for no progress.
bake-height, bake-ao and bake-curvature also share their parser arguments.
"""

import math
import os

from .parsers import add_batch_options, add_outputs
from .batch import UsageError

# Bit depths each output format can store (32 = float; 16 in EXR = half).
FORMAT_BITS = {"png": (8, 16), "tif": (8, 16, 32), "exr": (16, 32)}
EXTENSIONS = {".png": "png", ".tif": "tif", ".tiff": "tif", ".exr": "exr"}


def format_of(path):
    """The output format of ``path`` by its extension; raises UsageError for any other."""
    ext = os.path.splitext(path)[1].lower()
    fmt = EXTENSIONS.get(ext)
    if fmt is None:
        raise UsageError(f"{path}: cannot write {ext or '(no extension)'}; use .png, .tif or .exr")
    return fmt


def add_output_args(p, suffix, default_bits):
    """-o/--out-dir, --format, --bits, --overwrite, -q."""
    add_outputs(p, f"write <stem>{suffix}.<ext> into DIR", FORMAT_BITS)
    p.add_argument("--bits", type=int, choices=(8, 16, 32), default=None,
                   help=f"8 or 16-bit integer, or 32 float (default {default_bits}; 32 for EXR; 16 in EXR = half)")
    add_batch_options(p)


def add_physical_args(p, required):
    """--height-scale H and --texel-size X (object units)."""
    p.add_argument("--height-scale", type=float, required=required, default=None, metavar="H",
                   help="object units of a height difference of 1 (the Displace modifier's strength)")
    p.add_argument("--texel-size", type=float, required=required, default=None, metavar="X",
                   help="object units that one texel spans")


def check_finite(args, names, positive=None):
    """Refuse a non-finite value of ``names`` (argument names), then a texel size
    that is not positive, then a given value of ``positive`` ({name: flag}) that is not.
    Messages name the flag: ``positive``'s where it gives one, else the name's dashed form."""
    flags = dict(positive or {})
    for name in names:
        value = getattr(args, name)
        if value is not None and not math.isfinite(value):
            raise UsageError(f"{flags.get(name, '--' + name.replace('_', '-'))} must be a finite number")
    if getattr(args, "texel_size", None) is not None and not args.texel_size > 0:
        raise UsageError(f"--texel-size must be positive (got {args.texel_size})")
    for name, flag in (positive or {}).items():
        value = getattr(args, name)
        if value is not None and not value > 0:
            raise UsageError(f"{flag} must be positive (got {value})")


def plan_outputs(args, suffix, default_bits):
    """``(pairs, bits)``: (input, output) paths and the bit depth; raises UsageError."""
    if args.output and len(args.inputs) != 1:
        raise UsageError(f"-o takes exactly one input ({len(args.inputs)} given); use --out-dir for many")
    if args.output and args.format:
        raise UsageError("--format is for --out-dir; with -o the format follows the extension")
    fmt = format_of(args.output) if args.output else (args.format or "png")
    bits = args.bits if args.bits is not None else (32 if fmt == "exr" else default_bits)
    if bits not in FORMAT_BITS[fmt]:
        allowed = ", ".join(str(b) for b in FORMAT_BITS[fmt])
        raise UsageError(f"{fmt} cannot store --bits {bits} (allowed: {allowed})")
    if args.output:
        return [(args.inputs[0], args.output)], bits
    pairs = []
    for path in args.inputs:
        stem = os.path.splitext(os.path.basename(path))[0]
        pairs.append((path, os.path.join(args.out_dir, f"{stem}{suffix}.{fmt}")))
    return pairs, bits


def plan_physical(args, suffix, default_bits, specific):
    """``(pairs, options)`` of a bake from H and X (bake-ao, bake-curvature); raises UsageError.

    options: the keyword arguments of its file bake, ``specific`` (a dict)
    between the height scale and texel size and the wrap, channel, bit depth
    and overwrite that every such bake takes.
    """
    pairs, bits = plan_outputs(args, suffix, default_bits)
    options = dict(height_scale=args.height_scale, texel_size=args.texel_size)
    options.update(specific)
    options.update(wrap=args.wrap, channel=args.channel, bits=bits, overwrite=args.overwrite)
    return pairs, options


def result_line(info, detail):
    """A file bake's one-line result: ``"WxH, <detail>, S.SS s"`` from its info dict."""
    w, h = info["size"]
    return f"{w}x{h}, {detail}, {info['seconds']:.2f} s"
