# SPDX-License-Identifier: GPL-3.0-or-later
"""Command `compare` (not built yet)."""


def add_parser(subparsers):
    subparsers.add_parser("compare", help="(not built yet)")
