# SPDX-License-Identifier: GPL-3.0-or-later
"""Parser pieces every baking command shares: the sub-command itself with its
inputs, the edge mode and the height channel. (Outputs, formats and bits:
:mod:`.map_args` and bake-normal.)"""

import argparse

from ..core import heightmap


#: The last line of every baking command's help.
EXIT_STATUS = "exit status: 0 all inputs baked, 1 any input failed, 2 usage error\n"


def command_parser(subparsers, name, summary, description, epilog, inputs=("HEIGHT", "height map(s)")):
    """The sub-command ``name`` with its positional inputs (PNG, TIFF or EXR); the
    exit-status line closes ``epilog``."""
    p = subparsers.add_parser(name, help=summary, description=description, epilog=epilog + EXIT_STATUS,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    metavar, what = inputs
    p.add_argument("inputs", nargs="+", metavar=metavar, help=f"{what}: PNG, TIFF or EXR")
    return p


def add_wrap(p, help_text="edges: repeat (tiling, default) or clamp"):
    p.add_argument("--wrap", choices=heightmap.WRAPS, default="repeat", help=help_text)


def add_channel(p):
    p.add_argument("--channel", choices=("R", "G", "B", "A"), type=str.upper, default=None,
                   help="height from one channel (default: single channel, or Rec.709 luminance)")


def add_outputs(p, out_dir_help, formats):
    """-o/--output for one input or --out-dir for many, and --format with --out-dir."""
    out = p.add_mutually_exclusive_group(required=True)
    out.add_argument("-o", "--output", metavar="OUT",
                     help="output file for a single input; the format follows the extension")
    out.add_argument("--out-dir", metavar="DIR", help=out_dir_help)
    p.add_argument("--format", choices=sorted(formats), default=None,
                   help="file format with --out-dir (default png)")


def add_batch_options(p, overwrite_help="replace existing outputs"):
    """--overwrite, -q, and the farm's --scheduler / --workers / --resume."""
    from . import farm

    p.add_argument("--overwrite", action="store_true", help=overwrite_help)
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    farm.add_options(p)
