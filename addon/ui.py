# SPDX-License-Identifier: GPL-3.0-or-later
"""(not built yet)"""


def register():
    pass


def unregister():
    pass
