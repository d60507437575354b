# SPDX-License-Identifier: GPL-3.0-or-later
"""Command ``bake-height``: normal maps (or hybrid maps) integrated back into height maps.

Give the options the normal map was baked with (method, strength or height
scale with texel size, edges, convention, invert): the result is the height
bake-normal started from, up to a constant. Batches, summary and exit codes as
every bake: 0 all succeeded, 1 any failed, 2 usage error.
"""


from ..core import heightmap, integrate
from .batch import UsageError, run_batch
from .parsers import add_wrap, command_parser
from .map_args import add_output_args, add_physical_args, check_finite, plan_outputs, result_line

SUFFIX = "_height"
DEFAULT_BITS = 16

EPILOG = """\
examples:
  bake-height normal.png -o height.png --strength 4
  bake-height normal.png -o height.png --height-scale 0.05 --texel-size 0.002 --wrap clamp
  bake-height maps/*_normal.png --out-dir heights --method sobel --format exr
the stored height: the lowest texel is 0 and the scale is kept (--fit offset), so the
map is used with the height scale printed and written in its header (bumpkit:height_scale);
it is divided by its range only when that exceeds 1; --fit stretch always fills [0, 1].
"""


def add_parser(subparsers):
    p = command_parser(
        subparsers, "bake-height", "integrate normal maps back into height maps",
        "Integrate tangent-space normal maps (or hybrid maps) into height maps: the "
                    "least-squares height whose slopes, taken with --method and --wrap, are the "
                    "map's (Fourier solve for repeat edges, cosine (Neumann) solve for clamp). "
                    "The depth of the relief is printed and written in the file's header.",
        EPILOG, inputs=("NORMAL", "normal or hybrid map(s)"))
    add_output_args(p, SUFFIX, DEFAULT_BITS)
    p.add_argument("--method", choices=heightmap.METHODS, default="central",
                   help="the slope estimate the map was baked with (default central)")
    p.add_argument("--strength", type=float, default=None, metavar="K",
                   help="the bake's strength k (default 1); or give --height-scale and --texel-size")
    add_physical_args(p, required=False)
    add_wrap(p, "edges: repeat (tiling, Fourier solve; default) or clamp (free edges)")
    p.add_argument("--invert", action="store_true", help="the map was baked from a depth map")
    p.add_argument("--convention", choices=heightmap.CONVENTIONS, default="opengl",
                   help="opengl (Blender, default) or directx (G flipped)")
    p.add_argument("--hybrid", choices=heightmap.HYBRIDS, default="none",
                   help="the input is a hybrid map (alpha: RGB normal + A; blue: RG normal + B)")
    p.add_argument("--fit", choices=integrate.FITS, default="offset",
                   help="offset: lowest texel 0, scale kept (default); stretch: fill [0, 1]")
    p.set_defaults(func=run, _parser=p)
    return p


def plan(args):
    if args.strength is not None and (args.height_scale is not None or args.texel_size is not None):
        raise UsageError("give either --strength or --height-scale with --texel-size, not both")
    if (args.height_scale is None) != (args.texel_size is None):
        raise UsageError("--height-scale and --texel-size go together")
    check_finite(args, ("strength", "height_scale", "texel_size"))
    if args.strength == 0 or args.height_scale == 0:
        raise UsageError("the strength must not be 0: a flat normal map holds no height")
    pairs, bits = plan_outputs(args, SUFFIX, DEFAULT_BITS)
    options = dict(method=args.method, wrap=args.wrap, invert=args.invert, convention=args.convention,
                   hybrid=args.hybrid, fit=args.fit, bits=bits, overwrite=args.overwrite,
                   strength=args.strength, height_scale=args.height_scale, texel_size=args.texel_size)
    return pairs, options


def bake(src, dst, options):
    """One input: (src, dst, options) -> the one-line result."""
    from ..io.bake_maps import bake_height_file

    info = bake_height_file(src, dst, **options)
    return result_line(info, f"depth {info['depth']:.6g} {info['units']}, use height scale "
                             f"{info['use_height_scale']:.6g}")


def run(args):
    return run_batch("bake-height", args, plan, bake)
