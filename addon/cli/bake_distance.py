# SPDX-License-Identifier: GPL-3.0-or-later
"""Command `bake-distance` (not built yet)."""


def add_parser(subparsers):
    subparsers.add_parser("bake-distance", help="(not built yet)")
