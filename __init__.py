# SPDX-License-Identifier: GPL-3.0-or-later
"""BumpKit extension entry point: everything lives in the ``addon`` package."""

from . import addon


def register():
    addon.register()


def unregister():
    addon.unregister()
