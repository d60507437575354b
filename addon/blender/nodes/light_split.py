# SPDX-License-Identifier: GPL-3.0-or-later
"""Group "BumpKit Light Split v2 MODEL": the light split's weights, in nodes.

The numpy reference is core/sunlight.light_weight (Weight) and core/specular.py (Specular);
blender/lighting.py wires the group into a material (:func:`addon.blender.lighting.weigh_closure`).

- Weight, on the base colour: ``k = lit / received``, the light the relief gets (sun times
  shadow, world times occlusion, the one-bounce estimate) over what the flat polygon's closure
  gets, ``E cos_l G / pi + W F(d)``: Cycles' bump terminator term G fades a tilted normal's light
  (core/sunlight.terminator_term; GGX shadowing from Blender 4.5, a cubic before:
  :func:`terminator_model`), and F is its sky integral, read from a packed table image
  (:func:`terminator_table_image`).
- Bounce and Glossy, added as emission: the gathered light (per unit sun strength and world
  radiance) and the glossy lobe's hidden share mirroring the relief's mean radiance.
- Specular, on the Specular IOR Level: the F0 scale that leaves ``k_s`` of the lobe
  (core/specular.scale_for, :func:`_specular_factor`).
"""

import math

import bpy
import numpy as np

from ...core import specular as core_specular
from ...core import sunlight as core_sunlight
from ...core.errors import BumpKitError
from ..images import BAKED_PROP, array_to_image
from . import common
from .common import TreeBuilder, add_socket

SPLIT_VERSION = 2
SPLIT_REVISION = 5
#: The first Blender whose Cycles fades a tilted normal's light by the GGX shadowing.
TERMINATOR_GGX_FROM = (4, 5, 0)
TERMINATOR_TABLE_LABEL = "BumpKit Terminator World Factor"
#: The split's inputs for core/specular.exponent_fit: the view's cubic, then the mirror's, of the
#: exponent p0 and of its slope p1.
EXPONENT_SOCKETS = ("View Exponent 3", "View Exponent 2", "View Exponent 1", "View Exponent 0",
                    "Half Exponent 3", "Half Exponent 2", "Half Exponent 1", "Half Exponent 0")
SLOPE_SOCKETS = ("View Slope 3", "View Slope 2", "View Slope 1", "View Slope 0",
                 "Half Slope 3", "Half Slope 2", "Half Slope 1", "Half Slope 0")


def terminator_model(version=None):
    """Cycles' bump terminator term in this Blender (core/sunlight.TERMINATOR_MODELS): the GGX
    shadowing from 4.5 on, the cubic before (measured on 4.2.23, 4.3.0, 4.4.0, 4.5.15 and 5.0.1:
    tests/blender/test_terminator.py)."""
    version = tuple(bpy.app.version if version is None else version)
    return "GGX" if version >= TERMINATOR_GGX_FROM else "CUBIC"


def terminator_fade(b, smooth_normal, cos_tilt, l_dir, cos_l, model):
    """Nodes of core/sunlight.terminator_term: the fade of the sun on a closure whose unit normal
    n (``cos_l`` = max(0, n . l)) is tilted from ``smooth_normal`` (``cos_tilt`` = their dot
    product); 0 under the smooth surface."""
    cos_s = b.dot(smooth_normal, l_dir)
    cos_d = b.math("MAXIMUM", cos_tilt, 1e-6)
    if model == "GGX":
        a2 = b.math("MINIMUM", b.mul(b.div(b.sub(1.0, b.mul(cos_d, cos_d)), b.mul(cos_d, cos_d)), 0.125), 1.0)
        c2 = b.math("MAXIMUM", b.mul(cos_s, cos_s), 1e-12)
        root = b.math("SQRT", b.add(1.0, b.mul(a2, b.div(b.sub(1.0, c2), c2))))
        fade = b.div(2.0, b.add(1.0, root))
    else:
        x = b.math("MINIMUM", b.math("MAXIMUM", b.div(cos_s, b.math("MAXIMUM", b.mul(cos_l, cos_d), 1e-12)), 0.0),
                   1.0)
        fade = b.sub(b.madd(x, x, x), b.mul(b.mul(x, x), x))
    return b.mul(fade, b.math("GREATER_THAN", cos_s, 0.0))


def _world_factor(b, cos_tilt, model):
    """Nodes of core/sunlight.terminator_world_factor: the table image read at ``cos_tilt`` (linear,
    its entries at texel centres)."""
    size = core_sunlight.WORLD_TABLE_SIZE
    cos_d = b.math("MINIMUM", b.math("MAXIMUM", cos_tilt, 0.0), 1.0)
    tex = b.node("ShaderNodeTexImage", interpolation="Linear", extension="EXTEND")
    tex.image = terminator_table_image(model)
    tex.label = TERMINATOR_TABLE_LABEL
    b.link(b.combine(b.madd(cos_d, (size - 1.0) / size, 0.5 / size), 0.5, 0.0), tex.inputs["Vector"])
    return tex.outputs["Color"]


def terminator_table_image(model):
    """The float image of core/sunlight.world_factor_table for ``model`` (made once, packed)."""
    name = f"BumpKit Terminator World {model}"
    img = bpy.data.images.get(name)
    if img is not None and img.get(BAKED_PROP) == TERMINATOR_TABLE_LABEL:
        return img
    if img is not None:
        raise BumpKitError(f"image {name!r} exists and is not a BumpKit table; rename it")
    img = array_to_image(name, core_sunlight.world_factor_table(model)[None, :].astype(np.float32),
                         float_buffer=True)
    img[BAKED_PROP] = TERMINATOR_TABLE_LABEL
    return img


def ensure_split_group(model=None):
    """Group: Shadow, Occlusion, Normal, Light Direction, Sun Strength, World Radiance, Albedo,
    Bounce Sun, Bounce World, Reflection, Roughness, F0, the EXPONENT_SOCKETS and SLOPE_SOCKETS ->
    Weight (on the base colour), Bounce and Glossy (colours: the relief's light, added as
    emission), Specular (on the Specular IOR Level). ``model``: the bump terminator term it divides
    out (default: this Blender's)."""
    model = terminator_model() if model is None else model
    name = f"BumpKit Light Split v{SPLIT_VERSION} {model.lower()}"

    def build(g):
        for sock, kind, default in (("Shadow", "FLOAT", 1.0), ("Occlusion", "FLOAT", 1.0), ("Normal", "VECTOR", None),
                                    ("Light Direction", "VECTOR", (0.0, 0.0, 1.0)), ("Sun Strength", "FLOAT", 1.0),
                                    ("World Radiance", "FLOAT", 0.0)):
            add_socket(g, sock, "INPUT", kind, default)
        add_socket(g, "Albedo", "INPUT", "FLOAT", 0.0)
        add_socket(g, "Bounce Sun", "INPUT", "COLOR", (0.0, 0.0, 0.0, 1.0))
        add_socket(g, "Bounce World", "INPUT", "COLOR", (0.0, 0.0, 0.0, 1.0))
        add_socket(g, "Reflection", "INPUT", "FLOAT", 1.0)
        add_socket(g, "Roughness", "INPUT", "FLOAT", 0.5)
        add_socket(g, "F0", "INPUT", "FLOAT", 0.04)
        for name in EXPONENT_SOCKETS:
            add_socket(g, name, "INPUT", "FLOAT", 1.0 if name.endswith("0") else 0.0)
        for name in SLOPE_SOCKETS:
            add_socket(g, name, "INPUT", "FLOAT", 0.0)
        add_socket(g, "Weight", "OUTPUT", "FLOAT")
        add_socket(g, "Bounce", "OUTPUT", "COLOR")
        add_socket(g, "Glossy", "OUTPUT", "COLOR")
        add_socket(g, "Specular", "OUTPUT", "FLOAT")
        b = TreeBuilder(g)
        gi, go = b.node("NodeGroupInput"), b.node("NodeGroupOutput")
        o = gi.outputs
        l_dir = b.normalize(o["Light Direction"])
        n = b.normalize(o["Normal"])
        cos_l = b.math("MAXIMUM", b.dot(n, l_dir), 0.0)
        sun = b.mul(b.mul(o["Sun Strength"], cos_l), 1.0 / math.pi)
        world = o["World Radiance"]
        # What the flat polygon's closure gets: a reflection closure takes no light from under the
        # polygon's own plane (Cycles), so a shading normal tilted by d from it sees (1 + cos d) / 2 of
        # a uniform sky, and Cycles' bump terminator term fades both lights further on a tilted normal
        # (core/sunlight.terminator_term).
        geo = b.node("ShaderNodeNewGeometry")
        cos_tilt = b.dot(geo.outputs["Normal"], n)
        total = b.add(b.mul(sun, terminator_fade(b, geo.outputs["Normal"], cos_tilt, l_dir, cos_l, model)),
                      b.mul(world, _world_factor(b, cos_tilt, model)))
        # One bounce without the baked gather: the hidden sky shows relief lit by the sun on open
        # ground (the polygon's own normal) and the world (core/sunlight.light_weight).
        cos_g = b.math("MAXIMUM", b.dot(geo.outputs["True Normal"], l_dir), 0.0)
        ground = b.mul(b.mul(o["Sun Strength"], cos_g), 1.0 / math.pi)
        bounce = b.mul(b.mul(b.sub(1.0, o["Occlusion"]), o["Albedo"]), b.add(ground, world))
        lit = b.add(b.add(b.mul(o["Shadow"], sun), b.mul(o["Occlusion"], world)), bounce)
        none = b.math("LESS_THAN", total, 1e-12)
        k = b.div(b.add(lit, none), b.add(total, none))
        b.link(k, go.inputs["Weight"])
        # The gathered bounce (core/bounce.py), per unit sun strength and world radiance, in colour:
        # irradiance over pi, which times the albedo is the radiance it adds (an emission).
        gathered = b.vadd(b.vscale(o["Bounce Sun"], o["Sun Strength"]), b.vscale(o["Bounce World"], world))
        b.link(gathered, go.inputs["Bounce"])
        # The glossy lobe's share that meets the relief (1 - Reflection) mirrors the relief's own
        # radiance, on average the gathered light over the occluded share (1 - A) of the hemisphere,
        # times the specular's directional albedo (Karis 2014's fit for GGX with Schlick's Fresnel).
        n_v = b.math("MAXIMUM", b.dot(n, geo.outputs["Incoming"]), 0.0)
        rough = o["Roughness"]
        rx = b.sub(1.0, rough)
        a004 = b.madd(b.math("MINIMUM", b.mul(rx, rx), b.math("POWER", 2.0, b.mul(n_v, -9.28))), rx,
                      b.madd(rough, -0.0275, 0.0425))
        scale = b.madd(a004, -1.04, b.madd(rough, -0.572, 1.04))
        bias = b.madd(a004, 1.04, b.madd(rough, 0.022, -0.04))
        albedo_spec = b.madd(o["F0"], scale, bias)
        hidden = b.sub(1.0, b.math("MINIMUM", b.math("MAXIMUM", o["Reflection"], 0.0), 1.0))
        relief = b.vscale(gathered, b.div(1.0, b.math("MAXIMUM", b.sub(1.0, o["Occlusion"]), 0.02)))
        b.link(b.vscale(relief, b.mul(albedo_spec, hidden)), go.inputs["Glossy"])
        b.link(_specular_factor(b, o, geo, n, l_dir, cos_l, n_v, albedo_spec, world), go.inputs["Specular"])

    group = common.get_or_create(name, SPLIT_REVISION, build)
    for node in group.nodes:
        if node.label == TERMINATOR_TABLE_LABEL and node.image is None:
            node.image = terminator_table_image(model)  # removed by hand: made again
    return group


def _cubic(b, c, x):
    """c[0] x^3 + c[1] x^2 + c[2] x + c[3] (sockets or numbers)."""
    return b.madd(b.madd(b.madd(c[0], x, c[1]), x, c[2]), x, c[3])


def _specular_factor(b, o, geo, n, l_dir, cos_l, n_v, albedo_spec, world):
    """The Specular IOR Level factor of the split (core/specular.py): the lobe's light from the sun
    (a GGX highlight, Schlick's Fresnel) and from the world (its directional albedo) dimmed by the
    sun's Shadow and by the Reflection visibility, ``k_s = (S a + R b) / (a + b)``, turned into a
    factor on F0 by core/specular.scale_for, its exponent p0 and slope p1 each the mix of the
    view's (for the world's light) and a mirror's at the half vector (for the sun's). ``n``: the
    unit shading normal."""
    v = geo.outputs["Incoming"]
    alpha = b.mul(o["Roughness"], o["Roughness"])
    a2 = b.math("MAXIMUM", b.mul(alpha, alpha), 1e-8)
    h = b.normalize(b.vadd(l_dir, v))
    n_h = b.math("MAXIMUM", b.dot(n, h), 0.0)
    v_h = b.math("MAXIMUM", b.dot(v, h), 0.0)
    mu = b.math("MAXIMUM", n_v, 1e-4)
    d = b.div(a2, b.mul(math.pi, b.math("POWER", b.madd(b.mul(n_h, n_h), b.sub(a2, 1.0), 1.0), 2.0)))

    def g1(c):
        c = b.math("MAXIMUM", c, 1e-4)
        c2 = b.mul(c, c)
        return b.div(2.0, b.add(1.0, b.math("SQRT", b.add(1.0, b.mul(a2, b.div(b.sub(1.0, c2), c2))))))

    schlick = b.madd(b.sub(1.0, o["F0"]), b.math("POWER", b.sub(1.0, v_h), 5.0), o["F0"])
    lit = b.math("GREATER_THAN", cos_l, 0.0)
    sun = b.mul(b.div(b.mul(b.mul(b.mul(d, g1(mu)), g1(cos_l)), schlick), b.mul(4.0, mu)),
                b.mul(o["Sun Strength"], lit))
    sky = b.mul(world, albedo_spec)
    visible = b.math("MINIMUM", b.math("MAXIMUM", o["Reflection"], 0.0), 1.0)
    total = b.math("MAXIMUM", b.add(sun, sky), 1e-12)
    k_s = b.div(b.add(b.mul(o["Shadow"], sun), b.mul(visible, sky)), total)

    def mixed(sockets):
        view = _cubic(b, [o[name] for name in sockets[:4]], mu)
        half = _cubic(b, [o[name] for name in sockets[4:]], v_h)
        return b.div(b.add(b.mul(sun, half), b.mul(sky, view)), total)

    # core/specular.scale_for: x = exp(2 ln k / (p0 + sqrt(p0^2 - 4 p1 ln k))), the lobe going as
    # x ^ (p0 + p1 u), u = -ln x.
    p0 = b.math("MAXIMUM", mixed(EXPONENT_SOCKETS), core_specular.MIN_EXPONENT)
    p1 = mixed(SLOPE_SOCKETS)
    ln_k = b.math("MINIMUM", b.math("LOGARITHM", b.math("MAXIMUM", k_s, 1e-30), math.e), 0.0)
    root = b.math("SQRT", b.math("MAXIMUM", b.sub(b.mul(p0, p0), b.mul(b.mul(4.0, p1), ln_k)), 0.0))
    x = b.math("EXPONENT", b.div(b.mul(2.0, ln_k), b.add(p0, root)))
    x = b.mul(x, b.math("GREATER_THAN", k_s, 1e-30))
    none = b.math("LESS_THAN", b.add(sun, sky), 1e-12)
    return b.add(x, none)
