# SPDX-License-Identifier: GPL-3.0-or-later
"""Make the bpy wheel's bundled OpenImageIO and oslquery importable in this venv.

Inside Blender the bundled site-packages folder is on the path already. With
the ``bpy`` wheel it is not, so ``make venv`` writes a ``.pth`` file that
*appends* it to sys.path (the venv's own numpy keeps precedence). This is the
launcher the conventions speak of; the add-on itself never changes sys.path.
"""

import glob
import os
import sysconfig


def main():
    purelib = sysconfig.get_paths()["purelib"]
    found = sorted(glob.glob(os.path.join(purelib, "bpy", "*", "python", "lib", "python3*", "site-packages")))
    if not found:
        raise SystemExit("bpy wheel not found in " + purelib)
    target = os.path.join(purelib, "zz_bumpkit_blender_bundle.pth")
    with open(target, "w", encoding="utf-8") as fh:
        fh.write(found[-1] + "\n")
    print("wrote", target, "->", found[-1])


if __name__ == "__main__":
    main()
