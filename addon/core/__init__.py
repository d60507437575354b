# SPDX-License-Identifier: GPL-3.0-or-later
"""Numpy-only core of BumpKit. Nothing in this package may import bpy."""
