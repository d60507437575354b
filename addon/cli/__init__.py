# SPDX-License-Identifier: GPL-3.0-or-later
"""BumpKit command line: ``python -m addon COMMAND ...`` or ``blender -b -c bumpkit COMMAND ...``.

Each command lives in its own module with ``add_parser(subparsers)``; the
parser sets ``func`` to a callable taking the parsed arguments and returning
the exit status: 0 all succeeded, 1 any input failed, 2 usage error.
"""

import argparse
import importlib
import sys

_COMMANDS = ("bake_normal", "tangents", "bake_distance", "compare", "bake_height", "bake_ao", "bake_curvature")


def build_parser():
    parser = argparse.ArgumentParser(
        prog="bumpkit",
        description="BumpKit: normal, hybrid, height, AO, curvature and distance maps, tangent frames, comparisons.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMANDS:
        importlib.import_module("." + name, __package__).add_parser(sub)
    return parser


def main(argv=None):
    """Run the command line; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(sys.argv[1:] if argv is None else list(argv))
    except SystemExit as exc:  # argparse: 2 for usage errors, 0 for --help
        return int(exc.code or 0)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    return int(args.func(args) or 0)
