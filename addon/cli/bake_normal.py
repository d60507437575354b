# SPDX-License-Identifier: GPL-3.0-or-later
"""Command `bake-normal` (not built yet)."""


def add_parser(subparsers):
    subparsers.add_parser("bake-normal", help="(not built yet)")
