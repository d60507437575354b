# SPDX-License-Identifier: GPL-3.0-or-later
"""Build a demo .blend with one plane per BumpKit technique, side by side.

    .venv/bin/python tools/make_demo_blend.py [-o out/demo.blend] [--height samples/bricks.png]
        [--height-scale 0.06] [--midlevel 1] [--techniques FLAT,BUMP,...] [--pack] [--overwrite]

Each technique row of ``addon/techniques.py`` with ``demo`` gets its own 2 x 2 plane
(with a text label) and a material made by ``addon.blender.materials.build_material``.
A technique whose build refuses the input (a BumpKitError) is reported and skipped; the
exit status is 0 when every technique was built, 1 when some were not, 2 for a usage error. The height image is packed with ``--pack`` so
the file can travel; otherwise it references the sample by absolute path.
"""

import argparse
import os
import sys

from paths import ROOT  # noqa: E402 - sets sys.path for addon and Blender's bundled modules

from addon import techniques  # noqa: E402 - after the path set-up above
from addon.core.errors import BumpKitError  # noqa: E402
from addon.spec import MaterialSpec  # noqa: E402

#: One plane per technique row with ``demo`` (CONE included; the Displace copy is the ground truth).
TECHNIQUES = techniques.ids(demo=True)


def _plane(bpy, name, x):
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(x, 0.0, 0.0))
    obj = bpy.context.active_object
    obj.name = name
    obj.data.name = name
    return obj


def _label(bpy, text, x):
    curve = bpy.data.curves.new("Label " + text, "FONT")
    curve.body = text.replace("_", " ").title()
    curve.size = 0.22
    curve.align_x = "CENTER"
    obj = bpy.data.objects.new("Label " + text, curve)
    obj.location = (x, -1.35, 0.0)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def build(out, height_path, height_scale=0.06, midlevel=1.0, techniques=TECHNIQUES, pack=False,
          overwrite=False):
    """Build and save the demo; returns (built, skipped) where skipped is [(technique, reason)]."""
    import bpy

    import addon
    from addon.blender import images

    out = os.path.abspath(out)
    if os.path.exists(out) and not overwrite:
        raise FileExistsError(f"{out}: exists; refusing to overwrite (ask with --overwrite)")
    if not os.path.isdir(os.path.dirname(out)):
        os.makedirs(os.path.dirname(out), exist_ok=True)

    bpy.ops.wm.read_factory_settings(use_empty=True)
    already = bool(getattr(addon, "_loaded", None))  # a caller that registered it keeps it
    addon.register()
    try:
        from addon.blender import materials
        from addon.blender.scene import add_camera, add_sun

        height = images.load_image(height_path, non_color=True)
        if pack:
            height.pack()

        built, skipped = [], []
        spacing = 2.6
        for i, tech in enumerate(techniques):
            x = (i - (len(techniques) - 1) / 2.0) * spacing
            obj = _plane(bpy, "BumpKit " + tech, x)
            _label(bpy, tech, x)
            try:
                materials.build_material(obj, MaterialSpec(tech, height, height_scale=height_scale,
                                                           midlevel=midlevel))
            except BumpKitError as exc:  # a refused input: report it and go on with the other techniques
                skipped.append((tech, str(exc)))
                continue
            if tech == "DISPLACE_MODIFIER":
                # the displaced copy stands in for the plane (both would show at one place)
                obj.hide_render = True
                obj.hide_set(True)
            built.append(tech)

        scene = bpy.context.scene
        width = len(techniques) * spacing
        # Looking down at 45 degrees: where parallax differs visibly from flat shading.
        add_camera(scene, "Demo Camera", (0.0, -width * 0.8, width * 0.8), (0.7854, 0.0, 0.0),
                   ortho_scale=width + 1.0)
        add_sun(scene, "Demo Sun", 3.0, (0.6, 0.2, 0.4))
        scene.render.resolution_x, scene.render.resolution_y = 1600, 400
        world = bpy.data.worlds.new("Demo World")
        world.color = (0.05, 0.05, 0.05)
        scene.world = world
        # Baked maps (normal maps, distance atlases) exist only in memory: pack them,
        # or the saved file would reopen with empty images.
        for image in bpy.data.images:
            made_here = image.source == "GENERATED" and image.generated_type == "BLANK"
            if image.packed_file is None and (made_here or image.is_dirty):
                image.pack()  # Blender's own UV / colour grids regenerate on load: not packed
        bpy.ops.wm.save_as_mainfile(filepath=out, check_existing=False, copy=False)
        return built, skipped
    finally:
        if not already:
            addon.unregister()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default=os.path.join(ROOT, "out", "demo.blend"))
    parser.add_argument("--height", default=os.path.join(ROOT, "samples", "bricks.png"))
    parser.add_argument("--height-scale", type=float, default=0.06)
    parser.add_argument("--midlevel", type=float, default=1.0)
    parser.add_argument("--techniques", default=",".join(TECHNIQUES))
    parser.add_argument("--pack", action="store_true", help="pack the height image into the .blend")
    parser.add_argument("--overwrite", action="store_true")
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    techniques = [t.strip().upper() for t in args.techniques.split(",") if t.strip()]
    bad = [t for t in techniques if t not in TECHNIQUES]
    if bad or not techniques:
        print(f"error: unknown technique(s) {', '.join(bad) or '(none given)'}; "
              f"choose from {', '.join(TECHNIQUES)}", file=sys.stderr)
        return 2
    try:
        built, skipped = build(args.output, args.height, args.height_scale, args.midlevel, techniques,
                               args.pack, args.overwrite)
    except (BumpKitError, OSError) as exc:  # refused input, existing output, unwritable folder
        print(f"error: {exc}", file=sys.stderr)
        return 1
    for tech, reason in skipped:
        print(f"unavailable: {tech}: {reason}", file=sys.stderr)
    print(f"wrote {os.path.abspath(args.output)}: {len(built)} of {len(techniques)} techniques built"
          + (f" ({', '.join(built)})" if built else ""))
    return 0 if not skipped else 1


if __name__ == "__main__":
    sys.exit(main())
