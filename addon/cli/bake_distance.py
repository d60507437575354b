# SPDX-License-Identifier: GPL-3.0-or-later
"""Command ``bake-distance``: height maps to distance-map atlases (PPDM).

``bake-distance HEIGHT [HEIGHT...] (-o OUT | --out-dir DIR) [--slices D]
[--size W] [--bits 8|16|32] [--wrap repeat|clamp] [--overwrite] [--channel R|G|B|A]``

Exit status: 0 every input baked, 1 any input failed (the others are still
baked; each failure is one line on stderr), 2 usage error (nothing baked).
``-o`` takes exactly one input; ``--out-dir`` names each output
``<stem>_distance.png`` (or the extension of ``--ext``). An existing output
or sidecar is refused (counted as a failure) unless ``--overwrite``; the
input itself is never replaced. Each output gets a sidecar
``<output stem>.json`` with the atlas layout.
"""

import os
import sys

from ..core.errors import BumpKitError


def add_parser(subparsers):
    p = subparsers.add_parser(
        "bake-distance",
        help="bake distance-map atlases (per-pixel displacement) from height maps",
        description="Bake the distance volume of each height map (Danielsson's transform) into a "
                    "2D atlas of slices, with the layout in the file's metadata and a sidecar JSON.",
    )
    p.add_argument("inputs", nargs="+", metavar="HEIGHT", help="height map(s): PNG, TIFF or EXR")
    out = p.add_mutually_exclusive_group()
    out.add_argument("-o", "--output", metavar="OUT", help="output file (one input only)")
    out.add_argument("--out-dir", metavar="DIR", help="output folder: <stem>_distance<ext> per input")
    p.add_argument("--ext", default=".png", choices=(".png", ".tif", ".exr"),
                   help="output format with --out-dir (default .png)")
    p.add_argument("--slices", type=int, default=16, metavar="D", help="depth slices (default 16)")
    p.add_argument("--size", type=int, default=None, metavar="W",
                   help="resample the height map to W x W texels first (default: its own size)")
    p.add_argument("--bits", type=int, default=16, choices=(8, 16, 32),
                   help="bit depth: 8 or 16 for PNG/TIFF, 16 (half) or 32 for EXR (default 16)")
    p.add_argument("--wrap", default="repeat", choices=("repeat", "clamp"),
                   help="edges: repeat (tiling, default) or clamp")
    p.add_argument("--channel", default=None, type=str.upper, choices=("R", "G", "B", "A"),
                   help="height from one channel instead of the luminance")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    p.set_defaults(func=run)
    return p


def _error(msg):
    print(f"bake-distance: {msg}", file=sys.stderr)


def plan_outputs(args):
    """``[(input, output)]`` or raise ValueError for a usage error."""
    if args.output is None and args.out_dir is None:
        raise ValueError("give -o OUT (one input) or --out-dir DIR")
    if args.output is not None:
        if len(args.inputs) != 1:
            raise ValueError(f"-o takes exactly one input, got {len(args.inputs)}; use --out-dir for a batch")
        return [(args.inputs[0], args.output)]
    if not os.path.isdir(args.out_dir):
        raise ValueError(f"--out-dir {args.out_dir}: no such folder")
    pairs = []
    seen = {}
    for path in args.inputs:
        stem = os.path.splitext(os.path.basename(path))[0]
        out = os.path.join(args.out_dir, stem + "_distance" + args.ext)
        if out in seen:
            raise ValueError(f"{path} and {seen[out]} would both write {out}")
        seen[out] = path
        pairs.append((path, out))
    return pairs


def run(args):
    if args.slices < 1 or args.slices > 256:
        _error(f"--slices must be between 1 and 256, got {args.slices}")
        return 2
    if args.size is not None and args.size < 1:
        _error(f"--size must be positive, got {args.size}")
        return 2
    try:
        pairs = plan_outputs(args)
    except ValueError as exc:
        _error(str(exc))
        return 2
    from .. import distance_maps
    from ..imageio import check_bits

    try:
        for _, dst in pairs:
            check_bits(dst, args.bits)
    except BumpKitError as exc:
        _error(str(exc))
        return 2

    status = 0
    for src, dst in pairs:
        try:
            layout = distance_maps.bake_distance_file(
                src, dst, slices=args.slices, size=args.size, bits=args.bits,
                overwrite=args.overwrite, channel=args.channel, wrap=args.wrap,
            )
        except BumpKitError as exc:
            _error(str(exc))
            status = 1
            continue
        print(f"{dst}: {layout['slices']} slices of {layout['tile_width']} x {layout['tile_height']} "
              f"({layout['atlas_width']} x {layout['atlas_height']} atlas), layout in "
              f"{distance_maps.sidecar_path(dst)}")
    return status
