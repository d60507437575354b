# SPDX-License-Identifier: GPL-3.0-or-later
"""Shader node group for CONE: relaxed cone step mapping.

Dummer 2006 (cone step mapping; Policarpo and Oliveira 2007 relax the cones):
the ray descends by the widest empty cone above each sample, read from a
cone map that :func:`addon.io.distance_maps.ensure_cone_map` bakes (gather
packed: height in tile 0, cone ratios in tile 1). The numpy authority is
:func:`addon.core.sphere_trace.cone_step`::

    U = 1                                  level, 1 = top
    repeat Steps times:
        uv = T0 + (U - m) H * V.xy / V.z
        U -= c (U - h(uv)) / (G + c)       c: the footprint's smallest cone
                                           G: texels per unit of descent in h

Built on the marching skeleton of ``march.py``; the options come from the
material spec (``addon/spec.py``): height image, ``march.steps`` and
``march.loop``, ``normal.tangent_source`` and ``uv_map``. Cone stepping lands
on the relief itself, so there is no refinement; the shading normal is the
height's own and there is no self-shadowing (Shadow is always 1).

Name: ``"BumpKit CONE v1 [height] {cone map}"`` plus tags (``unrolled16``,
``attr``, ``uv=MAP``, ``clamp``).
"""

from . import common, march
from .common import TreeBuilder
from .ppdm import GATHER_PROP, MAX_STEPS, PPDMOptionError, fit_name, footprint, layout_consts

VERSION = 1
# 4: normals through the hand-built inverse transpose (Eevee under non-uniform scale).
REVISION = 5


CONE_STATE = ("U",)


def _gather_bilinear(b, image, layout, s, t):
    """``read(tile, smallest=False)``: exact bilinear value of ``tile`` at (s, t) from a
    gather-packed atlas, or with ``smallest`` the least of its four footprint texels.

    s, t already wrapped (fract) or clamped to [0, 1]; one Closest read.
    """
    d, w, h, bd = layout_consts(layout)
    tw = w + 2 * bd
    x0, y0, fx, fy = footprint(b, s, t, layout)
    u0 = b.div(b.add(x0, 0.5), float(d * tw))
    v0 = b.div(b.add(y0, 0.5), float(h + 2 * bd))

    def read(tile, smallest=False):
        tex = b.node("ShaderNodeTexImage", interpolation="Closest", extension="EXTEND")
        tex.image = image
        b.link(b.combine(b.add(u0, float(tile) / d), v0, 0.0), tex.inputs["Vector"])
        c00, c10, c01 = b.separate(tex.outputs["Color"])
        if smallest:  # the footprint's minimum (cone ratios, sphere_trace.min_corners)
            return b.math("MINIMUM", b.math("MINIMUM", c00, c10), b.math("MINIMUM", c01, tex.outputs["Alpha"]))
        bottom = b.mix_float(fx, c00, c10)
        top = b.mix_float(fx, c01, tex.outputs["Alpha"])
        return b.mix_float(fy, bottom, top)

    return read


def ensure_cone_step_group(cone_image, layout):
    """One cone step: state U (level, 1 = top); constants T0, R (= V.xy / V.z),
    G (texels per unit of descent in h), H, m. ``U -= c (U - h) / (G + c)`` with
    ``h`` bilinear and ``c`` the smallest cone of the footprint."""
    repeat = layout.get("wrap", "repeat") == "repeat"
    name = f"BumpKit CONE Step v{VERSION} {{{cone_image.name}}}"

    def build(g):
        march.step_sockets(g, CONE_STATE, ("T0", "R", "G", "H", "m"), vectors=("T0", "R"))
        b = TreeBuilder(g)
        gi, go = march.io_nodes(b)
        o = gi.outputs
        z = b.mul(b.sub(o["U"], o["m"]), o["H"])
        s, t, _ = b.separate(b.vadd(o["T0"], b.vscale(o["R"], z)))
        if repeat:
            s, t = b.math("FRACT", s), b.math("FRACT", t)
        else:
            s = b.math("MINIMUM", b.math("MAXIMUM", s, 0.0), 1.0)
            t = b.math("MINIMUM", b.math("MAXIMUM", t, 0.0), 1.0)
        read = _gather_bilinear(b, cone_image, layout, s, t)
        hp = read(0)
        c = read(1, smallest=True)
        du = b.div(b.mul(c, b.sub(o["U"], hp)), b.add(o["G"], c))
        u = b.math("MINIMUM", b.math("MAXIMUM", b.sub(o["U"], du), 0.0), 1.0)
        b.link(u, go.inputs["U"])

    return common.get_or_create(fit_name(name), REVISION, build)


def group_name(spec, cone_image, loop):
    tags = [f"unrolled{spec.march.steps}"] if loop == "UNROLLED" else []
    tags += march.frame_tags(spec.normal, spec.wrap)
    return fit_name(" ".join([f"BumpKit CONE v{VERSION}"] + tags
                             + [f"{march.image_tag(spec.height_image)} {{{cone_image.name}}}"]))


def ensure_cone_group(spec, cone_image, layout):
    """Get or build "BumpKit CONE v1 [height] {cone}" for ``spec`` (technique CONE).

    ``cone_image, layout`` from :func:`addon.io.distance_maps.ensure_cone_map`
    (its wrap is the group's). Repeat zone on 5.0+, unrolled on 4.x or with
    ``spec.march.loop == "UNROLLED"`` (``march.steps`` step groups, the Steps
    input clamped to them). Interface as PPDM's without Refine Steps: inputs
    UV, Height Scale, Midlevel, Steps, UV Size; outputs UV, Depth, Normal,
    Mask, Shadow (always 1).
    """
    try:
        loop = march.resolve_loop(spec.march.loop)
    except ValueError as exc:
        raise PPDMOptionError(str(exc)) from exc
    if not cone_image.get(GATHER_PROP, 0):
        raise PPDMOptionError(f"image {cone_image.name!r} is not a gather-packed cone map")
    if spec.normal.tangent_source not in ("MIKKTSPACE", "ATTRIBUTE"):
        raise PPDMOptionError(f"{spec.normal.tangent_source!r} is not one of ('MIKKTSPACE', 'ATTRIBUTE')")
    steps = int(spec.march.steps)
    if not 1 <= steps <= MAX_STEPS["GATHER"]:
        raise PPDMOptionError(f"CONE steps must be between 1 and {MAX_STEPS['GATHER']}, got {steps}")
    spec = march.with_height_source(spec).with_(wrap="CLAMP" if layout.get("wrap") == "clamp" else "REPEAT")
    g = common.get_or_create(group_name(spec, cone_image, loop), REVISION,
                             lambda g: _build(g, spec, cone_image, layout, loop))
    g["bumpkit_technique"] = "CONE"
    g["bumpkit_loop"] = loop
    return g


def _build(g, spec, cone_image, layout, loop):
    steps = spec.march.steps
    march.add_inputs(g, steps=(steps, MAX_STEPS["GATHER"], "Cone steps; keep unlinked for Cycles"))
    w, h = layout["tile_width"], layout["tile_height"]
    b, gi, go, H, m, ray, r = march.begin(g, spec)
    o = gi.outputs
    gx, gy = b.mul(ray.rs, float(w)), b.mul(ray.rt, float(h))
    gg = b.mul(H, b.math("SQRT", b.add(b.mul(gx, gx), b.mul(gy, gy))))
    b.next_column()
    step = ensure_cone_step_group(cone_image, layout)
    consts = {"T0": ray.t0, "R": r, "G": gg, "H": H, "m": m}
    state = march.run_loop(b, step, CONE_STATE, {"U": 1.0}, consts, o["Steps"], loop, steps, guard=o["Steps"])
    z_hit = b.mul(b.sub(state["U"], m), H)
    uv_hit = march.uv_at(b, ray.t0, r, z_hit)
    b.next_column()
    hgroup = march.ensure_height_group(spec.height_image, spec.wrap, channel=spec.height_channel)
    normal = march.shading_normal(b, ray, hgroup, uv_hit, H, spec.height_image, spec.normal, spec.wrap)
    march.set_outputs(b, go, uv_hit, b.mul(z_hit, -1.0), normal, march.clamp_mask(b, uv_hit, spec.wrap), 1.0)
