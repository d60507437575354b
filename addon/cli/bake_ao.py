# SPDX-License-Identifier: GPL-3.0-or-later
"""Command ``bake-ao``: ambient occlusion maps from height maps.

The cosine-weighted fraction of the hemisphere over the relief (height scale
H, texel size X, object units) that no relief blocks within the radius, as
Cycles bakes AO with that AO distance. Batches, summary and exit codes as
every bake.
"""


from ..core import ao
from .batch import UsageError, run_batch
from .parsers import add_channel, add_wrap, command_parser
from .map_args import add_output_args, add_physical_args, check_finite, plan_physical, result_line

SUFFIX = "_ao"
DEFAULT_BITS = 8

EPILOG = """\
examples:
  bake-ao height.png -o ao.png --height-scale 0.05 --texel-size 0.002
  bake-ao height.png -o ao.png --height-scale 0.05 --texel-size 0.002 --radius 0.1 --directions 32
  bake-ao *.png --out-dir maps --height-scale 0.02 --texel-size 0.004 --bits 16
white = open sky (1), black = closed (0); cosine-weighted about the relief's normal.
"""


def add_parser(subparsers):
    p = command_parser(
        subparsers, "bake-ao", "bake ambient occlusion maps from height maps",
        "Bake ambient occlusion from height maps: per texel, the cosine-weighted "
                    "fraction of the hemisphere around the relief's normal not blocked by the "
                    "relief within --radius (horizon-based over --directions azimuths, a max "
                    "pyramid for far samples). Matches Cycles' AO bake with AO distance = radius.", EPILOG)
    add_output_args(p, SUFFIX, DEFAULT_BITS)
    add_physical_args(p, required=True)
    p.add_argument("--radius", type=float, default=None, metavar="R",
                   help=f"AO distance in object units (default {ao.DEFAULT_RADIUS_TEXELS:g} texels)")
    p.add_argument("--directions", type=int, default=16, metavar="N",
                   help="azimuths sampled, even (default 16)")
    add_wrap(p, "edges: repeat (the relief tiles, default) or clamp (the edge texel extends)")
    add_channel(p)
    p.set_defaults(func=run, _parser=p)
    return p


def plan(args):
    check_finite(args, ("height_scale", "texel_size", "radius"), positive={"radius": "--radius"})
    if args.directions < 2 or args.directions % 2:
        raise UsageError(f"--directions must be an even number of at least 2 (got {args.directions})")
    if args.radius is not None and args.radius < args.texel_size:
        raise UsageError(f"--radius {args.radius} is under one texel ({args.texel_size})")
    return plan_physical(args, SUFFIX, DEFAULT_BITS, dict(radius=args.radius, directions=args.directions))


def bake(src, dst, options):
    """One input: (src, dst, options) -> the one-line result."""
    from ..io.bake_maps import bake_ao_file

    info = bake_ao_file(src, dst, **options)
    return result_line(info, f"radius {info['radius']:.6g}, mean AO {info['mean']:.3f}")


def run(args):
    return run_batch("bake-ao", args, plan, bake)
