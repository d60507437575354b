# SPDX-License-Identifier: GPL-3.0-or-later
"""The marching skeleton's shadow march: from the hit toward the light, hard,
soft (Tatarchuk's penumbra estimate) or the sun's disc (the visible fraction
of a disc of the sun's angular diameter above the relief's horizon,
:mod:`addon.core.sunlight`). Used by the parallax family and PPDM through
:func:`shadow_march`; the step groups are versioned like every group.
"""

import math

from ...core import specular as core_specular
from ...core.constants import MIN_VZ, SHADOW_BIAS
from ...core.sunlight import LOBE_MIN_ELEVATION, MIN_RADIUS, MIN_TAN
from . import common, march
from .common import TreeBuilder
from .march import (MARCH_STATE, REVISION, VERSION, channel_tag, ensure_height_group, folds, image_tag, io_nodes,
                    lerp, not_, run_loop, step_sockets, surface_z, to_texture, transform)


SHADOW_STATE = ("I", "Occ")


def ensure_shadow_step_group(image, wrap="REPEAT", soft=False, exact=False, channel=None, hgroup=None):
    """One step of the march from the hit toward the light (raymarch.shadow).

    State: I, Occ, and Z / UV (the previous sample; start at Z0 / UV0).
    Sample ``j = I + 1`` (1..N) at ``z_j = Z + Step`` (= Z0 + j * Step up to
    rounding) and ``uv_j = UV + DUV`` with ``DUV = Step * L`` (L = L.xy / L.z);
    ``e_j = (z_surface - z_j) / H``. HARD: Occ = max(Occ, e_j > bias).
    SOFT: Occ = max(Occ, (e_j - bias) * (1 - (j - 1) / N) / Softness).
    Samples past N change nothing (the unrolled variant's clamp). Inputs UV0,
    Z0 and L are the march's start and direction (run_loop derives the
    state's start and DUV from them when not given).
    """
    hgroup, read = _step_height_group(image, wrap, exact, channel, hgroup)
    tag = ("" if wrap == "REPEAT" else " clamp") + (" exact" if exact else "") + channel_tag(channel)
    kind = "Soft" if soft else "Hard"
    name = f"BumpKit {kind} Shadow Step v{VERSION}{tag} {image_tag(image)}{read}"
    fold = ("Fold",) if folds(hgroup) else ()

    def build(g):
        step_sockets(g, SHADOW_STATE + MARCH_STATE,
                     ("UV0", "L", "DUV", "Z0", "Step", "N", "H", "m", "Softness") + fold,
                     vectors=("UV", "UV0", "L", "DUV", "Fold"))
        b = TreeBuilder(g)
        gi, go = io_nodes(b)
        o = gi.outputs
        j = b.add(o["I"], 1.0)
        active = b.math("LESS_THAN", j, b.add(o["N"], 0.5))
        # Stops once fully shadowed (Occ >= 1 clips to 0 light whatever
        # follows); advancing through Occ ties each step to the previous
        # one, which keeps Cycles compiling step by step.
        go_on = b.math("LESS_THAN", o["Occ"], 1.0)
        z = b.add(o["Z"], b.mul(o["Step"], go_on))
        uv = b.vadd(o["UV"], b.vscale(o["DUV"], go_on))
        zs = surface_z(b, hgroup, uv, o["H"], o["m"], o["Fold"] if fold else None)
        # H = 0 would divide by zero; raymarch uses 1 then (e is 0 anyway).
        scale = b.add(o["H"], b.math("COMPARE", o["H"], 0.0, 0.0))
        e = b.div(b.sub(zs, z), scale)
        if soft:
            w = b.sub(1.0, b.div(b.sub(j, 1.0), o["N"]))
            occ = b.div(b.mul(b.sub(e, SHADOW_BIAS), w), o["Softness"])
        else:
            occ = b.math("GREATER_THAN", e, SHADOW_BIAS)
        occ = b.mul(occ, active)
        b.link(j, go.inputs["I"])
        b.link(b.math("MAXIMUM", o["Occ"], occ), go.inputs["Occ"])
        b.link(z, go.inputs["Z"])
        b.link(uv, go.inputs["UV"])

    return common.get_or_create(common.fit_name(name), REVISION, build)


def shadow_march(b, gi, ray, hgroup, uv_hit, z_top, height_image, wrap, shadow, loop, exact, channel=None,
                 fold=None, walk=None):
    """1 = lit: the march toward the light from the surface at the hit UV (raymarch.shadow,
    start='SURFACE'); 1.0 without shadows. The light direction goes world -> object ->
    texture space like the eye vector. ``fold``: the Fold socket of a height group on triangles
    (march.folds; EXACT's grid height, its cells' (a2, b2)), None for the others."""
    if not shadow.on:
        return 1.0
    o = gi.outputs
    H, m = o["Height Scale"], o["Midlevel"]
    l_obj = b.normalize(transform(b, o["Light Direction"], "VECTOR", "WORLD", "OBJECT"))
    ls, lt, lz = to_texture(b, l_obj, ray.S, ray.T, ray.N)
    if shadow.mode == "DISC":
        return disc_shadow_march(b, gi, (ls, lt, lz), hgroup, uv_hit, z_top, height_image, wrap, shadow, loop,
                                 exact, fold=fold, walk=walk)
    lz_safe = b.math("MAXIMUM", lz, MIN_VZ)
    lr = b.combine(b.div(ls, lz_safe), b.div(lt, lz_safe), 0.0)
    sn = o["Shadow Steps"]
    if loop == "UNROLLED":
        sn = b.math("MINIMUM", sn, float(shadow.steps))
    # Start ON the surface at the hit UV: a start below it (parallax's z_hit
    # belongs to the unshifted UV; a sphere trace stops up to half a slice off)
    # shadows the point itself, one above it misses the walls next to it.
    fold = fold if folds(hgroup) else None
    z_light = surface_z(b, hgroup, uv_hit, H, m, fold)
    sstep = b.div(b.sub(z_top, z_light), sn)
    sgroup = ensure_shadow_step_group(height_image, wrap, soft=(shadow.mode == "SOFT"), exact=exact, channel=channel,
                                      hgroup=hgroup)
    sconsts = {"UV0": uv_hit, "L": lr, "Z0": z_light, "Step": sstep, "N": sn, "H": H, "m": m,
               "Softness": o["Shadow Softness"]}
    if fold is not None:
        sconsts["Fold"] = fold
    ss = run_loop(b, sgroup, SHADOW_STATE, {"I": 0.0, "Occ": 0.0}, sconsts, o["Shadow Steps"], loop, shadow.steps)
    facing = b.math("GREATER_THAN", lz, 0.0)
    return b.mul(facing, not_(b, b.math("MINIMUM", b.math("MAXIMUM", ss["Occ"], 0.0), 1.0)))


DISC_STATE = ("I", "Best")


def _step_height_group(image, wrap, exact, channel, hgroup):
    """``(height group, name tag)`` of a step group: ``hgroup`` where given (EXACT's triangles),
    else the image's bilinear read; the tag names a height group that is not the image's own."""
    own = ensure_height_group(image, wrap, exact, channel)
    if hgroup is None or hgroup == own:
        return own, ""
    return hgroup, f" {{{hgroup.name}}}"


def ensure_disc_shadow_step_group(image, wrap="REPEAT", exact=False, hgroup=None):
    """One sample of the horizon toward the sun (core/sunlight.sun_shadow).

    State: I, Best (the largest rise / distance so far, start -1e6) and UV
    (start UV0). Sample ``j = I + 1`` at ``uv_j = UV + DUV`` (``DUV`` = UV per
    step along the sun's azimuth), horizontal distance ``j D``:
    ``Best = max(Best, (z_surface(uv_j) - Z0) / (j D))``. Samples past N change
    nothing; once Best reaches TanTop (the tangent of the disc's top edge) the
    point is fully shadowed and the march stops moving.
    """
    hgroup, read = _step_height_group(image, wrap, exact, None, hgroup)
    tag = ("" if wrap == "REPEAT" else " clamp") + (" exact" if exact else "")
    name = f"BumpKit Disc Shadow Step v{VERSION}{tag} {image_tag(image)}{read}"
    fold = ("Fold",) if folds(hgroup) else ()

    def build(g):
        step_sockets(g, DISC_STATE + ("UV",), ("UV0", "DUV", "Z0", "D", "N", "H", "m", "TanTop") + fold,
                     vectors=("UV", "UV0", "DUV", "Fold"))
        b = TreeBuilder(g)
        gi, go = io_nodes(b)
        o = gi.outputs
        j = b.add(o["I"], 1.0)
        active = b.math("LESS_THAN", j, b.add(o["N"], 0.5))
        go_on = b.mul(b.math("LESS_THAN", o["Best"], o["TanTop"]), active)
        uv = b.vadd(o["UV"], b.vscale(o["DUV"], go_on))
        rise = b.sub(surface_z(b, hgroup, uv, o["H"], o["m"], o["Fold"] if fold else None), o["Z0"])
        tan = b.div(rise, b.math("MAXIMUM", b.mul(j, o["D"]), 1e-12))
        best = lerp(b, go_on, o["Best"], b.math("MAXIMUM", o["Best"], tan))
        b.link(j, go.inputs["I"])
        b.link(best, go.inputs["Best"])
        b.link(uv, go.inputs["UV"])

    return common.get_or_create(common.fit_name(name), REVISION, build)


def disc_fraction(b, x, r):
    """Visible fraction of a disc of radius r whose centre is x above a straight horizon."""
    u = b.math("MAXIMUM", b.math("MINIMUM", b.div(x, r), 1.0), -1.0)
    seg = b.add(b.mul(u, b.math("SQRT", b.sub(1.0, b.mul(u, u)))), b.math("ARCSINE", u))
    return b.madd(seg, 1.0 / math.pi, 0.5)


def _horizon(b, gi, hgroup, uv_hit, z_top, height_image, wrap, shadow, loop, exact, fold, direction, tan_low,
             tan_top, walk=None):
    """``(best, D)``: the horizon's largest tangent from the surface at ``uv_hit`` along ``direction``
    (UV per horizontal unit), over Shadow Steps samples ``D`` apart, ``D`` such that the last one
    stands where a ray of tangent ``tan_low`` leaves the top (core/sunlight's ``dist``); uniform
    samples (the disc step group, stopping once the tangent reaches ``tan_top``) or ``walk``
    (:func:`disc_shadow_march`)."""
    o = gi.outputs
    H, m = o["Height Scale"], o["Midlevel"]
    sn = o["Shadow Steps"]
    if loop == "UNROLLED":
        sn = b.math("MINIMUM", sn, float(shadow.steps))
    fold = fold if folds(hgroup) else None
    z0 = surface_z(b, hgroup, uv_hit, H, m, fold)
    dist = b.div(b.div(b.math("MAXIMUM", b.sub(z_top, z0), 0.0), sn), tan_low)
    if walk is not None:
        return walk(b, {"UV0": uv_hit, "Dir": direction, "D": dist, "N": sn, "Z0": z0, "H": H, "m": m,
                        "TanTop": tan_top}, fold, o["Shadow Steps"]), dist
    group = ensure_disc_shadow_step_group(height_image, wrap, exact, hgroup)
    consts = {"UV0": uv_hit, "DUV": b.vscale(direction, dist), "Z0": z0, "D": dist, "N": sn, "H": H, "m": m,
              "TanTop": tan_top}
    if fold is not None:
        consts["Fold"] = fold
    best = run_loop(b, group, DISC_STATE, {"I": 0.0, "Best": -1e6, "UV": uv_hit}, consts, o["Shadow Steps"],
                    loop, shadow.steps)["Best"]
    return best, dist


def disc_shadow_march(b, gi, light_ts, hgroup, uv_hit, z_top, height_image, wrap, shadow, loop, exact,
                      angle=None, fold=None, walk=None):
    """1 = the whole sun disc visible: the horizon toward the sun from the surface at the hit UV
    against the disc of the Sun Angle input, or of ``angle`` (core/sunlight.sun_shadow, same samples).
    ``walk``: a function giving the horizon's tangent instead of the uniform samples (EXACT's walk
    over its cells, nodes/exact.horizon_walk), called with the builder and ``{UV0, Dir (UV per
    horizontal unit), D, N, Z0, H, m, TanTop}``, the Fold and the loop's count socket."""
    o = gi.outputs
    ls, lt, lz = light_ts
    theta = b.math("ARCSINE", b.math("MAXIMUM", b.math("MINIMUM", lz, 1.0), -1.0))
    r = b.math("MAXIMUM", b.mul(o["Sun Angle"] if angle is None else angle, 0.5), MIN_RADIUS)
    tan_low = b.math("MAXIMUM", b.math("TANGENT", b.math("MINIMUM", b.sub(theta, r), 0.5 * math.pi - 1e-6)), MIN_TAN)
    tan_top = b.math("TANGENT", b.math("MINIMUM", b.add(theta, r), 0.5 * math.pi - 1e-6))
    tan_sun = b.math("TANGENT", b.math("MAXIMUM", b.math("MINIMUM", theta, 0.5 * math.pi - 1e-6), MIN_VZ))
    direction = b.vscale(b.combine(ls, lt, 0.0), b.div(tan_sun, b.math("MAXIMUM", lz, MIN_VZ)))
    best, _dist = _horizon(b, gi, hgroup, uv_hit, z_top, height_image, wrap, shadow, loop, exact, fold, direction,
                           tan_low, tan_top, walk)
    alpha = b.math("ARCTANGENT", best)
    lit = disc_fraction(b, b.sub(theta, alpha), r)
    return b.mul(lit, b.math("GREATER_THAN", b.add(theta, r), 0.0))


def lobe_share(b, theta, horizon, width):
    """core/specular.lobe_share: the lobe's share above ``horizon`` of its light above the polygon,
    ``(1 + exp(-K theta / w)) / (1 + exp(K (max(horizon, 0) - theta) / w))``, exponents in [-80, 80]."""
    k = b.div(core_specular.LOGISTIC_K, b.math("MAXIMUM", width, 1e-6))

    def exp(x):
        return b.math("EXPONENT", b.math("MAXIMUM", b.math("MINIMUM", x, 80.0), -80.0))

    top = b.add(1.0, exp(b.mul(b.mul(k, theta), -1.0)))
    bottom = b.add(1.0, exp(b.mul(k, b.sub(b.math("MAXIMUM", horizon, 0.0), theta))))
    return b.math("MINIMUM", b.math("MAXIMUM", b.div(top, bottom), 0.0), 1.0)


def reflection_visibility(b, gi, ray, hgroup, uv_hit, z_top, height_image, wrap, shadow, loop, exact, normal,
                          fold=None):
    """The share of the glossy lobe's light above the polygon that sees the sky over the relief
    (core/sunlight.reflection_share, the same samples): the eye mirrored about the world-space
    shading ``normal``, the horizon along its azimuth from the surface at the hit, marched in
    Shadow Steps even samples out to where the ray at ``max(theta - 2 w, LOBE_MIN_ELEVATION)``
    leaves the top, and the lobe's normal spread in elevation (width ``w`` from the Roughness
    input) cut at the polygon's plane (:func:`lobe_share`)."""
    o = gi.outputs
    eye = ray.geo.outputs["Incoming"]
    n = b.normalize(normal)
    refl = b.vsub(b.vscale(n, b.mul(b.dot(n, eye), 2.0)), eye)
    r_obj = b.normalize(transform(b, refl, "VECTOR", "WORLD", "OBJECT"))
    ls, lt, lz = to_texture(b, r_obj, ray.S, ray.T, ray.N)
    sin_t = b.math("MAXIMUM", b.math("MINIMUM", lz, 1.0), -1.0)
    theta = b.math("ARCSINE", sin_t)
    width = b.mul(core_specular.LOBE_WIDTH_K, b.math("POWER", b.math("MAXIMUM", o["Roughness"], 1e-3), 4.0 / 3.0))
    low = b.math("MAXIMUM", b.math("MINIMUM", b.sub(theta, b.mul(width, 2.0)), 0.5 * math.pi - 1e-3),
                 LOBE_MIN_ELEVATION)
    cos_t = b.math("MAXIMUM", b.math("SQRT", b.math("MAXIMUM", b.sub(1.0, b.mul(sin_t, sin_t)), 0.0)), MIN_VZ)
    direction = b.vscale(b.combine(ls, lt, 0.0), b.div(1.0, cos_t))
    best, dist = _horizon(b, gi, hgroup, uv_hit, z_top, height_image, wrap, shadow, loop, exact, fold, direction,
                          b.math("TANGENT", low), 1e30)
    alpha = b.mul(b.math("ARCTANGENT", best), b.math("GREATER_THAN", dist, 0.0))
    return lobe_share(b, theta, alpha, width)


def add_reflection(g, b, gi, go, ray, hgroup, uv_hit, z_top, spec, image, loop, exact, normal, fold=None):
    """The "Reflection" output (:func:`reflection_visibility`) of a marching group whose spec has the
    light split's glossy term (march.reflects); nothing otherwise."""
    if not march.reflects(spec):
        return
    common.add_socket(g, "Roughness", "INPUT", "FLOAT", 0.5, 0.0, 1.0,
                      description="The glossy lobe's roughness (the BSDF's), for the Reflection output")
    common.add_socket(g, "Reflection", "OUTPUT", "FLOAT")
    b.link(reflection_visibility(b, gi, ray, hgroup, uv_hit, z_top, image, spec.wrap, spec.shadow, loop, exact,
                                 normal, fold), go.inputs["Reflection"])
