# SPDX-License-Identifier: GPL-3.0-or-later
"""Command ``bake-distance``: height maps to distance-map atlases (PPDM), many at a time.

Same rules as ``bake-normal`` (outputs planned by addon/cli/map_args.py,
as there): each input is baked on its own, a bad one is reported
and the rest go on; exit status 0 when every input succeeded, 1 when any
failed, 2 for a usage error (nothing is read or written then). ``-o`` takes
one input; ``--out-dir`` (created if missing) names each output
``<stem>_distance.<format>``. An existing output or sidecar is refused (a
failure) unless ``--overwrite``; the input itself is never replaced.
Progress goes to stderr, the summary to stdout. Each output gets a sidecar
``<output stem>.json`` with the atlas layout, also stored in the file's
metadata.
"""

import os

from . import farm
from .parsers import add_batch_options, add_channel, add_outputs, add_wrap, command_parser
from .batch import UsageError, run_batch
from .map_args import FORMAT_BITS, plan_outputs

EPILOG = """\
examples:
  bake-distance height.png -o height_distance.png
  bake-distance height.png -o dist.exr --slices 32 --size 256
  bake-distance *.png --out-dir maps --bits 8
"""


def add_parser(subparsers):
    p = command_parser(
        subparsers, "bake-distance", "bake distance-map atlases (per-pixel displacement) from height maps",
        "Bake the distance volume of each height map (Danielsson's Euclidean distance "
                    "transform; W x H x D voxels, solid below the relief) into a 2D atlas of D slices "
                    "side by side, distance / D in [0, 1], with the layout in the file's metadata and "
                    "a sidecar JSON (docs/conventions.md).", EPILOG)
    add_outputs(p, "write <stem>_distance.<ext> into DIR", FORMAT_BITS)
    p.add_argument("--slices", type=int, default=16, metavar="D", help="depth slices D (default 16)")
    p.add_argument("--size", type=int, default=None, metavar="W",
                   help="resample the height map to W x W texels first (default: its own size, "
                        "shrunk to at most 512 a side; finer volumes follow narrow grooves better)")
    p.add_argument("--bits", type=int, choices=(8, 16, 32), default=None,
                   help="8 or 16-bit integer, or 32 float (default 16; 32 for EXR; 16 in EXR = half)")
    add_wrap(p, "edges: repeat (tiling, default: distances see across the edges) or clamp")
    add_channel(p)
    add_batch_options(p, "replace existing outputs and sidecars")
    p.set_defaults(func=run, _parser=p)
    return p


def plan(args):
    """Check the arguments and list ``(input, output)`` pairs; raises UsageError.

    Returns ``(pairs, options)``: options are the keyword arguments of
    :func:`addon.distance_maps.bake_distance_file`.
    """
    if args.output and len(args.inputs) != 1:
        raise UsageError(f"-o takes exactly one input ({len(args.inputs)} given); use --out-dir for many")
    if args.output and args.format:
        raise UsageError("--format is for --out-dir; with -o the format follows the extension")
    if not 1 <= args.slices <= 256:
        raise UsageError(f"--slices must be between 1 and 256 (got {args.slices})")
    if args.size is not None and args.size < 1:
        raise UsageError(f"--size must be positive (got {args.size})")
    pairs, bits = plan_outputs(args, "_distance", 16)
    options = dict(slices=args.slices, size=args.size, bits=bits, overwrite=args.overwrite,
                   channel=args.channel, wrap=args.wrap)
    return pairs, options


def run(args):
    """Bake every input; returns the exit status (0, 1 or 2)."""
    from ..core import distance as distance_core
    from ..core.errors import BumpKitError
    from ..io import distance_maps

    def bake(src, dst, options):
        notes = []
        layout = distance_maps.bake_distance_file(src, dst, notes=notes, **options)
        return (f"{layout['slices']} slices of {layout['tile_width']} x {layout['tile_height']} "
                f"({layout['atlas_width']} x {layout['atlas_height']} atlas), "
                f"layout in {distance_maps.sidecar_path(dst)}" + "".join(f"; warning: {n}" for n in notes))

    def complete(dst):
        """The atlas decodes whole and its sidecar holds the layout in its metadata."""
        side = distance_maps.sidecar_path(dst)
        if not farm.image_complete(dst) or not os.path.isfile(side):
            return False
        try:
            with open(side, encoding="utf-8") as fh:
                layout = distance_core.layout_from_json(fh.read())
            return layout == distance_maps.read_layout(dst)
        except (BumpKitError, ValueError):
            return False

    return run_batch("bake-distance", args, plan, bake, complete)
