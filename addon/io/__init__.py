# SPDX-License-Identifier: GPL-3.0-or-later
"""Files without Blender: image I/O through OpenImageIO, the file bakes."""
