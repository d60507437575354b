# SPDX-License-Identifier: GPL-3.0-or-later
"""Command ``bake-curvature``: signed mean-curvature (cavity) maps from height maps.

Convex bright, concave dark, flat 0.5: ``0.5 + 0.5 * clip(kappa / K, -1, 1)``
with kappa the relief's mean curvature in object units^-1 and K the
curvature that reaches white (``--range``, or the 99th percentile of the map).
Batches, summary and exit codes as every bake.
"""

import argparse

from .batch import UsageError, run_batch
from .parsers import add_channel, add_wrap, command_parser
from .map_args import add_output_args, add_physical_args, check_finite, plan_physical, result_line

SUFFIX = "_curvature"
DEFAULT_BITS = 8

EPILOG = """\
examples:
  bake-curvature height.png -o cavity.png --height-scale 0.05 --texel-size 0.002
  bake-curvature height.png -o cavity.png --height-scale 0.05 --texel-size 0.002 --blur 0,2,8
  bake-curvature *.png --out-dir maps --height-scale 0.05 --texel-size 0.002 --range 50
kappa = mean curvature (k1 + k2) / 2, positive on bumps: a sphere cap of radius R gives 1/R.
"""


def _blurs(text):
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a list of numbers: {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("give at least one blur radius")
    return values


def add_parser(subparsers):
    p = command_parser(
        subparsers, "bake-curvature", "bake signed mean-curvature (cavity) maps from height maps",
        "Bake the signed mean curvature of the relief z = H h (object units) as an "
                    "image: convex bright, concave dark, 0.5 flat; 0.5 + 0.5 * clip(kappa / K, -1, 1). "
                    "Several --blur radii give the mean of the scales, each divided by its K.", EPILOG)
    add_output_args(p, SUFFIX, DEFAULT_BITS)
    add_physical_args(p, required=True)
    p.add_argument("--blur", type=_blurs, default=[0.0], metavar="S[,S...]",
                   help="Gaussian pre-blur radii (sigma, texels), one per scale (default 0: none)")
    p.add_argument("--range", dest="curvature_range", type=float, default=None, metavar="K",
                   help="curvature (object units^-1) that maps to white; default: per scale, "
                        "the 99th percentile of |kappa| (written in the header)")
    add_wrap(p)
    add_channel(p)
    p.set_defaults(func=run, _parser=p)
    return p


def plan(args):
    check_finite(args, ("height_scale", "texel_size", "curvature_range"), positive={"curvature_range": "--range"})
    for s in args.blur:
        if not s >= 0 or s == float("inf"):
            raise UsageError(f"--blur radii must be non-negative finite numbers (got {s})")
    return plan_physical(args, SUFFIX, DEFAULT_BITS,
                         dict(sigmas=tuple(args.blur), curvature_range=args.curvature_range))


def bake(src, dst, options):
    """One input: (src, dst, options) -> the one-line result."""
    from ..io.bake_maps import bake_curvature_file

    info = bake_curvature_file(src, dst, **options)
    ranges = ", ".join(f"{k:.4g}" for k in info["ranges"])
    return result_line(info, f"K = {ranges} per object unit")


def run(args):
    return run_batch("bake-curvature", args, plan, bake)
