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
    """Run the command line; returns the exit status.

    Every command runs with SIGINT / SIGTERM turned into
    :class:`~addon.core.errors.Interrupted` (:mod:`.signals`) and with
    standard streams that cannot fail (:mod:`.streams`). An interrupted run
    prints ``interrupted: N of M done`` and returns 130 (SIGINT) or 143
    (SIGTERM), never 0.
    """
    from ..core.errors import Interrupted
    from .signals import stop_on_signals
    from .streams import tolerant_streams

    with tolerant_streams():
        parser = build_parser()
        try:
            args = parser.parse_args(sys.argv[1:] if argv is None else list(argv))
        except SystemExit as exc:  # argparse: 2 for usage errors, 0 for --help
            return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        if not getattr(args, "func", None):
            parser.print_help(sys.stderr)
            return 2
        try:
            with stop_on_signals():
                return int(args.func(args) or 0)
        except (Interrupted, KeyboardInterrupt) as exc:
            code = exc.exit_code if isinstance(exc, Interrupted) else 130
            progress = getattr(exc, "progress", None)
            done = f"{progress[0]} of {progress[1]} done" if progress else "stopped before it finished"
            print(f"bumpkit {args.command}: interrupted: {done}", file=sys.stderr, flush=True)
            return code
