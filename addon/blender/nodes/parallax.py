# SPDX-License-Identifier: GPL-3.0-or-later
"""Shader node groups for PARALLAX, PARALLAX_LIMITED, RELIEF and POM.

One group per technique, loop variant, option set and height image (shader
groups have no image sockets, so the Image Texture nodes inside reference the
height image). Names carry the version and the image, e.g.
``"BumpKit POM v1 [height.png]"``; non-default options add a tag before the
image, e.g. ``"BumpKit RELIEF v1 unrolled16+6 attr clamp [height.png]"``.

Geometry (shared interface, ``addon/core/raymarch.py`` is the authority):
the relief surface in texture space is ``z(s, t) = (h(s, t) - m) * H``;
the eye vector ``E`` (Geometry > Incoming, normalised in object space) is
solved in the corner frame, ``(Vs, Vt, Vz) = [S T N]^-1 E`` (Cramer's rule
with cross products), and the ray through the shading point ``T0`` reaches
height ``z`` at ``uv(z) = T0 + z * (Vs, Vt) / Vz``.

Interface (inputs):
    UV (VECTOR)           texture coordinates of the shading point; link a
                          UV Map node (materials.py does)
    Height Scale (FLOAT)  H, object units
    Midlevel (FLOAT)      m, default 1 (everything carved inward)
    Steps (INT)           linear steps (RELIEF), the maximum (POM). Leave it
                          unlinked: Cycles needs a constant repeat count
                          (anchors.md).
    Min Steps (INT)       POM only: steps at normal incidence
    Refine Steps (INT)    RELIEF only: bisection steps
    UV Size (VECTOR)      object units per UV unit along s (x) and t (y):
                          scales the frame's unit vectors into S and T. Use
                          (1, 1) with texture-space attributes (they carry
                          the lengths); with MikkTSpace or unit tangent-space
                          attributes, materials.uv_size() measures it.
    Shadow Steps (INT)        shadow variants: steps of the march toward the light
    Light Direction (VECTOR)  world space, toward the light (shadow variants)
    Shadow Softness (FLOAT)   SOFT shadow only: blocker height (fraction of H)
                              that gives a full shadow (raymarch.shadow)
Outputs:
    UV (VECTOR)     shifted UV, drives every texture of the material
    Depth (FLOAT)   -z at the hit, object units below the polygon
    Normal (VECTOR) world-space shading normal at the hit
    Mask (FLOAT)    1 inside [0, 1]^2 (always 1 with wrap REPEAT)
    Shadow (FLOAT)  1 = lit (always 1 without a shadow variant). The march
                    toward the light starts ON the surface at the output
                    UV, z = (h(UV) - m) * H, for every technique
                    (raymarch.shadow, start='SURFACE'); the Light Direction
                    goes world -> object -> texture space like the eye vector.

Loops: on Blender 5.0+ the default uses shader repeat zones. Cycles runs
zero iterations when the count is per-pixel, so every loop repeats a count
that comes straight from an unlinked group input, and POM's per-pixel step
count ``n <= Steps`` is honoured by forcing a hit at step ``n`` (step ``n``
is at ``z_bottom``, always at or below the surface) so the remaining
iterations change nothing. ``loop="UNROLLED"`` (the only choice on 4.2-4.5)
chains one nested step group per step instead; its step counts are fixed
when the group is built and the Steps inputs are clamped to them.

Both variants use the same per-step groups, so they run the same arithmetic.
Eevee could run a per-pixel count, but one material serves both engines, so
both loop the constant maximum (POM costs Steps samples per pixel, not n).

Tangent frame: ``ATTRIBUTE`` reads S and T from the corner attributes (object
space; texture-space mode carries their lengths, exact per corner).
``MIKKTSPACE`` takes the Tangent node's unit tangent t' and the signed
bitangent from a Normal Map node fed the colour (0.5, 1, 0.5) (the Tangent
node has no sign), both brought to object space, then S = UV Size.x * t',
T = UV Size.y * b' (exact for UV maps of uniform scale, an average elsewhere).
N is Geometry > Normal in object space.

Shading normal (``normal_source``): ``HEIGHT`` uses central differences of
the height at the hit, one texel apart: the normal of the surface
``P + s S + t T + (h - m) H N``, i.e. of the Displace modifier's geometry;
``NORMAL_MAP`` / ``HYBRID_*`` decode a tangent-space map sampled at the hit in
the frame t' = normalize(S - N (N.S)), b' = sign (N x t').

Eevee: its default anisotropic filtering (a user preference) blurs the height
where the shifted UV jumps (occlusion edges); renders compared with the
reference turn it off.

Cycles compiles node groups to SVM with a fixed stack. A loop body whose
nodes do not all wait for the previous step overflows it ("out of SVM stack
space, shader too big": POM at 48 steps, RELIEF at 96 in a first version);
the steps here are built so that every node depends on the previous step
(see the note above LINEAR_STATE), and POM and RELIEF compile and match the
reference up to 1024 steps (the inputs' maximum; compile time grows with
the square of the steps: over a minute at 1024 on this machine).
"""

from typing import NamedTuple

from . import common, sampling
from .common import TreeBuilder, add_socket

VERSION = 1
# 2: steps advance as state (Cycles SVM stack), exact sampling option.
# 3: the shadow march starts on the surface at the hit UV.
REVISION = 3
TECHNIQUES = ("PARALLAX", "PARALLAX_LIMITED", "RELIEF", "POM")
LOOPS = ("REPEAT", "UNROLLED")
TANGENT_SOURCES = ("MIKKTSPACE", "ATTRIBUTE")
NORMAL_SOURCES = ("HEIGHT", "NORMAL_MAP", "HYBRID_ALPHA", "HYBRID_BLUE")
SHADOWS = ("NONE", "HARD", "SOFT")
WRAPS = ("REPEAT", "CLAMP")
SAMPLINGS = ("LINEAR", "EXACT")
TANGENT_ATTR = "bumpkit_tangent"
BITANGENT_ATTR = "bumpkit_bitangent"
# Rec.709 luminance (conventions: RGB heights are the luminance; a grey image
# has R = G = B so this is the channel itself).
REC709 = (0.2126, 0.7152, 0.0722)
# Keeps 1 / Vz finite at grazing angles and behind the polygon.
MIN_VZ = 1e-4


def default_loop():
    return "REPEAT" if common.REPEAT_ZONES else "UNROLLED"


# ---------------------------------------------------------------------------
# small helpers
# ---------------------------------------------------------------------------
def _io(b):
    gi = b.node("NodeGroupInput")
    go = b.node("NodeGroupOutput")
    return gi, go


def _not(b, x):
    return b.sub(1.0, x)


def _lerp(b, f, a, c):
    """a + f * (c - a): picks ``c`` where f = 1, ``a`` where f = 0."""
    return b.madd(f, b.sub(c, a), a)


def _uv_at(b, t0, r, z):
    """T0 + z * r (vector)."""
    return b.vadd(t0, b.vscale(r, z))


def _group_node(b, group):
    n = b.node("ShaderNodeGroup")
    n.node_tree = group
    return n


def _tag_image(image):
    return f"[{image.name}]"


# ---------------------------------------------------------------------------
# height sampler: UV -> h in [0, 1] (Linear, Non-Color image)
# ---------------------------------------------------------------------------
def _wrap_tag(wrap, exact):
    return ("" if wrap == "REPEAT" else " clamp") + (" exact" if exact else "")


def ensure_height_group(image, wrap="REPEAT", exact=False):
    """Height sampler group: input UV (VECTOR), output Height (FLOAT).

    ``exact=False``: one Image Texture node, Linear. ``exact=True``: the four
    texel centres around uv read with Closest and mixed bilinearly in nodes,
    as core.texture.sample_bilinear (addon/nodes/sampling.py, mode EXACT).
    Eevee filters Linear reads with mipmaps chosen from the screen-space
    derivatives of the shifted UV, which are large
    at grazing angles and across occlusion edges: the relief blurs there
    (UV error 0.02 at 20 degrees measured); Closest reads are not filtered.
    Cycles reads Linear exactly; exact costs it four reads instead of one.
    """
    # One implementation of the sampler for the whole add-on: the group is
    # sampling.py's "BumpKit Bilinear v1 ..." (same "UV" -> "Height" interface).
    return sampling.ensure_bilinear_group(image, wrap=wrap, mode="EXACT" if exact else "LINEAR")


def _surface_z(b, hgroup, uv, H, m):
    """(h(uv) - m) * H."""
    n = _group_node(b, hgroup)
    b.link(uv, n.inputs["UV"])
    return b.mul(b.sub(n.outputs["Height"], m), H)


# ---------------------------------------------------------------------------
# per-step groups (shared by the repeat-zone and unrolled variants)
# ---------------------------------------------------------------------------
# Cycles' SVM compiler (bpy 5.0.1) unrolls loops and nested groups and then
# compiles, sweep after sweep, every node whose inputs are ready, in node
# order; copies of one body node seem to sit together. A chain inside a step
# that does not wait for the previous step's end (a node fed only from
# outside the loop, or a self-contained chain such as uv -= duv) is thus
# computed for all steps in one sweep, each value holding a stack slot until
# its step runs: the SVM stack overflows after ~40 POM steps (measured).
# So every step starts from the previous step's result: sample positions
# advance as state (Z, UV, Left) through a factor taken from Found / Occ,
# and per-step increments (DUV) are computed once outside the loop.
LINEAR_STATE = ("I", "Left", "Z", "UV", "Found", "zA", "dA", "zB", "dB")


def ensure_linear_step_group(image, wrap="REPEAT", exact=False):
    """One step of the linear search.

    State in/out: I (index of the previous sample; start with -1), Left
    (N - I), Z and UV (z and uv of the previous sample; start with
    Top + Step and uv(Top + Step)), Found, zA / dA (z and z - z_surface of
    the last sample above), zB / dB (of the first sample at or below).
    Constants: Step (dz per step), DUV (R * Step, the uv change per step),
    Bottom (z_bottom), UVBottom (uv(z_bottom)), H, m.

    Sample ``i = I + 1`` sits at ``z_i = Z - Step`` (= Top - i * Step up to
    float rounding), ``uv_i = UV - DUV``; it counts as below where
    ``z_i <= z_surface`` or ``i >= N`` (step N is z_bottom, below by
    construction, taken exactly as raymarch does).
    """
    tag = _wrap_tag(wrap, exact)
    name = f"BumpKit Linear Step v{VERSION}{tag} {_tag_image(image)}"
    hgroup = ensure_height_group(image, wrap, exact)

    def build(g):
        for s in LINEAR_STATE:
            add_socket(g, s, "INPUT", "VECTOR" if s == "UV" else "FLOAT")
        for s, kind in (("Step", "FLOAT"), ("DUV", "VECTOR"), ("Bottom", "FLOAT"), ("UVBottom", "VECTOR"),
                        ("H", "FLOAT"), ("m", "FLOAT")):
            add_socket(g, s, "INPUT", kind)
        for s in LINEAR_STATE:
            add_socket(g, s, "OUTPUT", "VECTOR" if s == "UV" else "FLOAT")
        b = TreeBuilder(g)
        gi, go = _io(b)
        o = gi.outputs
        i = b.add(o["I"], 1.0)
        # The march stops once Found (go = 0): the samples after the hit are
        # ignored anyway, and advancing through Found ties each step to the
        # end of the previous one, which keeps Cycles compiling step by step.
        go_on = _not(b, o["Found"])
        left = b.sub(o["Left"], go_on)
        last = b.math("LESS_THAN", left, 0.5)
        z = _lerp(b, last, b.sub(o["Z"], b.mul(o["Step"], go_on)), o["Bottom"])
        uv = b.mix_vector(last, b.vsub(o["UV"], b.vscale(o["DUV"], go_on)), o["UVBottom"])
        zs = _surface_z(b, hgroup, uv, o["H"], o["m"])
        d = b.sub(z, zs)
        # z <= zs  <=>  not (zs < z)
        below = _not(b, b.math("LESS_THAN", zs, z))
        below = b.math("MAXIMUM", below, last)
        first = b.mul(_not(b, o["Found"]), below)
        above = b.mul(_not(b, o["Found"]), _not(b, below))
        b.link(i, go.inputs["I"])
        b.link(left, go.inputs["Left"])
        b.link(z, go.inputs["Z"])
        b.link(uv, go.inputs["UV"])
        b.link(b.math("MAXIMUM", o["Found"], below), go.inputs["Found"])
        b.link(_lerp(b, above, o["zA"], z), go.inputs["zA"])
        b.link(_lerp(b, above, o["dA"], d), go.inputs["dA"])
        b.link(_lerp(b, first, o["zB"], z), go.inputs["zB"])
        b.link(_lerp(b, first, o["dB"], d), go.inputs["dB"])

    return common.get_or_create(common.fit_name(name), REVISION, build)


BISECT_STATE = ("I", "zA", "zB")


def ensure_bisect_step_group(image, wrap="REPEAT", exact=False):
    """One bisection step between zA (above) and zB (at or below).

    Constants: T0, R, N (steps to run: with I >= N the step changes nothing,
    which clamps the unrolled variant), H, m. (Every node depends on zA / zB,
    so Cycles compiles it step by step.)
    """
    tag = _wrap_tag(wrap, exact)
    name = f"BumpKit Bisect Step v{VERSION}{tag} {_tag_image(image)}"
    hgroup = ensure_height_group(image, wrap, exact)

    def build(g):
        for s in BISECT_STATE:
            add_socket(g, s, "INPUT", "FLOAT")
        for s in ("T0", "R"):
            add_socket(g, s, "INPUT", "VECTOR")
        for s in ("N", "H", "m"):
            add_socket(g, s, "INPUT", "FLOAT")
        for s in BISECT_STATE:
            add_socket(g, s, "OUTPUT", "FLOAT")
        b = TreeBuilder(g)
        gi, go = _io(b)
        o = gi.outputs
        active = b.math("LESS_THAN", o["I"], b.sub(o["N"], 0.5))
        c = b.mul(b.add(o["zA"], o["zB"]), 0.5)
        zs = _surface_z(b, hgroup, _uv_at(b, o["T0"], o["R"], c), o["H"], o["m"])
        below = b.mul(_not(b, b.math("LESS_THAN", zs, c)), active)
        above = b.mul(_not(b, below), active)
        b.link(b.add(o["I"], 1.0), go.inputs["I"])
        b.link(_lerp(b, above, o["zA"], c), go.inputs["zA"])
        b.link(_lerp(b, below, o["zB"], c), go.inputs["zB"])

    return common.get_or_create(common.fit_name(name), REVISION, build)


SHADOW_STATE = ("I", "Occ")
#: State the shadow step also carries; _run_loop starts it from Z0 / UV0.
SHADOW_MARCH = ("Z", "UV")
#: As addon/core/raymarch.SHADOW_BIAS: a blocker must rise this fraction of H above the light ray.
SHADOW_BIAS = 1e-4


def ensure_shadow_step_group(image, wrap="REPEAT", soft=False, exact=False):
    """One step of the march from the hit toward the light (raymarch.shadow).

    State: I, Occ, and Z / UV (the previous sample; start at Z0 / UV0).
    Sample ``j = I + 1`` (1..N) at ``z_j = Z + Step`` (= Z0 + j * Step up to
    rounding) and ``uv_j = UV + DUV`` with ``DUV = Step * L`` (L = L.xy / L.z);
    ``e_j = (z_surface - z_j) / H``. HARD: Occ = max(Occ, e_j > bias).
    SOFT: Occ = max(Occ, (e_j - bias) * (1 - (j - 1) / N) / Softness).
    Samples past N change nothing (the unrolled variant's clamp). Inputs UV0,
    Z0 and L are the march's start and direction (_run_loop derives the
    state's start and DUV from them when not given).
    """
    tag = _wrap_tag(wrap, exact)
    kind = "Soft" if soft else "Hard"
    name = f"BumpKit {kind} Shadow Step v{VERSION}{tag} {_tag_image(image)}"
    hgroup = ensure_height_group(image, wrap, exact)

    def build(g):
        for s in SHADOW_STATE:
            add_socket(g, s, "INPUT", "FLOAT")
        add_socket(g, "Z", "INPUT", "FLOAT")
        add_socket(g, "UV", "INPUT", "VECTOR")
        for s in ("UV0", "L", "DUV"):
            add_socket(g, s, "INPUT", "VECTOR")
        for s in ("Z0", "Step", "N", "H", "m", "Softness"):
            add_socket(g, s, "INPUT", "FLOAT")
        for s in SHADOW_STATE:
            add_socket(g, s, "OUTPUT", "FLOAT")
        add_socket(g, "Z", "OUTPUT", "FLOAT")
        add_socket(g, "UV", "OUTPUT", "VECTOR")
        b = TreeBuilder(g)
        gi, go = _io(b)
        o = gi.outputs
        j = b.add(o["I"], 1.0)
        active = b.math("LESS_THAN", j, b.add(o["N"], 0.5))
        # Stops once fully shadowed (Occ >= 1 clips to 0 light whatever
        # follows); advancing through Occ ties each step to the previous
        # one, which keeps Cycles compiling step by step.
        go_on = b.math("LESS_THAN", o["Occ"], 1.0)
        z = b.add(o["Z"], b.mul(o["Step"], go_on))
        uv = b.vadd(o["UV"], b.vscale(o["DUV"], go_on))
        zs = _surface_z(b, hgroup, uv, o["H"], o["m"])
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


# ---------------------------------------------------------------------------
# loops
# ---------------------------------------------------------------------------
def _state_kind(step_group, name):
    item = step_group.interface.items_tree.get(name)
    return "VECTOR" if item is not None and item.socket_type == "NodeSocketVector" else "FLOAT"


def _run_loop(b, step_group, state_names, init, consts, count_socket, loop, unrolled):
    """Runs ``step_group`` over the state, ``count_socket`` times (REPEAT) or
    ``unrolled`` times (UNROLLED). Returns {name: final socket}.

    ``init``: {state name: socket or constant}; ``consts``: {input name:
    socket or constant} wired into every step. Steps that march (outputs Z
    and UV beside ``state_names``) get them as state too, started from the
    constants Z0 / UV0, and DUV = L * Step is computed once here when not
    given (see the note above LINEAR_STATE).
    """
    state_names = list(state_names)
    init = dict(init)
    consts = dict(consts)
    outs = {s.name for s in step_group.interface.items_tree if getattr(s, "in_out", "") == "OUTPUT"}
    for k in SHADOW_MARCH:
        if k in outs and k not in state_names:
            state_names.append(k)
            init.setdefault(k, consts.get(k + "0"))
    ins = {s.name for s in step_group.interface.items_tree if getattr(s, "in_out", "") == "INPUT"}
    if "DUV" in ins and "DUV" not in consts and "L" in consts:
        consts["DUV"] = b.vscale(consts["L"], consts["Step"])
    if loop == "UNROLLED":
        state = dict(init)
        for _ in range(unrolled):
            n = _group_node(b, step_group)
            for k, v in list(state.items()) + list(consts.items()):
                b.set_input(n.inputs[k], v)
            state = {k: n.outputs[k] for k in state_names}
        return state
    rin = b.node("GeometryNodeRepeatInput")
    rout = b.node("GeometryNodeRepeatOutput")
    rin.pair_with_output(rout)
    rout.repeat_items.clear()
    for k in state_names:
        rout.repeat_items.new(_state_kind(step_group, k), k)
    b.set_input(rin.inputs["Iterations"], count_socket)
    for k in state_names:
        b.set_input(rin.inputs[k], init[k])
    n = _group_node(b, step_group)
    for k in state_names:
        b.link(rin.outputs[k], n.inputs[k])
    for k, v in consts.items():
        b.set_input(n.inputs[k], v)
    for k in state_names:
        b.link(n.outputs[k], rout.inputs[k])
    return {k: rout.outputs[k] for k in state_names}


# ---------------------------------------------------------------------------
# frame and view vector
# ---------------------------------------------------------------------------
def _frame(b, gi, tangent_source, uv_map):
    """Object-space S, T (with lengths from UV Size) and unit N."""
    geo = b.node("ShaderNodeNewGeometry")
    n_obj = b.normalize(_transform(b, geo.outputs["Normal"], "NORMAL", "WORLD", "OBJECT"))
    if tangent_source == "ATTRIBUTE":
        ta = b.node("ShaderNodeAttribute", attribute_type="GEOMETRY", attribute_name=TANGENT_ATTR)
        ba = b.node("ShaderNodeAttribute", attribute_type="GEOMETRY", attribute_name=BITANGENT_ATTR)
        s_dir, t_dir = ta.outputs["Vector"], ba.outputs["Vector"]
    else:
        # The Tangent node gives MikkTSpace's unit tangent without a sign;
        # a Normal Map node fed the tangent-space +Y colour returns the signed
        # bitangent (sign * N x t') of the same frame.
        tn = b.node("ShaderNodeTangent", direction_type="UV_MAP", uv_map=uv_map)
        nm = b.node("ShaderNodeNormalMap", space="TANGENT", uv_map=uv_map)
        nm.inputs["Color"].default_value = (0.5, 1.0, 0.5, 1.0)
        nm.inputs["Strength"].default_value = 1.0
        t_obj = _transform(b, tn.outputs["Tangent"], "VECTOR", "WORLD", "OBJECT")
        b_obj = _transform(b, nm.outputs["Normal"], "VECTOR", "WORLD", "OBJECT")
        t_unit = b.normalize(b.vsub(t_obj, b.vscale(n_obj, b.dot(n_obj, t_obj))))
        nxt = b.cross(n_obj, t_unit)
        sign = b.math("SIGN", b.dot(b_obj, nxt))
        s_dir, t_dir = t_unit, b.vscale(nxt, sign)
    size = b.separate(gi.outputs["UV Size"])
    S = b.vscale(s_dir, size[0])
    T = b.vscale(t_dir, size[1])
    return S, T, n_obj, geo


def _transform(b, v, vector_type, src, dst):
    n = b.node("ShaderNodeVectorTransform", vector_type=vector_type, convert_from=src, convert_to=dst)
    b.link(v, n.inputs["Vector"])
    return n.outputs["Vector"]


def _to_texture(b, v_obj, S, T, N):
    """(Vs, Vt, Vz) = [S T N]^-1 v, by Cramer's rule. Returns three sockets."""
    det = b.dot(S, b.cross(T, N))
    vs = b.div(b.dot(v_obj, b.cross(T, N)), det)
    vt = b.div(b.dot(v_obj, b.cross(N, S)), det)
    vz = b.div(b.dot(v_obj, b.cross(S, T)), det)
    return vs, vt, vz


def _height_normal(b, hgroup, uv, S, T, N, H, width, height):
    """Object-space normal of the relief at uv from central differences.

    The surface P = s S + t T + (h - m) H N has tangents S + H h_s N and
    T + H h_t N; their cross product, turned toward N, is the normal the
    Displace modifier's geometry has.
    """
    es, et = 1.0 / width, 1.0 / height

    def h_at(ds, dt):
        n = _group_node(b, hgroup)
        b.link(b.vadd(uv, (ds, dt, 0.0)), n.inputs["UV"])
        return n.outputs["Height"]

    hs = b.div(b.sub(h_at(es, 0.0), h_at(-es, 0.0)), 2.0 * es)
    ht = b.div(b.sub(h_at(0.0, et), h_at(0.0, -et)), 2.0 * et)
    du = b.vadd(S, b.vscale(N, b.mul(H, hs)))
    dv = b.vadd(T, b.vscale(N, b.mul(H, ht)))
    n = b.cross(du, dv)
    n = b.vscale(n, b.math("SIGN", b.dot(n, N)))
    return b.normalize(n)


def _map_normal(b, image, uv, S, T, N, source, wrap):
    """Object-space normal from a tangent-space normal / hybrid map at uv."""
    tex = b.node("ShaderNodeTexImage", interpolation="Linear", extension="REPEAT" if wrap == "REPEAT" else "EXTEND")
    tex.image = image
    b.link(uv, tex.inputs["Vector"])
    c = b.vmath("MULTIPLY_ADD", tex.outputs["Color"], (2.0, 2.0, 2.0), (-1.0, -1.0, -1.0))
    x, y, z = b.separate(c)
    if source == "HYBRID_BLUE":
        z = b.math("SQRT", b.math("MAXIMUM", b.sub(1.0, b.add(b.mul(x, x), b.mul(y, y))), 0.0))
    # conventions: t' = normalize(S - N (N.S)), b' = sign (N x t').
    t_unit = b.normalize(b.vsub(S, b.vscale(N, b.dot(N, S))))
    nxt = b.cross(N, t_unit)
    sign = b.math("SIGN", b.dot(nxt, T))
    bt = b.vscale(nxt, sign)
    n = b.vadd(b.vadd(b.vscale(t_unit, x), b.vscale(bt, y)), b.vscale(N, z))
    return b.normalize(n)


#: Outputs of every marching group (parallax family, PPDM, CONE), in order.
OUTPUTS = (("UV", "VECTOR"), ("Depth", "FLOAT"), ("Normal", "VECTOR"), ("Mask", "FLOAT"), ("Shadow", "FLOAT"))


def add_outputs(g):
    """The shared output sockets of a marching group."""
    for name, kind in OUTPUTS:
        add_socket(g, name, "OUTPUT", kind)


class ViewRay(NamedTuple):
    """The eye ray in texture space at the shaded point (sockets); see core/raymarch.py."""

    t0: object      # start UV (z dropped)
    S: object
    T: object
    N: object
    geo: object     # the Geometry node
    e_obj: object   # unit toward-eye vector, object space
    vs: object      # V = [S T N]^-1 e_obj
    vt: object
    vz: object
    rs: object      # V.xy / max(V.z, MIN_VZ): UV shift per unit of z
    rt: object


def view_ray(b, gi, tangent_source, uv_map):
    """Build the texture-space eye ray that every marching group starts from."""
    # The material links a UV Map node here (shader group inputs cannot fall
    # back to a UV map by themselves); z is dropped so uv(z) stays 2D.
    t0 = b.vmath("MULTIPLY", gi.outputs["UV"], (1.0, 1.0, 0.0))
    S, T, N, geo = _frame(b, gi, tangent_source, uv_map)
    e_obj = b.normalize(_transform(b, geo.outputs["Incoming"], "VECTOR", "WORLD", "OBJECT"))
    vs, vt, vz = _to_texture(b, e_obj, S, T, N)
    vz_safe = b.math("MAXIMUM", vz, MIN_VZ)
    return ViewRay(t0, S, T, N, geo, e_obj, vs, vt, vz, b.div(vs, vz_safe), b.div(vt, vz_safe))


# ---------------------------------------------------------------------------
# the technique groups
# ---------------------------------------------------------------------------
def group_name(technique, image, *, loop=None, steps=32, refine_steps=6, tangent_source="MIKKTSPACE",
               uv_map="", wrap="REPEAT", normal_source="HEIGHT", normal_image=None, shadow="NONE",
               shadow_steps=16, sampling="LINEAR"):
    loop = loop or default_loop()
    tags = []
    if loop == "UNROLLED" and technique in ("RELIEF", "POM"):
        tags.append(f"unrolled{steps}" + (f"+{refine_steps}" if technique == "RELIEF" else ""))
    if tangent_source == "ATTRIBUTE":
        tags.append("attr")
    if uv_map:
        tags.append(f"uv={uv_map}")
    if wrap == "CLAMP":
        tags.append("clamp")
    if sampling == "EXACT":
        tags.append("exact")
    if normal_source != "HEIGHT":
        tags.append(f"{normal_source.lower()}={normal_image.name if normal_image else '?'}")
    if shadow != "NONE":
        tags.append(f"shadow-{shadow.lower()}" + (f"{shadow_steps}" if loop == "UNROLLED" else ""))
    tag = (" " + " ".join(tags)) if tags else ""
    # Fitted to 63 bytes (Blender 4.x) stably: get-or-create finds it again.
    return common.fit_name(f"BumpKit {technique} v{VERSION}{tag} {_tag_image(image)}")


def ensure_parallax_group(technique, height_image, *, loop=None, steps=32, min_steps=8, refine_steps=6,
                          tangent_source="MIKKTSPACE", uv_map="", wrap="REPEAT", normal_source="HEIGHT",
                          normal_image=None, shadow="NONE", shadow_steps=16, sampling="LINEAR"):
    """Get or build the group of ``technique`` for ``height_image``.

    Parameters
    ----------
    technique : one of TECHNIQUES
    height_image : bpy.types.Image (made Non-Color by the caller)
    loop : "REPEAT" (5.0+) or "UNROLLED"; None picks the version's default
    steps, min_steps, refine_steps : defaults of the inputs; for UNROLLED
        also the number of steps built (the inputs are clamped to them)
    tangent_source : "MIKKTSPACE" (Tangent node on ``uv_map``, "" = active)
        or "ATTRIBUTE" (bumpkit_tangent / bumpkit_bitangent)
    wrap : "REPEAT" or "CLAMP" (EXTEND sampling, Mask = 0 outside [0, 1]^2)
    normal_source : "HEIGHT" (the height's own slopes), "NORMAL_MAP",
        "HYBRID_ALPHA" or "HYBRID_BLUE" (``normal_image`` sampled at the hit)
    shadow : "NONE", "HARD" or "SOFT"
    shadow_steps : default of "Shadow Steps" (UNROLLED: the steps built)
    sampling : "LINEAR" (one Linear read per sample, exact in Cycles) or
        "EXACT" (bilinear from four Closest reads: exact in Eevee too, see
        :func:`ensure_height_group`)
    """
    if technique not in TECHNIQUES:
        raise ValueError(f"unknown technique {technique!r}; expected one of {TECHNIQUES}")
    loop = loop or default_loop()
    if loop == "REPEAT" and not common.REPEAT_ZONES:
        raise ValueError("repeat zones in shader nodes need Blender 5.0 or later; use loop='UNROLLED'")
    if normal_source != "HEIGHT" and normal_image is None:
        raise ValueError(f"normal_source {normal_source!r} needs a normal_image")
    for value, allowed in ((loop, LOOPS), (tangent_source, TANGENT_SOURCES), (wrap, WRAPS), (sampling, SAMPLINGS),
                           (normal_source, NORMAL_SOURCES), (shadow, SHADOWS)):
        if value not in allowed:
            raise ValueError(f"{value!r} is not one of {allowed}")
    name = group_name(technique, height_image, loop=loop, steps=steps, refine_steps=refine_steps,
                      tangent_source=tangent_source, uv_map=uv_map, wrap=wrap, normal_source=normal_source,
                      normal_image=normal_image, shadow=shadow, shadow_steps=shadow_steps, sampling=sampling)

    def build(g):
        _build_technique(g, technique, height_image, loop, steps, min_steps, refine_steps, tangent_source,
                         uv_map, wrap, normal_source, normal_image, shadow, shadow_steps, sampling == "EXACT")

    g = common.get_or_create(name, REVISION, build)
    g["bumpkit_technique"] = technique
    g["bumpkit_loop"] = loop
    return g


def _interface(g, technique, steps, min_steps, refine_steps, shadow, shadow_steps):
    add_socket(g, "UV", "INPUT", "VECTOR", description="Texture coordinates of the shading point")
    g.interface.items_tree["UV"].hide_value = True
    add_socket(g, "Height Scale", "INPUT", "FLOAT", 0.05, 0.0, description="H, object units")
    add_socket(g, "Midlevel", "INPUT", "FLOAT", 1.0, 0.0, 1.0, description="m: height at the polygon")
    if technique in ("RELIEF", "POM"):
        add_socket(g, "Steps", "INPUT", "INT", steps, 1, 1024, description="Linear steps (POM: maximum); keep unlinked for Cycles")
    if technique == "POM":
        add_socket(g, "Min Steps", "INPUT", "INT", min_steps, 1, 1024, description="POM steps at normal incidence")
    if technique == "RELIEF":
        add_socket(g, "Refine Steps", "INPUT", "INT", refine_steps, 0, 64, description="Bisection steps")
    add_socket(g, "UV Size", "INPUT", "VECTOR", (1.0, 1.0, 0.0), description="Object units per UV unit along s and t")
    if shadow != "NONE":
        add_socket(g, "Shadow Steps", "INPUT", "INT", shadow_steps, 1, 1024, description="Steps of the march toward the light; keep unlinked for Cycles")
        add_socket(g, "Light Direction", "INPUT", "VECTOR", (0.0, 0.0, 1.0), description="World space, toward the light")
        add_socket(g, "Shadow Softness", "INPUT", "FLOAT", 0.1, 1e-6, description="SOFT: blocker height (fraction of H) that gives a full shadow")
    add_outputs(g)


def _build_technique(g, technique, image, loop, steps, min_steps, refine_steps, tangent_source, uv_map,
                     wrap, normal_source, normal_image, shadow, shadow_steps, exact=False):
    _interface(g, technique, steps, min_steps, refine_steps, shadow, shadow_steps)
    b = TreeBuilder(g)
    gi, go = _io(b)
    o = gi.outputs
    hgroup = ensure_height_group(image, wrap, exact)
    H, m = o["Height Scale"], o["Midlevel"]

    ray = view_ray(b, gi, tangent_source, uv_map)
    t0, S, T, N, geo, e_obj, vs, vt = ray[:8]
    r = b.combine(ray.rs, ray.rt, 0.0)
    z_top = b.mul(b.sub(1.0, m), H)
    z_bottom = b.mul(b.mul(m, -1.0), H)
    b.next_column()

    if technique in ("PARALLAX", "PARALLAX_LIMITED"):
        z_hit = _surface_z(b, hgroup, t0, H, m)
        if technique == "PARALLAX":
            uv_hit = _uv_at(b, t0, r, z_hit)
        else:
            uv_hit = _uv_at(b, t0, b.combine(vs, vt, 0.0), z_hit)
    else:
        if technique == "RELIEF":
            n_steps = o["Steps"]
        else:
            cos_t = b.math("ABSOLUTE", b.dot(e_obj, N))
            lerp = b.madd(b.sub(o["Min Steps"], o["Steps"]), cos_t, o["Steps"])
            n_steps = b.math("MAXIMUM", 1.0, b.math("FLOOR", b.add(lerp, 0.5)))
            # The loop runs Steps times; n above Steps cannot be reached.
            n_steps = b.math("MINIMUM", n_steps, o["Steps"])
        if loop == "UNROLLED":
            n_steps = b.math("MINIMUM", n_steps, float(steps))
        step = b.div(b.sub(z_top, z_bottom), n_steps)
        lstep = ensure_linear_step_group(image, wrap, exact)
        consts = {"Step": step, "DUV": b.vscale(r, step), "Bottom": z_bottom, "UVBottom": _uv_at(b, t0, r, z_bottom),
                  "H": H, "m": m}
        z_start = b.add(z_top, step)
        init = {"I": -1.0, "Left": b.add(n_steps, 1.0), "Z": z_start, "UV": _uv_at(b, t0, r, z_start),
                "Found": 0.0, "zA": z_top, "dA": 0.0, "zB": z_bottom, "dB": 0.0}
        # Sample 0 (at z_top) outside the loop, steps 1..Steps inside it.
        first = _run_loop(b, lstep, LINEAR_STATE, init, consts, None, "UNROLLED", 1)
        state = _run_loop(b, lstep, LINEAR_STATE, first, consts, o["Steps"], loop, steps)
        b.next_column()
        if technique == "RELIEF":
            bis = ensure_bisect_step_group(image, wrap, exact)
            # A hit at sample 0 leaves zA = zB = z_top: the interval is that point.
            za = state["zA"]
            bconsts = {"T0": t0, "R": r, "N": o["Refine Steps"], "H": H, "m": m}
            binit = {"I": 0.0, "zA": za, "zB": state["zB"]}
            bs = _run_loop(b, bis, BISECT_STATE, binit, bconsts, o["Refine Steps"], loop, refine_steps)
            z_hit = b.mul(b.add(bs["zA"], bs["zB"]), 0.5)
        else:
            denom = b.sub(state["dA"], state["dB"])
            f = b.div(state["dA"], b.math("MAXIMUM", denom, 1e-12))
            z_hit = _lerp(b, f, state["zA"], state["zB"])
        uv_hit = _uv_at(b, t0, r, z_hit)
    b.next_column()

    depth = b.mul(z_hit, -1.0)
    if wrap == "CLAMP":
        sx, sy, _ = b.separate(uv_hit)
        inside = b.mul(b.mul(b.math("GREATER_THAN", sx, -1e-7), b.math("LESS_THAN", sx, 1.0 + 1e-7)),
                       b.mul(b.math("GREATER_THAN", sy, -1e-7), b.math("LESS_THAN", sy, 1.0 + 1e-7)))
    else:
        inside = 1.0

    w, h = image.size
    if normal_source == "HEIGHT":
        n_obj = _height_normal(b, hgroup, uv_hit, S, T, N, H, max(w, 1), max(h, 1))
    else:
        n_obj = _map_normal(b, normal_image, uv_hit, S, T, N, normal_source, wrap)
    n_world = b.normalize(_transform(b, n_obj, "NORMAL", "OBJECT", "WORLD"))

    lit = 1.0
    if shadow != "NONE":
        l_obj = b.normalize(_transform(b, o["Light Direction"], "VECTOR", "WORLD", "OBJECT"))
        ls, lt, lz = _to_texture(b, l_obj, S, T, N)
        lz_safe = b.math("MAXIMUM", lz, MIN_VZ)
        lr = b.combine(b.div(ls, lz_safe), b.div(lt, lz_safe), 0.0)
        sn = o["Shadow Steps"]
        if loop == "UNROLLED":
            sn = b.math("MINIMUM", sn, float(shadow_steps))
        # The light march starts ON the surface at the hit UV (raymarch.shadow,
        # start='SURFACE'): parallax's z_hit belongs to the unshifted UV and
        # lies below the surface at uv_hit, which made lit tops shadow themselves.
        z_light = _surface_z(b, hgroup, uv_hit, H, m)
        sstep = b.div(b.sub(z_top, z_light), sn)
        sgroup = ensure_shadow_step_group(image, wrap, soft=(shadow == "SOFT"), exact=exact)
        sconsts = {"UV0": uv_hit, "L": lr, "Z0": z_light, "Step": sstep, "N": sn, "H": H, "m": m,
                   "Softness": o["Shadow Softness"]}
        ss = _run_loop(b, sgroup, SHADOW_STATE, {"I": 0.0, "Occ": 0.0}, sconsts, o["Shadow Steps"], loop,
                       shadow_steps)
        facing = b.math("GREATER_THAN", lz, 0.0)
        lit = b.mul(facing, _not(b, b.math("MINIMUM", b.math("MAXIMUM", ss["Occ"], 0.0), 1.0)))

    b.set_input(go.inputs["UV"], uv_hit)
    b.set_input(go.inputs["Depth"], depth)
    b.set_input(go.inputs["Normal"], n_world)
    b.set_input(go.inputs["Mask"], inside)
    b.set_input(go.inputs["Shadow"], lit)


def count_nodes(group, seen=None):
    """Nodes in ``group`` including nested groups (each instance counted)."""
    total = 0
    for node in group.nodes:
        total += 1
        if node.bl_idname == "ShaderNodeGroup" and node.node_tree is not None:
            total += count_nodes(node.node_tree)
    return total
