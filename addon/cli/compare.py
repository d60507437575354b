# SPDX-License-Identifier: GPL-3.0-or-later
"""Command ``compare HEIGHT --out DIR``: every technique against the Displace modifier.

Exit status: 0 everything asked for was rendered and written; 1 an input
failed (an unusable height map or colour image, existing outputs without
``--overwrite``, a technique whose material refuses the options: the others
are still rendered); 2 usage. SIGINT / SIGTERM stop the run after the
current render: the comparison scene and every partial file are removed,
nothing new appears under a final name, and ``Interrupted`` goes up to
``addon.cli.main`` (exit 130 / 143). Progress goes to stderr, the paths of
the results to stdout.
"""

import argparse
import os
import sys

from .. import techniques
from ..core.errors import BumpKitError
from .signals import stop_on_signals

#: The comparison's columns (the technique table's rows with ``compared``).
_TECHNIQUES = techniques.keys(compared=True)



def _exact_search(text):
    """--exact-search: auto -> -1, off -> 0, else a whole number of cells >= 1."""
    word = text.strip().lower()
    if word in ("auto", "off"):
        return -1 if word == "auto" else 0
    try:
        cells = int(word)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not auto, off or a whole number of cells") from None
    if not 1 <= cells <= 1024:
        raise argparse.ArgumentTypeError(f"{cells} cells is outside 1 to 1024")
    return cells

def _list(text, kind, allowed=None):
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise ValueError(f"--{kind}: empty list")
    if allowed is not None:
        bad = [x for x in items if x not in allowed]
        if bad:
            raise ValueError(f"--{kind}: unknown {', '.join(bad)}; choose from {', '.join(allowed)}")
    return items


def add_parser(subparsers):
    p = subparsers.add_parser(
        "compare",
        help="render every technique and Blender's Displace modifier; sheets and metrics",
        description="Render the same height map with every technique and with Blender's Displace "
                    "modifier (ground truth), per view angle; write every render, contact_sheet.png, "
                    "error_sheet.png, metrics.json and metrics.md into DIR.",
    )
    p.add_argument("height", metavar="HEIGHT", help="height map (PNG, TIFF or EXR; white is high)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    p.add_argument("--engine", default="cycles", choices=("cycles", "eevee", "both"))
    p.add_argument("--angles", default="90,60,45,30,15",
                   help="camera elevations above the surface, degrees (default 90,60,45,30,15)")
    p.add_argument("--techniques", default=",".join(_TECHNIQUES),
                   help=f"comma-separated, from {','.join(_TECHNIQUES)} (default all)")
    p.add_argument("--height-scale", type=float, default=0.05, metavar="H",
                   help="relief depth in object units (default 0.05; the surface is 2 x 2 units)")
    p.add_argument("--midlevel", type=float, default=1.0, help="height that stays on the polygon (default 1)")
    p.add_argument("--uv-scale", type=float, default=1.0, metavar="S", help="UV tiling factor (default 1)")
    p.add_argument("--surface", default="plane", choices=("plane", "sphere", "cylinder"))
    p.add_argument("--resolution", type=int, default=64, metavar="PX", help="render size in pixels (default 64)")
    p.add_argument("--samples", type=int, default=4, metavar="N", help="render samples (default 4)")
    p.add_argument("--steps", type=int, default=32, help="ray-march steps (relief, POM maximum; default 32)")
    p.add_argument("--min-steps", type=int, default=8, help="POM steps at normal incidence (default 8)")
    p.add_argument("--refine-steps", type=int, default=6, help="relief bisection steps (default 6)")
    p.add_argument("--color", metavar="IMAGE", default=None,
                   help="base-colour texture, checked like the height map (default: BumpKit's own UV checker, "
                        "8 x 8 cells, hue by cell, dark cell borders, so any UV shift moves visible edges)")
    p.add_argument("--shadow", default="disc", choices=("none", "hard", "soft", "disc"),
                   help="self-shadowing of the parallax family and PPDM toward the sun; disc: the fraction "
                        "of the sun's disc (its Angle) seen over the relief, as Cycles shades it (default disc)")
    p.add_argument("--shadow-steps", type=int, default=16, help="samples of the march toward the sun (default 16)")
    p.add_argument("--exact-search", default="auto", metavar="auto|off|CELLS", type=_exact_search,
                   help="EXACT: search the descent every CELLS cells on the triangles before walking the cells "
                        "(far fewer reads on large maps; misses features thinner than CELLS cells along a ray). "
                        "auto (default): half the texels one pixel spans, where that is 2 or more, else off")
    p.add_argument("--occlusion", default="height", choices=("none", "height"),
                   help="height: the world's light times the ambient occlusion baked from the height, at the "
                        "marched UV, for the marching techniques (default height); see --relief-light")
    p.add_argument("--relief-light", default="on", choices=("on", "off"),
                   help="with --shadow disc and --occlusion height: the light the relief bounces onto itself, "
                        "gathered from its horizons, and its glossy reflection (default on); off: the relief adds "
                        "no light of its own")
    p.add_argument("--shading", default="lit", choices=("lit", "emission"),
                   help="lit: the materials under a sun and world (default); emission: base colour only, "
                        "which measures where each technique's UV lands")
    p.add_argument("--lighting", default="both", choices=("sun", "world", "both"),
                   help="lit shading: the sun alone, the grey world alone, or both (default)")
    p.add_argument("--reference-shadows", default="on", choices=("on", "off"),
                   help="shadow rays of the references (Displace plane, Cycles displacement): off removes "
                        "their cast shadows, also onto themselves (default on)")
    p.add_argument("--reference-shading", default="auto", choices=("auto", "flat", "smooth"),
                   help="face shading of the references: flat, the facets' own normals (the truth for the "
                        "relief, see docs/comparison.md), or smooth; auto (default): flat on the plane, "
                        "smooth on the sphere and cylinder, whose base polygons stand for a curved surface")
    p.add_argument("--wrap", default="repeat", choices=("repeat", "clamp"),
                   help="texture edges: repeat (default) or clamp, where rays that leave the texture see "
                        "nothing, so the marched silhouettes follow the Displace plane's outline "
                        "(plane surface, UV scale 1)")
    p.add_argument("--no-cycles-displacement", action="store_true",
                   help="skip the second reference (Cycles material displacement)")
    p.add_argument("--tangents", metavar="METHODS", default=None,
                   help="instead: compare tangent methods (comma-separated, from "
                        f"{','.join(mesh_methods())}) on a sphere, a sheared-UV plane and mirrored UV "
                        "islands, each normal-mapped surface against the Displace modifier's normals; "
                        "writes tangents.md, tangents.json and the normal renders into DIR")
    p.add_argument("--hybrid", default=None, choices=("alpha", "blue"),
                   help="HEIGHT is a hybrid map: its alpha or blue is the height, and the marching "
                        "techniques shade with its normal (the one texture)")
    p.add_argument("--dicing-rate", type=float, default=1.0, metavar="PX",
                   help="displace_adaptive: Cycles' adaptive subdivision polygon size in pixels (default 1)")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs in DIR")
    p.set_defaults(func=run)
    return p


def mesh_methods():
    """The tangent methods (the mesh glue's list; no bpy needed for the names)."""
    from ..core import tangents as core_tangents

    return core_tangents.METHODS + ("MIKKTSPACE",)


def _run_tangents(args):
    try:
        methods = tuple(m.upper() for m in _list(args.tangents, "tangents", None))
    except ValueError as exc:
        print(f"bumpkit compare: {exc}", file=sys.stderr)
        return 2
    from ..compare import stderr_progress
    from ..compare.tangents import TangentOptions, run_tangent_comparison

    options = TangentOptions(height_path=args.height, out_dir=args.out, methods=methods,
                             height_scale=args.height_scale, resolution=max(args.resolution, 16),
                             overwrite=args.overwrite, progress=stderr_progress)
    try:
        options.check()
        run_tangent_comparison(options)
    except BumpKitError as exc:
        print(f"bumpkit compare: {exc}", file=sys.stderr)
        return 1
    print(f"table:         {os.path.join(args.out, 'tangents.md')}")
    return 0


def run(args):
    if args.tangents is not None:
        try:
            import bpy  # noqa: F401 - the comparison renders with Blender
        except ImportError:
            print("bumpkit compare: needs Blender (bpy)", file=sys.stderr)
            return 1
        return _run_tangents(args)
    try:
        angles = tuple(float(a) for a in _list(args.angles, "angles"))
        techniques = tuple(_list(args.techniques, "techniques", _TECHNIQUES))
    except ValueError as exc:
        print(f"bumpkit compare: {exc}", file=sys.stderr)
        return 2
    angles = tuple(int(a) if a == int(a) else a for a in angles)
    engines = ("cycles", "eevee") if args.engine == "both" else (args.engine,)

    try:
        import bpy  # noqa: F401 - the comparison renders with Blender
    except ImportError:
        print("bumpkit compare: needs Blender (bpy); run it through the project's .venv "
              "or `blender -b -c bumpkit compare ...`", file=sys.stderr)
        return 1
    from .. import compare

    options = compare.CompareOptions(
        height_path=args.height, out_dir=args.out, engines=engines, angles=angles,
        techniques=techniques, height_scale=args.height_scale, midlevel=args.midlevel,
        uv_scale=args.uv_scale, surface=args.surface, resolution=args.resolution,
        samples=args.samples, color_path=args.color, overwrite=args.overwrite,
        steps=args.steps, min_steps=args.min_steps, refine_steps=args.refine_steps,
        cycles_displacement=not args.no_cycles_displacement, shadow=args.shadow.upper(),
        shadow_steps=args.shadow_steps, occlusion=args.occlusion.upper(),
        shading=args.shading.upper(), lighting=args.lighting.upper(),
        reference_shadows=args.reference_shadows == "on", reference_shading=args.reference_shading.upper(),
        wrap=args.wrap.upper(), hybrid=args.hybrid.upper() if args.hybrid else None,
        dicing_rate=args.dicing_rate, relief_light=args.relief_light == "on", exact_search=args.exact_search,
        progress=compare.stderr_progress,
    )
    try:
        options.check()
    except BumpKitError as exc:
        print(f"bumpkit compare: {exc}", file=sys.stderr)
        return 2
    try:
        with stop_on_signals():
            result = compare.run_comparison(options)
    except BumpKitError as exc:
        print(f"bumpkit compare: {exc}", file=sys.stderr)
        return 1
    print(f"contact sheet: {result.contact_sheet}")
    print(f"error sheet:   {result.error_sheet}")
    print(f"metrics:       {result.metrics_json}")
    print(f"table:         {result.metrics_md}")
    if result.unavailable:
        for tech, why in result.unavailable.items():
            print(f"bumpkit compare: {tech} not rendered: {why}", file=sys.stderr)
        return 1
    return 0
