# SPDX-License-Identifier: GPL-3.0-or-later
"""What a BumpKit material is made of: one frozen spec, checked in one place.

A :class:`MaterialSpec` names the technique (a row of ``techniques.TABLE``),
the images, the one height scale H and midlevel m, and three nested parts:

:class:`March`        how the ray marches: steps, min_steps (POM),
                      refine_steps (RELIEF, PPDM), sampling of the height
                      reads, engine (node groups or OSL) and loop variant
:class:`Shadow`       self-shadowing: mode, steps, softness and the light
                      (a world-space direction, or a light object whose
                      direction the Blender side captures at build time)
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
option the technique does not have such as OSL for CONE) and returns the spec.
"""

import math
import numbers
from dataclasses import dataclass, field, replace

from . import techniques
from .core.errors import BumpKitError, check_choice

LOOPS = ("REPEAT", "UNROLLED")
SAMPLINGS = ("EXACT", "LINEAR")
#: NODES: node groups; OSL: the OSL script for Cycles (Eevee's output keeps node groups);
#: AUTO: OSL for Cycles where the technique has an OSL branch and the scene already renders
#: with Cycles' OSL shading system on the CPU, node groups otherwise
#: (``addon.blender.materials.auto_engine`` decides; it never switches the scene).
ENGINES = ("NODES", "OSL", "AUTO")
SHADOW_MODES = ("NONE", "HARD", "SOFT")
WRAPS = ("REPEAT", "CLAMP")
TANGENT_SOURCES = ("MIKKTSPACE", "ATTRIBUTE")
HYBRID_CHANNELS = ("ALPHA", "BLUE")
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

    def check(self):
        _count(self.steps, 1, MAX_STEPS, "steps")
        _count(self.min_steps, 1, MAX_STEPS, "min steps")
        _count(self.refine_steps, 0, MAX_REFINE_STEPS, "refine steps")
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
    object's origin to the light)."""

    mode: str = "NONE"
    steps: int = 16
    softness: float = 0.1
    direction: tuple = (0.0, 0.0, 1.0)
    light: object = None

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
        return self

    @property
    def on(self):
        return self.mode != "NONE"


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
    name: str = None
    assign: bool = True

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
        self.march.check()
        self.shadow.check()
        self.normal.check()
        if self.shadow.on and not row.uses("shadow"):
            raise BumpKitError(f"{row.id} has no self-shadowing; set the shadow mode to NONE")
        if self.march.use_osl:
            if not row.has_osl:
                raise BumpKitError(f"OSL offers {', '.join(techniques.osl_ids())}, not {row.id}; use the node groups")
            if self.normal.image is not None:
                raise BumpKitError("the OSL shader shades with the height's own normal; drop the normal/hybrid image")
        if row.marches and self.normal.image is not None and not row.uses("normal_image"):
            raise BumpKitError(f"{row.id} shades with the height's own normal; drop the normal/hybrid image")
        return self

    def check(self):
        """Validate everything (see the module docstring); returns the spec."""
        self.check_options()
        if self.height_image is None:
            raise BumpKitError("no height image given")
        return self

    def with_(self, **changes):
        """A copy with some fields changed (``dataclasses.replace``)."""
        return replace(self, **changes)
