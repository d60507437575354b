# SPDX-License-Identifier: GPL-3.0-or-later
"""Command ``bake-normal``: height maps to normal or hybrid maps, many at a time.

Each input is baked on its own: a bad one is reported and the rest go on. The
run ends with a summary; the exit status is 0 when every input succeeded, 1
when any failed, 2 for a usage error (nothing is read or written then).
Progress goes to stderr, the summary to stdout.
"""

import math

from ..core import heightmap
from .parsers import add_batch_options, add_channel, add_outputs, add_wrap, command_parser
from .batch import UsageError, run_batch
from .map_args import FORMAT_BITS, plan_outputs, result_line


EPILOG = """\
examples:
  bake-normal height.png -o normal.png --strength 4
  bake-normal height.png -o normal.png --height-scale 0.05 --texel-size 0.002 --bits 16
  bake-normal *.png --out-dir maps --hybrid alpha --format tif --bits 16
"""


def add_parser(subparsers):
    p = command_parser(
        subparsers, "bake-normal", "bake normal or hybrid maps from height maps",
        "Bake normal maps (or hybrid maps: normal + height) from height maps. "
                    "Slopes, encoding and orientation follow docs/conventions.md: "
                    "n = normalize(-k*b_s, -k*b_t, 1), stored as (n+1)/2 in integer files.", EPILOG)
    add_outputs(p, "write <stem>_normal.<ext> (or <stem>_hybrid.<ext>) into DIR", FORMAT_BITS)
    p.add_argument("--method", choices=heightmap.METHODS, default="central",
                   help="slope estimate (default central)")
    p.add_argument("--strength", type=float, default=None, metavar="K",
                   help="strength k (default 1); or give --height-scale and --texel-size")
    p.add_argument("--height-scale", type=float, default=None, metavar="H",
                   help="object units of a height difference of 1 (with --texel-size: k = H / X)")
    p.add_argument("--texel-size", type=float, default=None, metavar="X",
                   help="object units that one texel spans")
    add_wrap(p)
    p.add_argument("--invert", action="store_true", help="the input is a depth map (flip slopes)")
    p.add_argument("--convention", choices=heightmap.CONVENTIONS, default="opengl",
                   help="opengl (Blender, default) or directx (G flipped)")
    p.add_argument("--hybrid", choices=heightmap.HYBRIDS, default="none",
                   help="alpha: RGB normal + A height; blue: RG normal + B height")
    p.add_argument("--bits", type=int, choices=heightmap.BITS, default=None,
                   help="8 or 16-bit integer, or 32 float (default 8; 32 for EXR; 16 in EXR = half)")
    add_channel(p)
    add_batch_options(p)
    p.set_defaults(func=run, _parser=p)
    return p


def plan(args):
    """Check the arguments and list ``(input, output)`` pairs; raises UsageError.

    Returns
    -------
    (pairs, options): pairs is a list of (input path, output path); options
    the keyword arguments of :func:`addon.bake.bake_normal_file`.
    """
    if args.output and len(args.inputs) != 1:
        raise UsageError(f"-o takes exactly one input ({len(args.inputs)} given); use --out-dir for many")
    if args.output and args.format:
        raise UsageError("--format is for --out-dir; with -o the format follows the extension")
    if args.strength is not None and (args.height_scale is not None or args.texel_size is not None):
        raise UsageError("give either --strength or --height-scale with --texel-size, not both")
    if (args.height_scale is None) != (args.texel_size is None):
        raise UsageError("--height-scale and --texel-size go together")
    if args.texel_size is not None and not args.texel_size > 0:
        raise UsageError(f"--texel-size must be positive (got {args.texel_size})")
    for name in ("strength", "height_scale", "texel_size"):
        value = getattr(args, name)
        if value is not None and not math.isfinite(value):
            raise UsageError(f"--{name.replace('_', '-')} must be a finite number")
    pairs, bits = plan_outputs(args, "_hybrid" if args.hybrid != "none" else "_normal", 8)
    options = dict(method=args.method, wrap=args.wrap, invert=args.invert,
                   convention=args.convention, hybrid=args.hybrid, bits=bits,
                   channel=args.channel, overwrite=args.overwrite, strength=args.strength,
                   height_scale=args.height_scale, texel_size=args.texel_size)
    return pairs, options


def run(args):
    """Bake every input; returns the exit status (0, 1 or 2)."""
    from ..io.bake import bake_normal_file

    def bake(src, dst, options):
        info = bake_normal_file(src, dst, **options)
        return result_line(info, f"k = {info['strength']:g}")

    return run_batch("bake-normal", args, plan, bake)
