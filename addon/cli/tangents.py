# SPDX-License-Identifier: GPL-3.0-or-later
"""Command `tangents` (not built yet)."""


def add_parser(subparsers):
    subparsers.add_parser("tangents", help="(not built yet)")
