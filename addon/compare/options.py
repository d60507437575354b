# SPDX-License-Identifier: GPL-3.0-or-later
"""What one comparison is asked to do: :class:`CompareOptions`, output names, input checks.

No bpy here: the command line checks its options and inputs before Blender
starts rendering.
"""

import math
import os
import shlex
from dataclasses import dataclass

from .. import techniques as _techniques
from ..core.errors import BumpKitError, ImageReadError, InvalidImageError, OutputExistsError, check_choices
from ..core.image import check_finite, normalize_pixels
from ..io import imageio

ENGINES = ("cycles", "eevee")
#: The compared techniques, lower case, in table order (``addon/techniques.py``).
TECHNIQUES = _techniques.keys(compared=True)
GROUND_TRUTH = "displace"
CYCLES_DISPLACEMENT = "cycles_displacement"
#: The references: rendered as geometry, with the reference options below.
REFERENCES = (GROUND_TRUTH, CYCLES_DISPLACEMENT)
SURFACES = ("plane", "sphere", "cylinder")
# Self-shadowing of the parallax family and PPDM toward the scene's sun.
SHADOWS = ("NONE", "HARD", "SOFT", "DISC")
# Occlusion of the world light for the marching techniques (HEIGHT: baked from the height map).
OCCLUSIONS = ("NONE", "HEIGHT")
# LIT: the materials as built (Principled BSDF under the sun and/or world).
# EMISSION: each material's base colour as emission, so a render shows only
# where each pixel's UV lands (the UV accuracy of the technique, no shading).
SHADINGS = ("LIT", "EMISSION")
# Which lights a LIT render has: the sun, the world, or both.
LIGHTINGS = ("SUN", "WORLD", "BOTH")
# Shading of the references' faces: FLAT (the facets' own normals) or SMOOTH (interpolated);
# AUTO is FLAT on the plane and SMOOTH on the sphere and cylinder, whose coarse base polygons
# stand for a curved surface (the techniques' copies shade them smooth too).
REFERENCE_SHADINGS = ("AUTO", "FLAT", "SMOOTH")
WRAPS = ("REPEAT", "CLAMP")
DEFAULT_ANGLES = (90, 60, 45, 30, 15)
OUTPUT_FILES = ("contact_sheet.png", "error_sheet.png", "metrics.json", "metrics.md")
RESULT_KEYS = ("technique", "engine", "angle", "psnr", "ssim", "rmse", "psnr_inside", "ssim_inside",
               "psnr_inside_mean", "render_seconds", "peak_memory_mb", "vertices")


@dataclass
class CompareOptions:
    """Everything one comparison needs (the command line's options)."""

    height_path: str
    out_dir: str
    engines: tuple = ("cycles",)
    angles: tuple = DEFAULT_ANGLES
    techniques: tuple = TECHNIQUES
    height_scale: float = 0.05
    midlevel: float = 1.0
    uv_scale: float = 1.0
    surface: str = "plane"
    resolution: int = 64
    samples: int = 4
    color_path: str = None
    overwrite: bool = False
    steps: int = 32
    min_steps: int = 8
    refine_steps: int = 6
    cycles_displacement: bool = True
    # The closest to the Displace plane measured (docs/comparison.md, "Sun-disc shadows"): on by default.
    shadow: str = "DISC"
    shadow_steps: int = 16
    #: EXACT's search step in cells (spec.March.search_steps from it): -1 auto (scene.exact_search_cells), 0 off.
    exact_search: int = -1
    occlusion: str = "HEIGHT"
    #: The relief's own light (bounce and glossy, blender/lighting.py) with DISC and HEIGHT.
    relief_light: bool = True
    shading: str = "LIT"
    lighting: str = "BOTH"
    reference_shadows: bool = True
    reference_shading: str = "AUTO"
    wrap: str = "REPEAT"
    keep_scene: bool = False
    progress: object = None
    #: "ALPHA" / "BLUE": the height file is a hybrid map (its alpha / blue is the height); None: a height map.
    hybrid: str = None
    #: displace_adaptive: Cycles' adaptive subdivision polygon size, pixels.
    dicing_rate: float = 1.0

    def check(self):
        """Raise BumpKitError for options that cannot work (before any file is read)."""
        if not self.engines:
            raise BumpKitError("no engine given; use cycles, eevee or both")
        for e in self.engines:
            if e not in ENGINES:
                raise BumpKitError(f"unknown engine {e!r}; use one of {', '.join(ENGINES)} or both")
        if not self.angles:
            raise BumpKitError("no view angle given")
        for a in self.angles:
            if not (0.0 < float(a) <= 90.0):
                raise BumpKitError(f"view angle {a} is not an elevation in (0, 90] degrees")
        if len(set(self.angles)) != len(self.angles):
            raise BumpKitError(f"view angles repeat: {list(self.angles)}")
        check_choices(self.techniques, TECHNIQUES, "technique")
        for value, allowed, what in ((self.shadow, SHADOWS, "shadow"), (self.occlusion, OCCLUSIONS, "occlusion"),
                                     (self.shading, SHADINGS, "shading"),
                                     (self.surface, SURFACES, "surface"), (self.lighting, LIGHTINGS, "lighting"),
                                     (self.reference_shading, REFERENCE_SHADINGS, "reference shading"),
                                     (self.wrap, WRAPS, "wrap")):
            if value not in allowed:
                raise BumpKitError(f"unknown {what} {value!r}; use one of {', '.join(allowed)}")
        if not (math.isfinite(self.height_scale) and self.height_scale >= 0.0):
            raise BumpKitError(f"height scale {self.height_scale} must be a finite number >= 0")
        if not (0.0 <= self.midlevel <= 1.0):
            raise BumpKitError(f"midlevel {self.midlevel} is not in [0, 1]")
        if not (math.isfinite(self.uv_scale) and self.uv_scale > 0.0):
            raise BumpKitError(f"UV scale {self.uv_scale} must be > 0")
        if self.wrap == "CLAMP" and (self.uv_scale != 1.0 or self.surface != "plane"):
            # A clamped texture covers the plane once: its edges are the plane's edges.
            raise BumpKitError("wrap clamp compares silhouettes at the texture's edges: it needs "
                               "the plane surface with UV scale 1")
        if not (8 <= self.resolution <= 4096):
            raise BumpKitError(f"resolution {self.resolution} px is outside 8 to 4096")
        if not (1 <= self.shadow_steps <= 1024):
            raise BumpKitError(f"shadow steps {self.shadow_steps} is outside 1 to 1024")
        if not (isinstance(self.exact_search, int) and -1 <= self.exact_search <= 1024):
            raise BumpKitError(f"exact search {self.exact_search!r} is not -1 (auto), 0 (off) or 1 to 1024 cells")
        if not (1 <= self.samples <= 4096):
            raise BumpKitError(f"samples {self.samples} is outside 1 to 4096")
        if self.hybrid not in (None, "ALPHA", "BLUE"):
            raise BumpKitError(f"unknown hybrid channel {self.hybrid!r}; use ALPHA or BLUE")
        if not (math.isfinite(self.dicing_rate) and 0.1 <= self.dicing_rate <= 1000.0):
            raise BumpKitError(f"dicing rate {self.dicing_rate} px is outside 0.1 to 1000")


def reference_shading(options):
    """FLAT or SMOOTH: the references' face shading (AUTO resolved by the surface)."""
    if options.reference_shading != "AUTO":
        return options.reference_shading
    return "FLAT" if options.surface == "plane" else "SMOOTH"


def angle_label(angle):
    a = float(angle)
    return f"{int(a):02d}" if a == int(a) else f"{a:g}".replace(".", "p")


def render_name(engine, angle, technique):
    """File name of one render, e.g. ``cycles_45_pom.png``."""
    return f"{engine}_{angle_label(angle)}_{technique}.png"


def columns(options):
    """Techniques per engine in sheet order: ground truth first."""
    out = {}
    for engine in options.engines:
        cols = [GROUND_TRUTH]
        if engine == "cycles" and options.cycles_displacement:
            cols.append(CYCLES_DISPLACEMENT)
        # A technique shows in the engines its row names (displace_adaptive: Cycles only).
        cols.extend(t for t in options.techniques if engine in _techniques.get(t).engines)
        out[engine] = cols
    return out


def output_names(options):
    """Every file name the comparison writes into its folder (renders first)."""
    names = [render_name(engine, angle, tech)
             for engine, cols in columns(options).items() for angle in options.angles for tech in cols]
    return names + list(OUTPUT_FILES)


def planned_outputs(options):
    """Every file the comparison will write, as paths."""
    return [os.path.join(options.out_dir, n) for n in output_names(options)]


def check_outputs(options):
    """Refuse to replace any existing output unless ``overwrite`` (nothing is touched)."""
    if os.path.exists(options.out_dir) and not os.path.isdir(options.out_dir):
        raise OutputExistsError(f"{options.out_dir}: exists and is not a folder")
    if options.overwrite:
        return
    existing = [p for p in planned_outputs(options) if os.path.exists(p)]
    if existing:
        more = f" and {len(existing) - 1} more" if len(existing) > 1 else ""
        raise OutputExistsError(
            f"{existing[0]}{more}: exists; refusing to overwrite (ask with --overwrite)"
        )


def check_image_file(path, role):
    """Refuse an image input that cannot be used, before anything renders.

    The same checks for the height map and the colour image: not a regular
    file, missing, unsupported, empty, truncated (``imageio.read_image``), or
    holding NaN / infinite values. Raises ImageReadError / InvalidImageError
    naming the file and its role.
    """
    if not os.path.exists(path):
        raise ImageReadError(f"{path}: no such file ({role})")
    if not os.path.isfile(path):
        raise ImageReadError(f"{path}: not a regular file ({role})")
    try:
        data = imageio.read_image(path)
    except ImageReadError as exc:
        raise ImageReadError(f"{exc} ({role})") from exc
    try:
        check_finite(normalize_pixels(data.pixels), path)
    except InvalidImageError as exc:
        raise InvalidImageError(f"{exc} ({role})") from exc


def check_inputs(options):
    """Options, both image inputs and the outputs, in that order (raises BumpKitError)."""
    options.check()
    check_image_file(options.height_path, "height map")
    if options.color_path:
        check_image_file(options.color_path, "colour image")
    check_outputs(options)


def command_line(options):
    """The ``python -m addon compare`` command that repeats this comparison."""
    q = shlex.quote
    parts = ["python -m addon compare", q(options.height_path), "--out", q(options.out_dir),
             "--engine", "both" if len(options.engines) == 2 else options.engines[0],
             "--angles", ",".join(angle_label(a).replace("p", ".") for a in options.angles),
             "--techniques", ",".join(options.techniques) if options.techniques else "''",
             "--height-scale", f"{options.height_scale:g}", "--midlevel", f"{options.midlevel:g}",
             "--uv-scale", f"{options.uv_scale:g}", "--surface", options.surface,
             "--resolution", str(options.resolution), "--samples", str(options.samples),
             "--steps", str(options.steps), "--min-steps", str(options.min_steps),
             "--refine-steps", str(options.refine_steps),
             "--lighting", options.lighting.lower(),
             "--reference-shadows", "on" if options.reference_shadows else "off",
             "--reference-shading", options.reference_shading.lower(),
             "--wrap", options.wrap.lower()]
    if options.color_path:
        parts += ["--color", q(options.color_path)]
    if not options.cycles_displacement:
        parts.append("--no-cycles-displacement")
    parts += ["--shadow", options.shadow.lower(), "--shadow-steps", str(options.shadow_steps),
              "--occlusion", options.occlusion.lower()]
    if not options.relief_light:
        parts += ["--relief-light", "off"]
    if options.exact_search >= 0:
        parts += ["--exact-search", str(options.exact_search) if options.exact_search else "off"]
    if options.shading != "LIT":
        parts += ["--shading", options.shading.lower()]
    if options.hybrid:
        parts += ["--hybrid", options.hybrid.lower()]
    if options.dicing_rate != 1.0:
        parts += ["--dicing-rate", f"{options.dicing_rate:g}"]
    return " ".join(parts)
