# SPDX-License-Identifier: GPL-3.0-or-later
"""What a BumpKit material is made of: one frozen spec, checked in one place.

A :class:`MaterialSpec` names the technique (a row of ``techniques.TABLE``),
the images, the one height scale H and midlevel m, and four nested parts:

:class:`March`        how the ray marches: steps, min_steps (POM),
                      refine_steps (RELIEF, PPDM), sampling of the height
                      reads, engine (node groups or OSL) and loop variant
:class:`Shadow`       self-shadowing: mode, steps, softness and the light
                      (a world-space direction, or a light object whose
                      direction the Blender side captures at build time)
:class:`Lighting`     the world's occlusion, the light split's sun and world
                      numbers, the cavity image (marching techniques)
:class:`NormalSource` where the shading normal and frame come from: the
                      height's own slopes, a normal map or a hybrid map (and
                      its channel), the tangent source and its UV map

The operator, the panel, the comparison and the command line each build one;
:func:`addon.blender.materials.build_material` takes it, and every node-group
builder, group-name tagger and OSL node adder takes it (or its parts) instead
of loose options. The spec imports neither bpy nor numpy: images and the light
object are opaque references here (``bpy.types.Image`` / ``Object`` in
Blender), and what needs Blender to check (pixels, alpha mode, the light's
matrix) is checked by the dispatcher.

Example::

    spec = MaterialSpec("POM", height_image, height_scale=0.04,
                        march=March(steps=48, min_steps=8),
                        shadow=Shadow("SOFT", direction=(0.3, 0.0, 1.0)),
                        normal=NormalSource(tangent_source="ATTRIBUTE")).check()
    materials.build_material(obj, spec)

:meth:`MaterialSpec.check` raises :class:`addon.core.errors.BumpKitError`
with a message naming what is wrong (unknown technique or mode, non-finite H
or m, step counts out of range, a zero or non-finite light direction, an
option the technique does not have such as self-shadowing for CONE) and returns the spec.
"""

import math
import numbers
from dataclasses import dataclass, field, replace

from . import techniques
from .core.errors import BumpKitError, check_choice
from .core.exact import walk_cells

LOOPS = ("REPEAT", "UNROLLED")
SAMPLINGS = ("EXACT", "LINEAR")
#: NODES: node groups; OSL: the OSL script for Cycles (Eevee's output keeps node groups);
#: AUTO: OSL for Cycles where the technique has an OSL branch and the scene already renders
#: with Cycles' OSL shading system on the CPU, node groups otherwise
#: (``addon.blender.materials.auto_engine`` decides; it never switches the scene).
ENGINES = ("NODES", "OSL", "AUTO")
SHADOW_MODES = ("NONE", "HARD", "SOFT", "DISC")
#: Where the occlusion of the world light comes from (Lighting.occlusion).
OCCLUSIONS = ("NONE", "HEIGHT", "MAP")
WRAPS = ("REPEAT", "CLAMP")
TANGENT_SOURCES = ("MIKKTSPACE", "ATTRIBUTE")
HYBRID_CHANNELS = ("ALPHA", "BLUE")
#: The image channel a hybrid map keeps its height in (conventions.md: alpha hybrids in A, blue ones in B).
HYBRID_HEIGHT_CHANNEL = {"ALPHA": "A", "BLUE": "B"}
#: Shading-normal sources of the marching groups (NormalSource.source).
NORMAL_SOURCES = ("HEIGHT", "NORMAL_MAP", "HYBRID_ALPHA", "HYBRID_BLUE")
#: Largest step counts the inputs accept (the node groups' socket limits).
MAX_STEPS = 1024
MAX_REFINE_STEPS = 64


def _choice(value, allowed, what):
    check_choice(value, allowed, what)


def _count(value, low, high, what):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not low <= value <= high:
        raise BumpKitError(f"{what} must be a whole number from {low} to {high}, got {value!r}")


def _finite(value, what):
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise BumpKitError(f"{what} must be a finite number, got {value!r}")


@dataclass(frozen=True)
class March:
    """The ray march. ``loop`` None is the Blender version's default
    (repeat zones on 5.0+, unrolled steps on 4.x)."""

    steps: int = 32
    min_steps: int = 8
    refine_steps: int = 6
    sampling: str = "EXACT"
    engine: str = "NODES"
    loop: str = None
    #: PPDM: > 0 finishes the sphere trace with the exact cell traversal (at most this many
    #: cells) instead of the bisection (core.sphere_trace ``finish_cells``); 0 = off.
    finish_cells: int = 0
    #: RELIEF, POM: > 0 makes each ray's step count follow the texture, one step per
    #: ``step_texels`` texels crossed, capped by ``steps`` (core.raymarch.texel_steps); 0 = off.
    step_texels: float = 0.0
    #: EXACT: > 0 searches this many even steps of the descent on the triangles first and walks
    #: only the cells of the step where the ray first is below (core.exact.search_start); 0 = off.
    search_steps: int = 0

    def check(self):
        _count(self.steps, 1, MAX_STEPS, "steps")
        _count(self.min_steps, 1, MAX_STEPS, "min steps")
        _count(self.refine_steps, 0, MAX_REFINE_STEPS, "refine steps")
        _count(self.finish_cells, 0, MAX_STEPS, "finish cells")
        _count(self.search_steps, 0, MAX_STEPS, "search steps")
        _finite(self.step_texels, "step texels")
        if self.step_texels < 0.0:
            raise BumpKitError(f"step texels must be 0 (off) or above, got {self.step_texels!r}")
        _choice(self.sampling, SAMPLINGS, "sampling")
        _choice(self.engine, ENGINES, "engine")
        if self.loop is not None:
            _choice(self.loop, LOOPS, "loop")
        return self

    @property
    def use_osl(self):
        return self.engine == "OSL"


@dataclass(frozen=True)
class Shadow:
    """Self-shadowing toward a light. ``direction`` is world space, toward the
    light; with ``light`` (a light object) the Blender side replaces it by the
    light's direction at build time (a sun's +Z axis, else from the shaded
    object's origin to the light). ``DISC``: the visible fraction of the sun's
    disc of angular diameter ``sun_angle`` radians (core/sunlight.py); with a
    light object the material follows its direction, angle and strength
    through drivers (:mod:`addon.blender.lighting`)."""

    mode: str = "NONE"
    steps: int = 16
    softness: float = 0.1
    direction: tuple = (0.0, 0.0, 1.0)
    light: object = None
    sun_angle: float = 0.009180432185530663

    def check(self):
        _choice(self.mode, SHADOW_MODES, "shadow mode")
        _count(self.steps, 1, MAX_STEPS, "shadow steps")
        _finite(self.softness, "shadow softness")
        if self.softness <= 0.0:
            raise BumpKitError(f"shadow softness must be above 0, got {self.softness!r}")
        d = tuple(self.direction)
        if len(d) != 3:
            raise BumpKitError(f"light direction needs 3 components, got {d!r}")
        for c in d:
            _finite(c, "each light direction component")
        if self.light is None and math.sqrt(sum(c * c for c in d)) == 0.0:
            raise BumpKitError("light direction is zero: give a direction toward the light")
        _finite(self.sun_angle, "sun angle")
        if not 0.0 <= self.sun_angle <= math.pi:
            raise BumpKitError(f"sun angle must be from 0 to pi radians, got {self.sun_angle!r}")
        return self

    @property
    def on(self):
        return self.mode != "NONE"


@dataclass(frozen=True)
class Lighting:
    """How the sun's and the world's light reach the marched surface.

    ``occlusion``: the world's light times the ambient occlusion of the relief:
    ``HEIGHT`` bakes it from the height (core/ao.py, ``occlusion_radius``
    object units, None = 16 texels), ``MAP`` reads ``occlusion_image``.
    With DISC shadows or an occlusion the closure is weighted by
    core/sunlight.light_weight: the sun's light times the shadow, the world's
    times the occlusion; ``sun_strength`` and ``world_radiance`` None follow
    the light object's Strength and the scene world's Background through
    drivers. ``cavity_image`` (0.5 flat, darker concave) darkens the base
    colour and specular by ``cavity_strength``: a look, not light (not used
    by the comparison). ``bounce``: the relief's own light: on a flat,
    evenly mapped surface the light its faces bounce onto each other,
    gathered from the height (core/bounce.py, baked for the sun's direction
    at build time) and added as emission, plus the glossy lobe's view of the
    relief; elsewhere the hidden sky shows relief of the base colour's
    albedo lit by the sun and world (one bounce). False: neither.
    """

    occlusion: str = "NONE"
    occlusion_image: object = None
    occlusion_radius: float = None
    sun_strength: float = None
    world_radiance: float = None
    cavity_image: object = None
    cavity_strength: float = 1.0
    bounce: bool = True

    def check(self):
        _choice(self.occlusion, OCCLUSIONS, "occlusion")
        if self.occlusion == "MAP" and self.occlusion_image is None:
            raise BumpKitError("occlusion MAP needs an occlusion image")
        for value, what in ((self.occlusion_radius, "occlusion radius"), (self.sun_strength, "sun strength"),
                            (self.world_radiance, "world radiance")):
            if value is not None:
                _finite(value, what)
                if value < 0.0 or (what == "occlusion radius" and value == 0.0):
                    raise BumpKitError(f"{what} must be above 0, got {value!r}")
        _finite(self.cavity_strength, "cavity strength")
        return self

    @property
    def splits(self):
        return self.occlusion != "NONE"


@dataclass(frozen=True)
class NormalSource:
    """The shading normal and the frame. Without images the normal is the
    height's own (central differences at the hit). ``hybrid_channel`` None
    lets the Blender side choose from the image (ALPHA when its alpha mode is
    Channel Packed, else BLUE). ``uv_map`` "" is the mesh's active render map."""

    normal_image: object = None
    hybrid_image: object = None
    hybrid_channel: str = None
    tangent_source: str = "MIKKTSPACE"
    uv_map: str = ""

    def check(self):
        _choice(self.tangent_source, TANGENT_SOURCES, "tangent source")
        if self.hybrid_channel is not None:
            _choice(self.hybrid_channel, HYBRID_CHANNELS, "hybrid channel")
        if self.normal_image is not None and self.hybrid_image is not None:
            raise BumpKitError("give a normal image or a hybrid image, not both")
        return self

    @property
    def source(self):
        """'HEIGHT', 'NORMAL_MAP', 'HYBRID_ALPHA' or 'HYBRID_BLUE'."""
        if self.normal_image is not None:
            return "NORMAL_MAP"
        if self.hybrid_image is not None:
            return f"HYBRID_{self.hybrid_channel}"
        return "HEIGHT"

    @property
    def image(self):
        """The normal or hybrid image, or None."""
        return self.normal_image if self.normal_image is not None else self.hybrid_image


@dataclass(frozen=True)
class MaterialSpec:
    """A material (or node group) of one technique; see the module docstring.

    ``name`` None gives "BumpKit TECHNIQUE [height]"; ``assign`` puts every
    face on the new slot. ``color_image`` None is Blender's UV grid.

    Hybrid map as the one texture: with ``normal.hybrid_image`` set,
    ``height_image`` may be None or that same image; the height is then the
    hybrid's own channel (A for ALPHA, B for BLUE: :attr:`height_channel`),
    and :attr:`height_source` is the hybrid image. A different height image
    beside a hybrid keeps its own (luminance) height and the hybrid shades.
    """

    technique: str
    height_image: object = None
    height_scale: float = 0.05
    midlevel: float = 1.0
    color_image: object = None
    wrap: str = "REPEAT"
    march: March = field(default_factory=March)
    shadow: Shadow = field(default_factory=Shadow)
    normal: NormalSource = field(default_factory=NormalSource)
    lighting: Lighting = field(default_factory=Lighting)
    name: str = None
    assign: bool = True
    #: DISPLACE_ADAPTIVE: Cycles' target polygon size in pixels (times the scene's Dicing Rate multiplier).
    dicing_rate: float = 1.0

    @property
    def row(self):
        """The technique's row of ``techniques.TABLE``."""
        return techniques.get(self.technique)

    def check_options(self):
        """Everything but the presence of the height image (the OSL adders take a file)."""
        if self.technique not in techniques.IDS:
            raise BumpKitError(f"unknown technique {self.technique!r}; use one of {techniques.labels()}")
        row = self.row
        _finite(self.height_scale, "height scale")
        _finite(self.midlevel, "midlevel")
        _choice(self.wrap, WRAPS, "wrap")
        _finite(self.dicing_rate, "dicing rate")
        if not 0.1 <= self.dicing_rate <= 1000.0:
            raise BumpKitError(f"dicing rate must be from 0.1 to 1000 pixels, got {self.dicing_rate!r}")
        self.march.check()
        self.shadow.check()
        self.normal.check()
        self.lighting.check()
        if self.march.step_texels and not row.uses("step_texels"):
            raise BumpKitError(f"{row.id} has no steps that follow the texture; set step texels to 0")
        if self.march.use_osl and self.march.finish_cells:
            raise BumpKitError("the exact finish of PPDM runs in the node groups; use engine NODES or finish cells 0")
        if self.march.finish_cells and not row.uses("finish_cells"):
            raise BumpKitError(f"{row.id} has no exact finish; set finish cells to 0")
        if self.march.search_steps and not row.uses("search_steps"):
            raise BumpKitError(f"{row.id} has no search before its cell walk; set search steps to 0")
        if self.march.search_steps and walk_cells(self.march.steps, self.march.search_steps) > MAX_STEPS:
            raise BumpKitError(f"{self.march.search_steps} search steps leave more than {MAX_STEPS} cells to walk "
                               f"after them for {self.march.steps} steps; use at least 2")
        if self.march.use_osl and self.march.search_steps:
            raise BumpKitError("EXACT's search runs in the node groups (the OSL script skips empty space with its "
                               "maximum mipmap); use engine NODES or search steps 0")
        if self.shadow.on and not row.uses("shadow"):
            raise BumpKitError(f"{row.id} has no self-shadowing; set the shadow mode to NONE")
        if (self.lighting.splits or self.lighting.cavity_image is not None) and not row.marches:
            raise BumpKitError(f"{row.id} does not march: occlusion and cavity maps are for the marching techniques")
        if self.march.use_osl and (self.shadow.mode == "DISC" or self.lighting.splits):
            raise BumpKitError("DISC shadows and occlusion are built in the node groups; use engine NODES")
        if self.march.use_osl and self.shadow.on and row.id == "EXACT":
            raise BumpKitError("EXACT's self-shadowing is built in the node groups; use engine NODES")
        if self.march.use_osl:
            if not row.has_osl:
                raise BumpKitError(f"OSL offers {', '.join(techniques.osl_ids())}, not {row.id}; use the node groups")
            if self.normal.image is not None:
                raise BumpKitError("the OSL shader shades with the height's own normal; drop the normal/hybrid image")
        for option, image in (("normal_image", self.normal.normal_image), ("hybrid_image", self.normal.hybrid_image)):
            if row.marches and image is not None and not row.uses(option):
                raise BumpKitError(f"{row.id} shades with the height's own normal; drop the {option.split('_')[0]} image")
        return self

    def check(self):
        """Validate everything (see the module docstring); returns the spec."""
        self.check_options()
        if self.height_source is None:
            raise BumpKitError("no height image given (or a hybrid map, whose alpha or blue holds the height)")
        return self

    @property
    def hybrid_height(self):
        """True when the height is read from the hybrid map (no other height image given)."""
        hybrid = self.normal.hybrid_image
        return hybrid is not None and (self.height_image is None or self.height_image is hybrid)

    @property
    def height_source(self):
        """The image every height read samples: the height image, or the hybrid map alone."""
        return self.normal.hybrid_image if self.hybrid_height else self.height_image

    @property
    def height_channel(self):
        """None (the conventions' default height: luminance) or the hybrid's 'A' / 'B'.

        Before the Blender side has resolved a hybrid's channel (``hybrid_channel``
        None) this is None too; :func:`addon.blender.materials.build_material` resolves it.
        """
        if not self.hybrid_height or self.normal.hybrid_channel is None:
            return None
        return HYBRID_HEIGHT_CHANNEL[self.normal.hybrid_channel]

    def with_(self, **changes):
        """A copy with some fields changed (``dataclasses.replace``)."""
        return replace(self, **changes)
