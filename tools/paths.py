# SPDX-License-Identifier: GPL-3.0-or-later
"""The paths the tools set when run as scripts (the add-on itself never changes sys.path).

Importing this module puts the repository root first on ``sys.path`` (for
``addon``) and appends the bpy wheel's bundled site-packages (Blender's own
OpenImageIO and oslquery), as ``tools/bundle_pth.py`` does for the venv.
"""

import glob
import os
import sys
import sysconfig

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def setup():
    if ROOT not in sys.path:
        sys.path.insert(0, ROOT)
    found = sorted(glob.glob(os.path.join(sysconfig.get_paths()["purelib"], "bpy", "*", "python", "lib",
                                          "python3*", "site-packages")))
    if found and found[-1] not in sys.path:
        sys.path.append(found[-1])
    return ROOT


setup()
