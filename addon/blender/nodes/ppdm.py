# SPDX-License-Identifier: GPL-3.0-or-later
"""Shader node group for PPDM: per-pixel displacement with distance maps.

Donnelly, GPU Gems 2 ch. 8: sphere tracing through a distance volume. The
numpy authority is :func:`addon.core.sphere_trace.sphere_trace`; this group
runs the same iteration with the same constants::

    z = z_top
    repeat Steps times:
        uv = T0 + z * V.xy / V.z
        w  = (z / H + m) * D                  level in slices
        r  = D * trilinear(atlas, uv, w) - 0.5   safe distance, voxels
        z  = clamp(z - r / L, z_bottom, z_top)
    Refine Steps bisection steps on the height map within one slice of z
    (core.sphere_trace.refine), where that slab holds a crossing

``L`` is the ray's length in voxel space per unit of descent (texel across,
slice high; see core/sphere_trace.py), so the step is safe at any UV and
height scale. The trilinear lookup reads the two slices around ``w - 0.5``
and mixes them by the fractional slice; the atlas tiles carry a one-texel
border so a bilinear footprint never straddles two slices (core/distance.py).

Texture reads (measured with bpy 5.0.1): Eevee mipmaps every Linear image
lookup, and inside a march the lookup coordinates jump between neighbouring
pixels (here: between slices), so Linear reads come back blurred. Every
read in this group is therefore a Closest read at a texel centre with the
bilinear weights computed by hand: the atlas made by
``ensure_distance_atlas`` is RGBA "gather" packed (each texel holds its 2 x 2
footprint, core.distance.gather_quads) so one read per slice suffices
(``filtering="GATHER"``); the refinement reads the height image through
four Closest reads (:func:`ensure_exact_height_group`). Both engines then
match the numpy reference to ~1e-4 UV.

Name: ``"BumpKit PPDM v1 [height] {atlas}"`` plus tags for non-default
options as the parallax groups (``unrolled16``, ``attr``, ``clamp``...).

Built on the marching skeleton of ``march.py``; the options come from the
material spec (``addon/spec.py``). Interface (the skeleton's):
    inputs  UV (VECTOR), Height Scale (FLOAT, object units), Midlevel (FLOAT,
            default 1), Steps (INT, default 16; leave unlinked for Cycles),
            Refine Steps (INT, default 6; 0 = Donnelly's method as published),
            UV Size (VECTOR, object units per UV unit along s, t; (1, 1) with
            texture-space attributes), and with a shadow variant Shadow Steps,
            Light Direction (world, toward the light), Shadow Softness
    outputs UV (VECTOR), Depth (FLOAT), Normal (VECTOR, world space),
            Mask (FLOAT), Shadow (FLOAT, 1 = lit)

The shadow march is the parallax family's (raymarch.shadow, on the height
image, ``start='SURFACE'``): it starts ON the relief surface at the sphere
tracer's hit UV, ``z_0 = (h(uv_hit) - m) * H``, not at the trace's depth.

CONE lives in ``cone.py``; the OSL version of PPDM is
:func:`addon.blender.osl.add_ppdm_script_node`. Names longer than Blender
4.x's 63 bytes are shortened stably (:func:`fit_name`).
"""

from ...core.constants import MAX_NAME_BYTES
from ...core.distance import check_layout
from ...core.errors import BumpKitError
from ...core.sphere_trace import FINISH_BACK_SLICES
from . import common, march, shadow
from . import exact as exact_nodes
from .common import TreeBuilder

VERSION = 1
# 4: normals through the hand-built inverse transpose (Eevee under non-uniform scale).
# 6: the Reflection output is the glossy lobe's sky share (Roughness input, sunlight.reflection_share).
REVISION = 6


class PPDMOptionError(BumpKitError, ValueError):
    """A bad option for the PPDM group (a BumpKitError for the operators, a ValueError for callers)."""

STEP_STATE = ("Z",)
#: GATHER: one Closest read per slice of the RGBA "gather" atlas that
#: ensure_distance_atlas makes (2 reads per step, exact in Eevee and Cycles);
#: MANUAL: 4 Closest reads per slice of a grey atlas (exact, slower);
#: LINEAR: 2 Linear reads per step (exact in Cycles only: Eevee mipmaps them).
FILTERINGS = ("GATHER", "MANUAL", "LINEAR")
#: Custom property of an atlas image packed by core.distance.gather_quads.
GATHER_PROP = "bumpkit_atlas_gather"
#: Cycles (bpy 5.0.1) renders the material black (its SVM stack overflows) when
#: the repeat zone expands too far (measured: GATHER works at 128 steps and
#: fails at 256, MANUAL works at 64 and fails at 128, LINEAR works at 40 and
#: fails at 50). Steps stop at these, per filtering.
MAX_STEPS = {"GATHER": 128, "MANUAL": 64, "LINEAR": 40}


#: Blender 4.x keeps at most 63 bytes of a datablock name (5.0: 255).
MAX_NAME = MAX_NAME_BYTES


def fit_name(name):
    """``name``, or for one longer than :data:`MAX_NAME` bytes a stable
    shortened form (start + hash), so get-or-create lookups find it again
    (the add-on's one implementation: :func:`addon.nodes.common.fit_name`)."""
    return common.fit_name(name, MAX_NAME)


def layout_consts(layout):
    d = int(layout["slices"])
    w = int(layout["tile_width"])
    h = int(layout["tile_height"])
    b = int(layout["border"])
    return d, w, h, b


def footprint(b, s, t, layout):
    """The bilinear footprint of (s, t) in a tile: lower-left texel (x0, y0) of the tile's
    padded grid and the weights (fx, fy). s, t already wrapped or clamped to [0, 1]."""
    _, w, h, bd = layout_consts(layout)
    x = b.madd(s, float(w), float(bd) - 0.5)
    y = b.madd(t, float(h), float(bd) - 0.5)
    x0 = b.math("FLOOR", x)
    y0 = b.math("FLOOR", y)
    return x0, y0, b.sub(x, x0), b.sub(y, y0)


def ensure_sphere_step_group(atlas_image, layout, filtering="GATHER"):
    """One sphere-tracing step: state Z; constants T0, R (= V.xy / V.z),
    L (voxels per unit descent), Top, Bottom, H, m.

    Name ``"BumpKit PPDM Step v1 {atlas}"``; D, tile size and border come
    from ``layout`` at build time.
    """
    d, w, h, bd = layout_consts(layout)
    repeat = layout.get("wrap", "repeat") == "repeat"
    if filtering not in FILTERINGS:
        raise PPDMOptionError(f"{filtering!r} is not one of {FILTERINGS}")
    # One group per filtering; the name says which.
    tag = "" if filtering == "GATHER" else " " + filtering.lower()
    name = f"BumpKit PPDM Step v{VERSION}{tag} {{{atlas_image.name}}}"
    tw = w + 2 * bd

    def build(g):
        march.step_sockets(g, STEP_STATE, ("T0", "R", "L", "Top", "Bottom", "H", "m"), vectors=("T0", "R"))
        b = TreeBuilder(g)
        gi, go = march.io_nodes(b)
        o = gi.outputs
        z = o["Z"]
        uv = b.vadd(o["T0"], b.vscale(o["R"], z))
        s, t, _ = b.separate(uv)
        if repeat:
            s = b.math("FRACT", s)
            t = b.math("FRACT", t)
        else:
            s = b.math("MINIMUM", b.math("MAXIMUM", s, 0.0), 1.0)
            t = b.math("MINIMUM", b.math("MAXIMUM", t, 0.0), 1.0)
        level = b.mul(b.add(b.div(z, o["H"]), o["m"]), float(d))
        f = b.math("MINIMUM", b.math("MAXIMUM", b.sub(level, 0.5), 0.0), float(d - 1))
        k0 = b.math("MINIMUM", b.math("FLOOR", f), float(max(d - 2, 0)))
        frac = b.sub(f, k0)
        if filtering == "LINEAR":
            # u0 = (k0 * tw + border + s * W) / (D * tw); the next slice is 1/D to the right.
            u0 = b.div(b.madd(s, float(w), b.madd(k0, float(tw), float(bd))), float(d * tw))
            v = b.div(b.madd(t, float(h), float(bd)), float(h + 2 * bd))

            def read(u):
                tex = b.node("ShaderNodeTexImage", interpolation="Linear", extension="EXTEND")
                tex.image = atlas_image
                b.link(b.combine(u, v, 0.0), tex.inputs["Vector"])
                # Non-Color grey: R is the stored value.
                return b.separate(tex.outputs["Color"])[0]

            a = read(u0)
            c = read(b.add(u0, 1.0 / d)) if d > 1 else None
        else:
            # Bilinear by hand from Closest reads at texel centres: the atlas
            # coordinate jumps between slices from pixel to pixel, which makes
            # Eevee's Linear lookups pick a coarse mipmap (blurring slices
            # together); Closest reads are exact in both engines.
            x0, y0, fx, fy = footprint(b, s, t, layout)
            du = 1.0 / (d * tw)
            dv = 1.0 / (h + 2 * bd)
            # Texel centre (x0, y0) of slice k0 in atlas coordinates.
            p00 = b.combine(b.madd(b.add(x0, 0.5), du, b.mul(k0, 1.0 / d)), b.mul(b.add(y0, 0.5), dv), 0.0)

            def fetch(p):
                tex = b.node("ShaderNodeTexImage", interpolation="Closest", extension="EXTEND")
                tex.image = atlas_image
                b.link(p, tex.inputs["Vector"])
                return tex

            if filtering == "GATHER":
                # One read: R, G, B, A hold the texel and its right, upper and
                # upper-right neighbours (core.distance.gather_quads).
                def read(p):
                    tex = fetch(p)
                    c00, c10, c01 = b.separate(tex.outputs["Color"])
                    bottom = b.mix_float(fx, c00, c10)
                    top = b.mix_float(fx, c01, tex.outputs["Alpha"])
                    return b.mix_float(fy, bottom, top)
            else:
                def read(p):
                    # Grey Non-Color texels: every channel holds the value.
                    def at(q):
                        return fetch(q).outputs["Color"]

                    bottom = b.mix_vector(fx, at(p), at(b.vadd(p, (du, 0.0, 0.0))))
                    top = b.mix_vector(fx, at(b.vadd(p, (0.0, dv, 0.0))), at(b.vadd(p, (du, dv, 0.0))))
                    return b.separate(b.mix_vector(fy, bottom, top))[0]

            a = read(p00)
            c = read(b.vadd(p00, (1.0 / d, 0.0, 0.0))) if d > 1 else None
        dist = b.mix_float(frac, a, c) if c is not None else a
        r = b.sub(b.mul(dist, float(d)), 0.5)
        z_new = b.sub(z, b.div(r, o["L"]))
        z_new = b.math("MINIMUM", b.math("MAXIMUM", z_new, o["Bottom"]), o["Top"])
        b.link(z_new, go.inputs["Z"])

    return common.get_or_create(fit_name(name), REVISION, build)


def ensure_exact_height_group(image, wrap="REPEAT", channel=None):
    """The parallax family's exact height sampler (four Closest reads mixed
    bilinearly, addon/nodes/sampling.py mode EXACT): inside a march Eevee's
    Linear reads are mipmapped, which blurs the height at grazing angles."""
    return march.ensure_height_group(image, wrap, exact=True, channel=channel)


REFINE_STATE = ("zA", "zB")


def ensure_refine_step_group(image, wrap="REPEAT", channel=None):
    """One bisection step of the refinement (core.sphere_trace.refine).

    State zA (above), zB (at or below); constants T0, R, H, m. ``c`` is the
    midpoint; ``c <= z_surface(c)`` moves zB to c, else zA.
    """
    tag = ("" if wrap == "REPEAT" else " clamp") + march.channel_tag(channel)
    name = f"BumpKit PPDM Refine Step v{VERSION}{tag} [{image.name}]"
    hgroup = ensure_exact_height_group(image, wrap, channel)

    def build(g):
        march.step_sockets(g, REFINE_STATE, ("T0", "R", "H", "m"), vectors=("T0", "R"))
        b = TreeBuilder(g)
        gi, go = march.io_nodes(b)
        o = gi.outputs
        c = b.mul(b.add(o["zA"], o["zB"]), 0.5)
        zs = march.surface_z(b, hgroup, march.uv_at(b, o["T0"], o["R"], c), o["H"], o["m"])
        below = march.not_(b, b.math("LESS_THAN", zs, c))
        b.link(march.lerp(b, below, c, o["zA"]), go.inputs["zA"])
        b.link(march.lerp(b, below, o["zB"], c), go.inputs["zB"])

    return common.get_or_create(fit_name(name), REVISION, build)


def group_name(spec, atlas_image, loop, filtering="GATHER"):
    """``"BumpKit PPDM v1 [height] {atlas}"`` plus tags for non-default options (fitted to 63 bytes)."""
    wrap = spec.wrap
    tags = [filtering.lower()] if filtering != "GATHER" else []
    if loop == "UNROLLED":
        tags.append(f"unrolled{spec.march.steps}+{spec.march.refine_steps}")
    tags += march.frame_tags(spec.normal, wrap)
    tags += march.shading_tags(spec.normal, spec.shadow, loop, march.reflects(spec))
    if spec.march.finish_cells:
        tags.append("finish" + (f"{spec.march.finish_cells}" if loop == "UNROLLED" else ""))
    tail = f"{march.image_tag(spec.height_image)} {{{atlas_image.name}}}"
    return fit_name(" ".join([f"BumpKit PPDM v{VERSION}"] + tags + [tail]))


def _filtering(atlas_image, filtering):
    gathered = bool(atlas_image.get(GATHER_PROP, 0))
    if filtering is None:
        filtering = "GATHER" if gathered else "MANUAL"
    if filtering not in FILTERINGS:
        raise PPDMOptionError(f"{filtering!r} is not one of {FILTERINGS}")
    if filtering == "GATHER" and not gathered:
        raise PPDMOptionError(f"atlas {atlas_image.name!r} is not gather-packed; use filtering='MANUAL'")
    if filtering != "GATHER" and gathered:
        raise PPDMOptionError(f"atlas {atlas_image.name!r} is gather-packed; only filtering='GATHER' reads it")
    return filtering


def ensure_ppdm_group(spec, atlas_image, layout, filtering=None, cells=None):
    """Get or build the PPDM group of ``spec`` (technique PPDM).

    From the spec: ``height_image`` (normal from its slopes, shadow march);
    ``march.steps`` (default of the Steps input; UNROLLED: the steps built,
    the input clamped to them), ``march.refine_steps`` (bisection steps on
    the height map within one slice of the sphere-traced hit,
    core.sphere_trace.refine; 0 = Donnelly's method as published),
    ``march.loop``; ``normal`` and ``shadow`` as the parallax family's. The
    wrap (REPEAT / CLAMP) is the atlas layout's.

    ``atlas_image, layout``: from :func:`addon.io.distance_maps.ensure_distance_atlas`.
    ``filtering``: None (GATHER when the atlas image is gather-packed, as
    ensure_distance_atlas makes it, else MANUAL), "GATHER" (2 Closest reads
    per step), "MANUAL" (8 Closest reads per step of a grey atlas) or
    "LINEAR" (2 Linear reads; exact in Cycles only). See :data:`FILTERINGS`.
    ``cells``: ``(image, layout)`` of :func:`addon.io.distance_maps.ensure_exact_cells`, needed
    with ``spec.march.finish_cells`` > 0: the exact finish (core.sphere_trace, ``finish_cells``)
    replaces the bisection, and the group gains the input "Finish Cells".
    """
    check_layout(layout)
    if spec.march.finish_cells and cells is None:
        raise PPDMOptionError("the exact finish (finish cells > 0) needs the cell image of the height")
    try:
        loop = march.resolve_loop(spec.march.loop)
    except ValueError as exc:
        raise PPDMOptionError(str(exc)) from exc
    spec = march.with_height_source(spec).with_(wrap="CLAMP" if layout.get("wrap") == "clamp" else "REPEAT")
    filtering = _filtering(atlas_image, filtering)
    march.check_choices(spec, loop, PPDMOptionError)
    steps, refine_steps = int(spec.march.steps), int(spec.march.refine_steps)
    if not 0 <= refine_steps <= 64:
        raise PPDMOptionError(f"PPDM refine steps must be between 0 and 64, got {refine_steps}")
    if not 1 <= steps <= MAX_STEPS[filtering]:
        raise PPDMOptionError(f"PPDM steps must be between 1 and {MAX_STEPS[filtering]} with {filtering} "
                              f"filtering (Cycles renders longer loops black), got {steps}")
    g = common.get_or_create(group_name(spec, atlas_image, loop, filtering), REVISION,
                             lambda g: _build(g, spec, atlas_image, layout, loop, filtering, cells))
    g["bumpkit_technique"] = "PPDM"
    g["bumpkit_loop"] = loop
    return g


def _refine(b, o, spec, loop, ray, r, hgroup, z_hit, slices):
    """Bisection on the height map within one slice of the traced hit (core.sphere_trace.refine)."""
    H, m = o["Height Scale"], o["Midlevel"]
    t0 = ray.t0
    z_top, z_bottom = march.z_range(b, H, m)
    slab = b.div(H, float(slices))
    za = b.math("MINIMUM", b.add(z_hit, slab), z_top)
    zb = b.math("MAXIMUM", b.sub(z_hit, slab), z_bottom)
    d_top = b.sub(za, march.surface_z(b, hgroup, march.uv_at(b, t0, r, za), H, m))
    d_bottom = b.sub(zb, march.surface_z(b, hgroup, march.uv_at(b, t0, r, zb), H, m))
    # ok = d_top > 0 and d_bottom <= 0 (not 0 < d_bottom), and at least one step.
    ok = b.mul(b.math("GREATER_THAN", d_top, 0.0), march.not_(b, b.math("LESS_THAN", 0.0, d_bottom)))
    ok = b.mul(ok, b.math("GREATER_THAN", o["Refine Steps"], 0.5))
    bis = ensure_refine_step_group(spec.height_image, spec.wrap, spec.height_channel)
    bs = march.run_loop(b, bis, REFINE_STATE, {"zA": za, "zB": zb}, {"T0": t0, "R": r, "H": H, "m": m},
                        o["Refine Steps"], loop, spec.march.refine_steps, guard=o["Refine Steps"])
    return march.lerp(b, ok, z_hit, b.mul(b.add(bs["zA"], bs["zB"]), 0.5))


def _build(g, spec, atlas_image, layout, loop, filtering, cells=None):
    m_ = spec.march
    march.add_inputs(g, steps=(m_.steps, MAX_STEPS[filtering], "Sphere-tracing steps; keep unlinked for Cycles"),
                     refine_steps=(m_.refine_steps,
                                   "Bisection steps on the height map within one slice of the hit (0: plain PPDM)"),
                     shadow=spec.shadow if spec.shadow.on else None)
    d, w, h, _ = layout_consts(layout)
    b, gi, go, H, m, ray, r = march.begin(g, spec)
    o = gi.outputs
    z_top, z_bottom = march.z_range(b, H, m)
    # Voxels per unit descent: |(Vs/Vz W, Vt/Vz Ht, D/H)| (core/sphere_trace.py).
    lx = b.mul(ray.rs, float(w))
    ly = b.mul(ray.rt, float(h))
    lz = b.div(float(d), H)
    length = b.math("SQRT", b.add(b.add(b.mul(lx, lx), b.mul(ly, ly)), b.mul(lz, lz)))
    b.next_column()
    step = ensure_sphere_step_group(atlas_image, layout, filtering)
    consts = {"T0": ray.t0, "R": r, "L": length, "Top": z_top, "Bottom": z_bottom, "H": H, "m": m}
    # Unrolled: the Steps input still counts (steps past it leave Z unchanged).
    state = march.run_loop(b, step, STEP_STATE, {"Z": z_top}, consts, o["Steps"], loop, m_.steps, guard=o["Steps"])
    b.next_column()
    # Exact reads as every other read here (Eevee mipmaps Linear ones).
    hgroup = ensure_exact_height_group(spec.height_image, spec.wrap, spec.height_channel)
    if m_.finish_cells:
        common.add_socket(g, "Finish Cells", "INPUT", "INT", m_.finish_cells, 1, exact_nodes.MAX_CELLS,
                          description="Most cells of the exact finish below the trace; keep unlinked for Cycles")
        back = b.mul(H, FINISH_BACK_SLICES / d)
        z_hit = exact_nodes.finish(b, cells[0], cells[1], ray, r, H, m, state["Z"], back, o["Finish Cells"], loop,
                                   m_.finish_cells)
    else:
        z_hit = _refine(b, o, spec, loop, ray, r, hgroup, state["Z"], d)
    uv_hit = march.uv_at(b, ray.t0, r, z_hit)
    b.next_column()
    normal = march.shading_normal(b, ray, hgroup, uv_hit, H, spec.height_image, spec.normal, spec.wrap)
    lit = shadow.shadow_march(b, gi, ray, hgroup, uv_hit, z_top, spec.height_image, spec.wrap, spec.shadow, loop,
                             exact=True, channel=spec.height_channel)
    march.set_outputs(b, go, uv_hit, b.mul(z_hit, -1.0), normal, march.clamp_mask(b, uv_hit, spec.wrap), lit)
    shadow.add_reflection(g, b, gi, go, ray, hgroup, uv_hit, z_top, spec, spec.height_image, loop, True, normal)
