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

Interface (the parallax family's, addon/nodes/parallax.py):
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

Also here: :func:`ensure_cone_group`, technique CONE (cone step mapping,
Dummer 2006) on a cone map from :func:`addon.distance_maps.ensure_cone_map`,
reference :func:`addon.core.sphere_trace.cone_step`; and
:func:`add_ppdm_script_node`, the OSL version of PPDM (shaders/bumpkit_ppdm.osl).
Names longer than Blender 4.x's 63 bytes are shortened stably (:func:`fit_name`).
"""

from ...core.errors import BumpKitError
from . import common
from . import parallax as px
from .common import TreeBuilder, add_socket

VERSION = 1
REVISION = 3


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
MAX_NAME = common.MAX_NAME_BYTES


def fit_name(name):
    """``name``, or for one longer than :data:`MAX_NAME` bytes a stable
    shortened form (start + hash), so get-or-create lookups find it again
    (the add-on's one implementation: :func:`addon.nodes.common.fit_name`)."""
    return common.fit_name(name, MAX_NAME)


def _layout_consts(layout):
    d = int(layout["slices"])
    w = int(layout["tile_width"])
    h = int(layout["tile_height"])
    b = int(layout["border"])
    return d, w, h, b


def ensure_sphere_step_group(atlas_image, layout, filtering="GATHER"):
    """One sphere-tracing step: state Z; constants T0, R (= V.xy / V.z),
    L (voxels per unit descent), Top, Bottom, H, m.

    Name ``"BumpKit PPDM Step v1 {atlas}"``; D, tile size and border come
    from ``layout`` at build time.
    """
    d, w, h, bd = _layout_consts(layout)
    repeat = layout.get("wrap", "repeat") == "repeat"
    if filtering not in FILTERINGS:
        raise PPDMOptionError(f"{filtering!r} is not one of {FILTERINGS}")
    # One group per filtering; the name says which.
    tag = "" if filtering == "GATHER" else " " + filtering.lower()
    name = f"BumpKit PPDM Step v{VERSION}{tag} {{{atlas_image.name}}}"
    tw = w + 2 * bd

    def build(g):
        add_socket(g, "Z", "INPUT", "FLOAT")
        for s in ("T0", "R"):
            add_socket(g, s, "INPUT", "VECTOR")
        for s in ("L", "Top", "Bottom", "H", "m"):
            add_socket(g, s, "INPUT", "FLOAT")
        add_socket(g, "Z", "OUTPUT", "FLOAT")
        b = TreeBuilder(g)
        gi = b.node("NodeGroupInput")
        go = b.node("NodeGroupOutput")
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
            x = b.madd(s, float(w), float(bd) - 0.5)
            y = b.madd(t, float(h), float(bd) - 0.5)
            x0 = b.math("FLOOR", x)
            y0 = b.math("FLOOR", y)
            fx = b.sub(x, x0)
            fy = b.sub(y, y0)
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


def ensure_exact_height_group(image, wrap="REPEAT"):
    """The parallax family's exact height sampler (four Closest reads mixed
    bilinearly, addon/nodes/sampling.py mode EXACT): inside a march Eevee's
    Linear reads are mipmapped, which blurs the height at grazing angles."""
    return px.ensure_height_group(image, wrap, exact=True)


REFINE_STATE = ("zA", "zB")


def ensure_refine_step_group(image, wrap="REPEAT"):
    """One bisection step of the refinement (core.sphere_trace.refine).

    State zA (above), zB (at or below); constants T0, R, H, m. ``c`` is the
    midpoint; ``c <= z_surface(c)`` moves zB to c, else zA.
    """
    tag = "" if wrap == "REPEAT" else " clamp"
    name = f"BumpKit PPDM Refine Step v{VERSION}{tag} [{image.name}]"
    hgroup = ensure_exact_height_group(image, wrap)

    def build(g):
        for k in REFINE_STATE:
            add_socket(g, k, "INPUT", "FLOAT")
        for k in ("T0", "R"):
            add_socket(g, k, "INPUT", "VECTOR")
        for k in ("H", "m"):
            add_socket(g, k, "INPUT", "FLOAT")
        for k in REFINE_STATE:
            add_socket(g, k, "OUTPUT", "FLOAT")
        b = TreeBuilder(g)
        gi = b.node("NodeGroupInput")
        go = b.node("NodeGroupOutput")
        o = gi.outputs
        c = b.mul(b.add(o["zA"], o["zB"]), 0.5)
        zs = px._surface_z(b, hgroup, px._uv_at(b, o["T0"], o["R"], c), o["H"], o["m"])
        below = px._not(b, b.math("LESS_THAN", zs, c))
        b.link(px._lerp(b, below, c, o["zA"]), go.inputs["zA"])
        b.link(px._lerp(b, below, o["zB"], c), go.inputs["zB"])

    return common.get_or_create(fit_name(name), REVISION, build)


def group_name(height_image, atlas_image, *, loop, steps, tangent_source, uv_map, wrap, normal_source,
               normal_image, shadow, shadow_steps, filtering="GATHER", refine_steps=6):
    tags = []
    if filtering != "GATHER":
        tags.append(filtering.lower())
    if loop == "UNROLLED":
        tags.append(f"unrolled{steps}+{refine_steps}")
    if tangent_source == "ATTRIBUTE":
        tags.append("attr")
    if uv_map:
        tags.append(f"uv={uv_map}")
    if wrap == "CLAMP":
        tags.append("clamp")
    if normal_source != "HEIGHT":
        tags.append(f"{normal_source.lower()}={normal_image.name if normal_image else '?'}")
    if shadow != "NONE":
        tags.append(f"shadow-{shadow.lower()}" + (f"{shadow_steps}" if loop == "UNROLLED" else ""))
    tag = (" " + " ".join(tags)) if tags else ""
    return f"BumpKit PPDM v{VERSION}{tag} [{height_image.name}] {{{atlas_image.name}}}"


def ensure_ppdm_group(height_image, atlas_image, layout, steps=16, unrolled=None, *, tangent_source="MIKKTSPACE",
                      uv_map="", normal_source="HEIGHT", normal_image=None, shadow="NONE", shadow_steps=16,
                      filtering=None, refine_steps=6, **_ignored):
    """Get or build the PPDM group.

    Parameters
    ----------
    height_image : bpy.types.Image, the height map (normal from its slopes,
        shadow march)
    atlas_image, layout : from :func:`addon.distance_maps.ensure_distance_atlas`
    steps : default of the Steps input (UNROLLED: the steps built; the
        input is clamped to them)
    unrolled : None (repeat zone on 5.0+, unrolled on 4.x), True or False
    tangent_source, uv_map, normal_source, normal_image, shadow,
    shadow_steps : as :func:`addon.nodes.parallax.ensure_parallax_group`.
    refine_steps : default of the Refine Steps input: bisection steps on the
        height map within one slice of the sphere-traced hit
        (core.sphere_trace.refine; 0 = Donnelly's method as published).
        UNROLLED: the steps built (the input is clamped to them).
    filtering : None (GATHER when the atlas image is gather-packed, as
        ensure_distance_atlas makes it, else MANUAL), "GATHER" (2 Closest
        reads per step), "MANUAL" (8 Closest reads per step of a grey atlas)
        or "LINEAR" (2 Linear reads; exact in Cycles only, Eevee blurs them
        through mipmaps). See :data:`FILTERINGS`.
    The wrap (REPEAT / CLAMP) is the atlas layout's. Unknown keyword
    options (e.g. min_steps from a caller that passes the parallax set) are
    ignored.
    """
    from ...core.distance import check_layout

    check_layout(layout)
    if unrolled is None:
        loop = px.default_loop()
    else:
        loop = "UNROLLED" if unrolled else "REPEAT"
    if loop == "REPEAT" and not common.REPEAT_ZONES:
        raise PPDMOptionError("repeat zones in shader nodes need Blender 5.0 or later; use unrolled=True")
    wrap = "CLAMP" if layout.get("wrap") == "clamp" else "REPEAT"
    gathered = bool(atlas_image.get(GATHER_PROP, 0))
    if filtering is None:
        filtering = "GATHER" if gathered else "MANUAL"
    if filtering not in FILTERINGS:
        raise PPDMOptionError(f"{filtering!r} is not one of {FILTERINGS}")
    if filtering == "GATHER" and not gathered:
        raise PPDMOptionError(f"atlas {atlas_image.name!r} is not gather-packed; use filtering='MANUAL'")
    if filtering != "GATHER" and gathered:
        raise PPDMOptionError(f"atlas {atlas_image.name!r} is gather-packed; only filtering='GATHER' reads it")
    for value, allowed in ((tangent_source, px.TANGENT_SOURCES), (normal_source, px.NORMAL_SOURCES),
                           (shadow, px.SHADOWS)):
        if value not in allowed:
            raise PPDMOptionError(f"{value!r} is not one of {allowed}")
    if normal_source != "HEIGHT" and normal_image is None:
        raise PPDMOptionError(f"normal_source {normal_source!r} needs a normal_image")
    steps = int(steps)
    refine_steps = int(refine_steps)
    if not 0 <= refine_steps <= 64:
        raise PPDMOptionError(f"PPDM refine steps must be between 0 and 64, got {refine_steps}")
    if not 1 <= steps <= MAX_STEPS[filtering]:
        raise PPDMOptionError(f"PPDM steps must be between 1 and {MAX_STEPS[filtering]} with {filtering} "
                              f"filtering (Cycles renders longer loops black), got {steps}")
    name = group_name(height_image, atlas_image, loop=loop, steps=steps, tangent_source=tangent_source,
                      uv_map=uv_map, wrap=wrap, normal_source=normal_source, normal_image=normal_image,
                      shadow=shadow, shadow_steps=shadow_steps, filtering=filtering, refine_steps=refine_steps)

    def build(g):
        _build(g, height_image, atlas_image, layout, loop, steps, tangent_source, uv_map, wrap, normal_source,
               normal_image, shadow, shadow_steps, filtering, refine_steps)

    g = common.get_or_create(fit_name(name), REVISION, build)
    g["bumpkit_technique"] = "PPDM"
    g["bumpkit_loop"] = loop
    return g


def _build(g, image, atlas_image, layout, loop, steps, tangent_source, uv_map, wrap, normal_source, normal_image,
           shadow, shadow_steps, filtering, refine_steps):
    add_socket(g, "UV", "INPUT", "VECTOR", description="Texture coordinates of the shading point")
    g.interface.items_tree["UV"].hide_value = True
    add_socket(g, "Height Scale", "INPUT", "FLOAT", 0.05, 0.0, description="H, object units")
    add_socket(g, "Midlevel", "INPUT", "FLOAT", 1.0, 0.0, 1.0, description="m: height at the polygon")
    add_socket(g, "Steps", "INPUT", "INT", steps, 1, MAX_STEPS[filtering],
               description="Sphere-tracing steps; keep unlinked for Cycles")
    add_socket(g, "Refine Steps", "INPUT", "INT", refine_steps, 0, 64,
               description="Bisection steps on the height map within one slice of the hit (0: plain PPDM)")
    add_socket(g, "UV Size", "INPUT", "VECTOR", (1.0, 1.0, 0.0),
               description="Object units per UV unit along s and t")
    if shadow != "NONE":
        add_socket(g, "Shadow Steps", "INPUT", "INT", shadow_steps, 1, 1024,
                   description="Steps of the march toward the light")
        add_socket(g, "Light Direction", "INPUT", "VECTOR", (0.0, 0.0, 1.0),
                   description="World space, toward the light")
        add_socket(g, "Shadow Softness", "INPUT", "FLOAT", 0.1, 1e-6,
                   description="SOFT: blocker height (fraction of H) for a full shadow")
    px.add_outputs(g)

    d, w, h, _ = _layout_consts(layout)
    b = TreeBuilder(g)
    gi = b.node("NodeGroupInput")
    go = b.node("NodeGroupOutput")
    o = gi.outputs
    H, m = o["Height Scale"], o["Midlevel"]
    ray = px.view_ray(b, gi, tangent_source, uv_map)
    t0, S, T, N = ray.t0, ray.S, ray.T, ray.N
    rs, rt = ray.rs, ray.rt
    r = b.combine(rs, rt, 0.0)
    z_top = b.mul(b.sub(1.0, m), H)
    z_bottom = b.mul(b.mul(m, -1.0), H)
    # Voxels per unit descent: |(Vs/Vz W, Vt/Vz Ht, D/H)| (core/sphere_trace.py).
    lx = b.mul(rs, float(w))
    ly = b.mul(rt, float(h))
    lz = b.div(float(d), H)
    length = b.math("SQRT", b.add(b.add(b.mul(lx, lx), b.mul(ly, ly)), b.mul(lz, lz)))
    b.next_column()

    step = ensure_sphere_step_group(atlas_image, layout, filtering)
    consts = {"T0": t0, "R": r, "L": length, "Top": z_top, "Bottom": z_bottom, "H": H, "m": m}
    if loop == "UNROLLED":
        # The Steps input still counts: steps past it leave Z unchanged.
        state = {"Z": z_top}
        for i in range(steps):
            n = px._group_node(b, step)
            for k, v in list(state.items()) + list(consts.items()):
                b.set_input(n.inputs[k], v)
            active = b.math("LESS_THAN", float(i), b.sub(o["Steps"], 0.5))
            state = {"Z": px._lerp(b, active, state["Z"], n.outputs["Z"])}
    else:
        state = px._run_loop(b, step, STEP_STATE, {"Z": z_top}, consts, o["Steps"], "REPEAT", steps)
    z_hit = state["Z"]
    b.next_column()

    # Refinement on the height map within one slice (core.sphere_trace.refine).
    hgroup = ensure_exact_height_group(image, wrap)
    slab = b.div(H, float(d))
    za = b.math("MINIMUM", b.add(z_hit, slab), z_top)
    zb = b.math("MAXIMUM", b.sub(z_hit, slab), z_bottom)
    d_top = b.sub(za, px._surface_z(b, hgroup, px._uv_at(b, t0, r, za), H, m))
    d_bottom = b.sub(zb, px._surface_z(b, hgroup, px._uv_at(b, t0, r, zb), H, m))
    # ok = d_top > 0 and d_bottom <= 0 (not 0 < d_bottom), and at least one step.
    ok = b.mul(b.math("GREATER_THAN", d_top, 0.0), px._not(b, b.math("LESS_THAN", 0.0, d_bottom)))
    ok = b.mul(ok, b.math("GREATER_THAN", o["Refine Steps"], 0.5))
    bis = ensure_refine_step_group(image, wrap)
    bconsts = {"T0": t0, "R": r, "H": H, "m": m}
    if loop == "UNROLLED":
        bs = {"zA": za, "zB": zb}
        for i in range(refine_steps):
            n = px._group_node(b, bis)
            for k, v in list(bs.items()) + list(bconsts.items()):
                b.set_input(n.inputs[k], v)
            active = b.math("LESS_THAN", float(i), b.sub(o["Refine Steps"], 0.5))
            bs = {k: px._lerp(b, active, bs[k], n.outputs[k]) for k in REFINE_STATE}
    else:
        bs = px._run_loop(b, bis, REFINE_STATE, {"zA": za, "zB": zb}, bconsts, o["Refine Steps"], "REPEAT",
                          refine_steps)
    z_hit = px._lerp(b, ok, z_hit, b.mul(b.add(bs["zA"], bs["zB"]), 0.5))
    uv_hit = px._uv_at(b, t0, r, z_hit)
    b.next_column()

    depth = b.mul(z_hit, -1.0)
    if wrap == "CLAMP":
        sx, sy, _ = b.separate(uv_hit)
        inside = b.mul(b.mul(b.math("GREATER_THAN", sx, -1e-7), b.math("LESS_THAN", sx, 1.0 + 1e-7)),
                       b.mul(b.math("GREATER_THAN", sy, -1e-7), b.math("LESS_THAN", sy, 1.0 + 1e-7)))
    else:
        inside = 1.0

    iw, ih = image.size
    if normal_source == "HEIGHT":
        n_obj = px._height_normal(b, hgroup, uv_hit, S, T, N, H, max(iw, 1), max(ih, 1))
    else:
        n_obj = px._map_normal(b, normal_image, uv_hit, S, T, N, normal_source, wrap)
    n_world = b.normalize(px._transform(b, n_obj, "NORMAL", "OBJECT", "WORLD"))

    lit = 1.0
    if shadow != "NONE":
        l_obj = b.normalize(px._transform(b, o["Light Direction"], "VECTOR", "WORLD", "OBJECT"))
        ls, lt, lzz = px._to_texture(b, l_obj, S, T, N)
        lz_safe = b.math("MAXIMUM", lzz, px.MIN_VZ)
        lr = b.combine(b.div(ls, lz_safe), b.div(lt, lz_safe), 0.0)
        sn = o["Shadow Steps"]
        if loop == "UNROLLED":
            sn = b.math("MINIMUM", sn, float(shadow_steps))
        # Start ON the surface at the hit UV (raymarch.shadow, start='SURFACE'),
        # as the parallax family: the trace's z_hit lies up to half a slice off
        # the surface without refinement (within the bisection's precision with
        # it); a start below the surface shadows the point itself, one above
        # it misses the walls next to it (measured: floors lit by mistake).
        # Exact reads as every other read here (Eevee mipmaps Linear ones).
        z_light = px._surface_z(b, hgroup, uv_hit, H, m)
        sstep = b.div(b.sub(z_top, z_light), sn)
        sgroup = px.ensure_shadow_step_group(image, wrap, soft=(shadow == "SOFT"), exact=True)
        sconsts = {"UV0": uv_hit, "L": lr, "Z0": z_light, "Step": sstep, "N": sn, "H": H, "m": m,
                   "Softness": o["Shadow Softness"]}
        ss = px._run_loop(b, sgroup, px.SHADOW_STATE, {"I": 0.0, "Occ": 0.0}, sconsts, o["Shadow Steps"], loop,
                          shadow_steps)
        facing = b.math("GREATER_THAN", lzz, 0.0)
        lit = b.mul(facing, px._not(b, b.math("MINIMUM", b.math("MAXIMUM", ss["Occ"], 0.0), 1.0)))

    b.set_input(go.inputs["UV"], uv_hit)
    b.set_input(go.inputs["Depth"], depth)
    b.set_input(go.inputs["Normal"], n_world)
    b.set_input(go.inputs["Mask"], inside)
    b.set_input(go.inputs["Shadow"], lit)


# ---------------------------------------------------------------------------
# OSL (Cycles): shaders/bumpkit_ppdm.osl
# ---------------------------------------------------------------------------
OSL_SHADER = "bumpkit_ppdm.osl"


def add_ppdm_script_node(tree, height_image, atlas_image, layout, *, uv_socket=None, height_scale=0.05,
                         midlevel=1.0, steps=16, refine_steps=6, shadow="NONE", shadow_steps=16, shadow_softness=0.1,
                         light_direction=(0.0, 0.0, 1.0), tangent_source="ATTRIBUTE", uv_map="", scene=None,
                         atlas_file=None, height_file=None):
    """Add a compiled ``bumpkit_ppdm`` Script node to ``tree`` and wire its inputs.

    Same conventions as :func:`addon.osl.add_parallax_script_node`: the images
    are read by path (a packed or generated atlas is written to BumpKit's
    user folder as a float EXR first, never over a user's file);
    ``tangent_source`` 'ATTRIBUTE' (texture-space attributes) or
    'DERIVATIVES'. Returns the node, with outputs "UV", "Depth", "Normal",
    "Mask", "Shadow".
    """
    from .. import osl
    from ...core.distance import check_layout

    check_layout(layout)
    if shadow not in osl.SHADOW_CODES:
        raise BumpKitError(f"unknown shadow mode {shadow!r}; expected one of {sorted(osl.SHADOW_CODES)}")
    if tangent_source not in ("ATTRIBUTE", "DERIVATIVES"):
        raise BumpKitError(f"unknown tangent source {tangent_source!r} for OSL; expected ATTRIBUTE or DERIVATIVES")
    atlas_file = atlas_file or osl.image_file_for_osl(atlas_image)
    height_file = height_file or osl.image_file_for_osl(height_image)
    if scene is not None:
        osl.enable_osl(scene)
    node = tree.nodes.new("ShaderNodeScript")
    node.name = node.label = "BumpKit OSL PPDM"
    node.mode = "INTERNAL"
    node.script = osl.ensure_text(OSL_SHADER)
    osl.compile_script_node(node)
    i = node.inputs
    i["Atlas File"].default_value = str(atlas_file)
    i["Height File"].default_value = str(height_file)
    i["Height Scale"].default_value = float(height_scale)
    i["Midlevel"].default_value = float(midlevel)
    i["Steps"].default_value = int(steps)
    i["Refine Steps"].default_value = int(refine_steps)
    i["Slices"].default_value = int(layout["slices"])
    i["Tile Width"].default_value = int(layout["tile_width"])
    i["Tile Height"].default_value = int(layout["tile_height"])
    i["Border"].default_value = int(layout["border"])
    i["Wrap"].default_value = 1 if layout.get("wrap") == "clamp" else 0
    i["Light Direction"].default_value = tuple(light_direction)
    i["Shadow Mode"].default_value = osl.SHADOW_CODES[shadow]
    i["Shadow Steps"].default_value = int(shadow_steps)
    i["Shadow Softness"].default_value = float(shadow_softness)
    i["Use Derivatives"].default_value = 1 if tangent_source == "DERIVATIVES" else 0
    osl.link_frame_inputs(tree, node, uv_socket, uv_map, tangent_source)
    return node


# ---------------------------------------------------------------------------
# CONE: cone step mapping (Dummer 2006), core.sphere_trace.cone_step
# ---------------------------------------------------------------------------
CONE_STATE = ("U",)


def _gather_bilinear(b, image, layout, s, t):
    """``read(tile, smallest=False)``: exact bilinear value of ``tile`` at (s, t) from a
    gather-packed atlas, or with ``smallest`` the least of its four footprint texels.

    s, t already wrapped (fract) or clamped to [0, 1]; one Closest read.
    """
    d, w, h, bd = _layout_consts(layout)
    tw = w + 2 * bd
    x = b.madd(s, float(w), float(bd) - 0.5)
    y = b.madd(t, float(h), float(bd) - 0.5)
    x0 = b.math("FLOOR", x)
    y0 = b.math("FLOOR", y)
    fx = b.sub(x, x0)
    fy = b.sub(y, y0)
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
        add_socket(g, "U", "INPUT", "FLOAT")
        for k in ("T0", "R"):
            add_socket(g, k, "INPUT", "VECTOR")
        for k in ("G", "H", "m"):
            add_socket(g, k, "INPUT", "FLOAT")
        add_socket(g, "U", "OUTPUT", "FLOAT")
        b = TreeBuilder(g)
        gi = b.node("NodeGroupInput")
        go = b.node("NodeGroupOutput")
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


def ensure_cone_group(height_image, cone_image, layout, steps=16, unrolled=None, *, tangent_source="MIKKTSPACE",
                      uv_map="", **_ignored):
    """Get or build "BumpKit CONE v1 [height] {cone}" (repeat zone on 5.0+, unrolled on 4.x or with
    ``unrolled=True``: ``steps`` step groups, the Steps input clamped to them).

    ``cone_image, layout`` from :func:`addon.distance_maps.ensure_cone_map`.
    Interface as PPDM's without Refine Steps (cone stepping lands on the
    relief itself): inputs UV, Height Scale, Midlevel, Steps, UV Size;
    outputs UV, Depth, Normal, Mask, Shadow (always 1). The numpy authority
    is :func:`addon.core.sphere_trace.cone_step`.
    """
    loop = px.default_loop() if unrolled is None else ("UNROLLED" if unrolled else "REPEAT")
    if loop == "REPEAT" and not common.REPEAT_ZONES:
        raise PPDMOptionError("repeat zones in shader nodes need Blender 5.0 or later; use unrolled=True")
    if not cone_image.get(GATHER_PROP, 0):
        raise PPDMOptionError(f"image {cone_image.name!r} is not a gather-packed cone map")
    if tangent_source not in px.TANGENT_SOURCES:
        raise PPDMOptionError(f"{tangent_source!r} is not one of {px.TANGENT_SOURCES}")
    steps = int(steps)
    if not 1 <= steps <= MAX_STEPS["GATHER"]:
        raise PPDMOptionError(f"CONE steps must be between 1 and {MAX_STEPS['GATHER']}, got {steps}")
    wrap = "CLAMP" if layout.get("wrap") == "clamp" else "REPEAT"
    tags = [t for t, on in ((f"unrolled{steps}", loop == "UNROLLED"), ("attr", tangent_source == "ATTRIBUTE"),
                            (f"uv={uv_map}", bool(uv_map)), ("clamp", wrap == "CLAMP")) if on]
    tag = (" " + " ".join(tags)) if tags else ""
    name = f"BumpKit CONE v{VERSION}{tag} [{height_image.name}] {{{cone_image.name}}}"
    w, h = layout["tile_width"], layout["tile_height"]

    def build(g):
        add_socket(g, "UV", "INPUT", "VECTOR", description="Texture coordinates of the shading point")
        g.interface.items_tree["UV"].hide_value = True
        add_socket(g, "Height Scale", "INPUT", "FLOAT", 0.05, 0.0, description="H, object units")
        add_socket(g, "Midlevel", "INPUT", "FLOAT", 1.0, 0.0, 1.0, description="m: height at the polygon")
        add_socket(g, "Steps", "INPUT", "INT", steps, 1, MAX_STEPS["GATHER"],
                   description="Cone steps; keep unlinked for Cycles")
        add_socket(g, "UV Size", "INPUT", "VECTOR", (1.0, 1.0, 0.0),
                   description="Object units per UV unit along s and t")
        px.add_outputs(g)
        b = TreeBuilder(g)
        gi = b.node("NodeGroupInput")
        go = b.node("NodeGroupOutput")
        o = gi.outputs
        H, m = o["Height Scale"], o["Midlevel"]
        ray = px.view_ray(b, gi, tangent_source, uv_map)
        t0, S, T, N = ray.t0, ray.S, ray.T, ray.N
        rs, rt = ray.rs, ray.rt
        r = b.combine(rs, rt, 0.0)
        gx, gy = b.mul(rs, float(w)), b.mul(rt, float(h))
        gg = b.mul(H, b.math("SQRT", b.add(b.mul(gx, gx), b.mul(gy, gy))))
        b.next_column()
        step = ensure_cone_step_group(cone_image, layout)
        consts = {"T0": t0, "R": r, "G": gg, "H": H, "m": m}
        if loop == "UNROLLED":
            state = {"U": 1.0}
            for i in range(steps):
                n = px._group_node(b, step)
                for k, v in list(state.items()) + list(consts.items()):
                    b.set_input(n.inputs[k], v)
                active = b.math("LESS_THAN", float(i), b.sub(o["Steps"], 0.5))
                state = {"U": px._lerp(b, active, state["U"], n.outputs["U"])}
        else:
            state = px._run_loop(b, step, CONE_STATE, {"U": 1.0}, consts, o["Steps"], "REPEAT", steps)
        z_hit = b.mul(b.sub(state["U"], m), H)
        uv_hit = px._uv_at(b, t0, r, z_hit)
        b.next_column()
        if wrap == "CLAMP":
            sx, sy, _ = b.separate(uv_hit)
            inside = b.mul(b.mul(b.math("GREATER_THAN", sx, -1e-7), b.math("LESS_THAN", sx, 1.0 + 1e-7)),
                           b.mul(b.math("GREATER_THAN", sy, -1e-7), b.math("LESS_THAN", sy, 1.0 + 1e-7)))
        else:
            inside = 1.0
        hgroup = px.ensure_height_group(height_image, wrap)
        iw, ih = height_image.size
        n_obj = px._height_normal(b, hgroup, uv_hit, S, T, N, H, max(iw, 1), max(ih, 1))
        n_world = b.normalize(px._transform(b, n_obj, "NORMAL", "OBJECT", "WORLD"))
        b.set_input(go.inputs["UV"], uv_hit)
        b.set_input(go.inputs["Depth"], b.mul(z_hit, -1.0))
        b.set_input(go.inputs["Normal"], n_world)
        b.set_input(go.inputs["Mask"], inside)
        b.set_input(go.inputs["Shadow"], 1.0)

    g = common.get_or_create(fit_name(name), REVISION, build)
    g["bumpkit_technique"] = "CONE"
    g["bumpkit_loop"] = loop
    return g
