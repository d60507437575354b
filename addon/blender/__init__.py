# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender glue: images, meshes, materials, node groups, OSL, version shims."""
