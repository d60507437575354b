# SPDX-License-Identifier: GPL-3.0-or-later
"""The skeleton every marching group is built on (parallax family, PPDM, CONE).

A marching group is: the interface (:func:`add_inputs`, :data:`OUTPUTS`), the
eye ray in texture space (:func:`view_ray`), a loop of per-step groups
(:func:`run_loop`: a repeat zone on Blender 5.0+, guarded unrolled steps on
4.x), the hit, the clamp mask (:func:`clamp_mask`), the shading normal
(:func:`shading_normal`), the march toward the light (:func:`shadow_march`)
and the outputs (:func:`set_outputs`). Only the loop body and what happens
between the ray and the hit differ per technique; the technique modules
(``parallax.py``, ``ppdm.py``, ``cone.py``) supply those.

Geometry (``addon/core/raymarch.py`` is the authority): the relief surface
in texture space is ``z(s, t) = (h(s, t) - m) * H``; the eye vector ``E``
(Geometry > Incoming, normalised in object space) is solved in the corner
frame, ``(Vs, Vt, Vz) = [S T N]^-1 E`` (Cramer's rule with cross products),
and the ray through the shading point ``T0`` reaches height ``z`` at
``uv(z) = T0 + z * (Vs, Vt) / max(Vz, MIN_VZ)``.

Frame: ``ATTRIBUTE`` reads S and T from the corner attributes (object space;
texture-space mode carries their lengths, exact per corner). ``MIKKTSPACE``
takes the Tangent node's unit tangent t' and the signed bitangent from a
Normal Map node fed the colour (0.5, 1, 0.5) (the Tangent node has no sign),
both brought to object space, then S = UV Size.x * t', T = UV Size.y * b'.

Normals and object scale: the Vector Transform node of type NORMAL is the
inverse transpose in Cycles but the plain matrix in Eevee (measured, bpy
5.0.1), which tilts Eevee's normals on non-uniformly scaled objects (POM on a
ramp at scale (2, 1, 0.5): 15.7 degrees). N (world -> object, ``M^T n``) and
the shading normal (object -> world, ``M^-T n``) are therefore built by hand
from the object's axes (:func:`addon.blender.nodes.common.object_to_world_normal`),
as the Normal Map groups do; the results are the same in both engines.

Loops (Cycles, bpy 5.0.1): a repeat zone whose count is per-pixel runs zero
iterations, so every loop repeats a count straight from an unlinked group
input; techniques with a per-pixel count (POM) mask the steps past it.
Unrolled loops (the only choice on 4.2-4.5) chain a fixed number of step
groups; the count input is clamped to them (``guard``: steps past the input
leave the state unchanged).

Cycles compiles node groups to SVM with a fixed stack: a loop body whose nodes
do not all wait for the previous step overflows it. The step groups here and
in the technique modules advance their state through the previous step's
result (see the note in parallax.py above LINEAR_STATE).
"""

from typing import NamedTuple

from ...core.constants import BITANGENT_ATTR, MIN_VZ, TANGENT_ATTR
from ...spec import LOOPS, NORMAL_SOURCES, SAMPLINGS, SHADOW_MODES, TANGENT_SOURCES, WRAPS
from .. import compat
from . import common, sampling
from .common import TreeBuilder, add_socket

VERSION = 1
#: Revision of the step groups built here (shadow steps).
REVISION = 5

#: Outputs of every marching group, in order.
OUTPUTS = (("UV", "VECTOR"), ("Depth", "FLOAT"), ("Normal", "VECTOR"), ("Mask", "FLOAT"), ("Shadow", "FLOAT"))


def check_choices(spec, loop, error=ValueError):
    """Refuse (with ``error``) a spec option a marching group cannot build: a loop, tangent source,
    wrap, sampling, normal source or shadow mode outside its choices, or a normal source without
    its image."""
    normal = spec.normal
    if normal.source != "HEIGHT" and normal.image is None:
        raise error(f"normal source {normal.source!r} needs an image")
    for value, allowed in ((loop, LOOPS), (normal.tangent_source, TANGENT_SOURCES), (spec.wrap, WRAPS),
                           (spec.march.sampling, SAMPLINGS), (normal.source, NORMAL_SOURCES),
                           (spec.shadow.mode, SHADOW_MODES)):
        if value not in allowed:
            raise error(f"{value!r} is not one of {allowed}")


def with_height_source(spec):
    """``spec`` with ``height_image`` set to the image the heights are read from (a hybrid map alone
    gives its own alpha or blue, ``MaterialSpec.height_channel``)."""
    source = spec.height_source
    return spec if source is spec.height_image else spec.with_(height_image=source)


def resolve_loop(loop):
    """The loop variant to build: ``loop`` or the Blender version's default; refuses repeat zones on 4.x."""
    loop = loop or compat.default_loop()
    if loop == "REPEAT" and not common.REPEAT_ZONES:
        raise ValueError("repeat zones in shader nodes need Blender 5.0 or later; use the UNROLLED loop")
    return loop


# ---------------------------------------------------------------------------
# small socket arithmetic
# ---------------------------------------------------------------------------
def io_nodes(b):
    return b.node("NodeGroupInput"), b.node("NodeGroupOutput")


def not_(b, x):
    return b.sub(1.0, x)


def lerp(b, f, a, c):
    """``(1 - f) a + f c`` as one Mix node: picks ``c`` where f = 1 and ``a`` where f = 0, exactly
    (the former ``a + f (c - a)`` was two Math nodes and rounded at f = 1)."""
    return b.mix_float(f, a, c)


def uv_at(b, t0, r, z):
    """T0 + z * r (vector)."""
    return b.vadd(t0, b.vscale(r, z))


def group_node(b, group):
    n = b.node("ShaderNodeGroup")
    n.node_tree = group
    return n


def image_tag(image):
    return f"[{image.name}]"


def channel_tag(channel):
    """Name tag of a height read from one channel of the image (a hybrid map's A or B), or ""."""
    return f" {channel}" if channel else ""


def ensure_height_group(image, wrap="REPEAT", exact=False, channel=None):
    """Height sampler group: input UV (VECTOR), output Height (FLOAT).

    ``channel`` None reads the conventions' default height (luminance);
    'A' / 'B' read a hybrid map's height channel (``MaterialSpec.height_channel``).

    ``exact=False``: one Image Texture node, Linear. ``exact=True``: the four
    texel centres around uv read with Closest and mixed bilinearly in nodes,
    as core.texture.sample_bilinear (nodes/sampling.py, mode EXACT). Eevee
    filters Linear reads with mipmaps chosen from the screen-space derivatives
    of the shifted UV, which are large at grazing angles and across occlusion
    edges: the relief blurs there (UV error 0.02 at 20 degrees measured);
    Closest reads are not filtered. Cycles reads Linear exactly; exact costs
    it four reads instead of one.
    """
    return sampling.ensure_bilinear_group(image, wrap=wrap, mode="EXACT" if exact else "LINEAR",
                                          channel=channel or "LUMINANCE")


def surface_z(b, hgroup, uv, H, m, fold=None):
    """(h(uv) - m) * H; ``fold`` (a vector socket) into a height group that takes one (:func:`folds`)."""
    n = group_node(b, hgroup)
    b.link(uv, n.inputs["UV"])
    if fold is not None:
        b.link(fold, n.inputs["Fold"])
    return b.mul(b.sub(n.outputs["Height"], m), H)


def folds(hgroup):
    """True for a height group on triangles that takes a Fold input (EXACT's grid height)."""
    return hgroup is not None and bool(hgroup.get("bumpkit_fold"))


# ---------------------------------------------------------------------------
# interface
# ---------------------------------------------------------------------------
def add_inputs(g, *, steps=None, min_steps=None, refine_steps=None, shadow=None):
    """The inputs of a marching group, in the one order all of them share.

    ``steps``: (default, maximum, description) or None; ``min_steps``: default
    or None (POM); ``refine_steps``: (default, description) or None;
    ``shadow``: the spec's Shadow part when the group shadows, else None.
    """
    add_socket(g, "UV", "INPUT", "VECTOR", description="Texture coordinates of the shading point")
    g.interface.items_tree["UV"].hide_value = True
    add_socket(g, "Height Scale", "INPUT", "FLOAT", 0.05, 0.0, description="H, object units")
    add_socket(g, "Midlevel", "INPUT", "FLOAT", 1.0, 0.0, 1.0, description="m: height at the polygon")
    if steps is not None:
        default, most, text = steps
        add_socket(g, "Steps", "INPUT", "INT", default, 1, most, description=text)
    if min_steps is not None:
        add_socket(g, "Min Steps", "INPUT", "INT", min_steps, 1, 1024, description="POM steps at normal incidence")
    if refine_steps is not None:
        default, text = refine_steps
        add_socket(g, "Refine Steps", "INPUT", "INT", default, 0, 64, description=text)
    add_socket(g, "UV Size", "INPUT", "VECTOR", (1.0, 1.0, 0.0), description="Object units per UV unit along s and t")
    if shadow is not None:
        add_socket(g, "Shadow Steps", "INPUT", "INT", shadow.steps, 1, 1024,
                   description="Steps of the march toward the light; keep unlinked for Cycles")
        add_socket(g, "Light Direction", "INPUT", "VECTOR", (0.0, 0.0, 1.0), description="World space, toward the light")
        add_socket(g, "Shadow Softness", "INPUT", "FLOAT", 0.1, 1e-6,
                   description="SOFT: blocker height (fraction of H) that gives a full shadow")
        if shadow.mode == "DISC":
            add_socket(g, "Sun Angle", "INPUT", "FLOAT", shadow.sun_angle, 0.0, 3.14159,
                       description="DISC: the sun's angular diameter, radians (the sun light's Angle)")
    add_outputs(g)


def step_sockets(g, state, consts, vectors=()):
    """The interface of a loop-body group: ``state`` in, ``consts`` in, ``state`` out (names in
    ``vectors`` are VECTOR sockets, the others FLOAT)."""
    for names, in_out in ((state, "INPUT"), (consts, "INPUT"), (state, "OUTPUT")):
        for name in names:
            add_socket(g, name, in_out, "VECTOR" if name in vectors else "FLOAT")


def begin(g, spec):
    """Builder, group input / output, their sockets, H and m, the view ray and its UV shift r."""
    b = TreeBuilder(g)
    gi, go = io_nodes(b)
    o = gi.outputs
    ray = view_ray(b, gi, spec.normal)
    return b, gi, go, o["Height Scale"], o["Midlevel"], ray, ray_vector(b, ray)


def add_outputs(g):
    """The shared output sockets of a marching group."""
    for name, kind in OUTPUTS:
        add_socket(g, name, "OUTPUT", kind)


def set_outputs(b, go, uv, depth, normal, mask, shadow):
    for name, value in (("UV", uv), ("Depth", depth), ("Normal", normal), ("Mask", mask), ("Shadow", shadow)):
        b.set_input(go.inputs[name], value)


def frame_tags(normal, wrap, exact=False):
    """Name tags of the frame and reads: ``attr``, ``uv=MAP``, ``clamp``, ``exact``."""
    return [tag for tag, on in (("attr", normal.tangent_source == "ATTRIBUTE"), (f"uv={normal.uv_map}", bool(normal.uv_map)),
                                ("clamp", wrap == "CLAMP"), ("exact", exact)) if on]


def reflects(spec):
    """Whether the group also gives the glossy lobe's view of the sky ("Reflection"): with the sun's
    disc and the relief's own light (the light split's glossy term, blender/lighting.py)."""
    return spec.shadow.mode == "DISC" and spec.lighting.bounce and spec.lighting.occlusion != "NONE"


def shading_tags(normal, shadow, loop, reflection=False):
    """Name tags of the shading normal, the shadow and the glossy march (``reflection``, a
    :func:`reflects` spec): ``hybrid_alpha=IMG``, ``shadow-hard16``, ``refl``."""
    tags = []
    if normal.source != "HEIGHT":
        tags.append(f"{normal.source.lower()}={normal.image.name}")
    if shadow.on:
        tags.append(f"shadow-{shadow.mode.lower()}" + (f"{shadow.steps}" if loop == "UNROLLED" else ""))
    if reflection:
        tags.append("refl")
    return tags


def tagged_name(head, tags, tail):
    """``"head tag1 tag2 tail"`` fitted to Blender 4.x's name limit (stable: get-or-create finds it again)."""
    tag = (" " + " ".join(tags)) if tags else ""
    return common.fit_name(f"{head}{tag} {tail}")


# ---------------------------------------------------------------------------
# loops
# ---------------------------------------------------------------------------
def _state_kind(step_group, name):
    item = step_group.interface.items_tree.get(name)
    return "VECTOR" if item is not None and item.socket_type == "NodeSocketVector" else "FLOAT"


#: State a marching step may carry beside its own; run_loop starts it from Z0 / UV0.
MARCH_STATE = ("Z", "UV")


def run_loop(b, step_group, state_names, init, consts, count_socket, loop, unrolled, guard=None):
    """Runs ``step_group`` over the state, ``count_socket`` times (REPEAT) or
    ``unrolled`` times (UNROLLED). Returns {name: final socket}.

    ``init``: {state name: socket or constant}; ``consts``: {input name:
    socket or constant} wired into every step. Steps that march (outputs Z
    and UV beside ``state_names``) get them as state too, started from the
    constants Z0 / UV0, and DUV = L * Step is computed once here when not
    given. ``guard`` (UNROLLED only): a count socket; step i changes the
    state only where i < guard (steps that do not clamp themselves).
    """
    state_names = list(state_names)
    init = dict(init)
    consts = dict(consts)
    outs = {s.name for s in step_group.interface.items_tree if getattr(s, "in_out", "") == "OUTPUT"}
    for k in MARCH_STATE:
        if k in outs and k not in state_names:
            state_names.append(k)
            init.setdefault(k, consts.get(k + "0"))
    ins = {s.name for s in step_group.interface.items_tree if getattr(s, "in_out", "") == "INPUT"}
    if "DUV" in ins and "DUV" not in consts and "L" in consts:
        consts["DUV"] = b.vscale(consts["L"], consts["Step"])
    if loop == "UNROLLED":
        state = dict(init)
        for i in range(unrolled):
            n = group_node(b, step_group)
            for k, v in list(state.items()) + list(consts.items()):
                b.set_input(n.inputs[k], v)
            if guard is None:
                state = {k: n.outputs[k] for k in state_names}
            else:
                active = b.math("LESS_THAN", float(i), b.sub(guard, 0.5))
                state = {k: lerp(b, active, state[k], n.outputs[k]) for k in state_names}
        return state
    rin, rout = b.repeat_zone([(k, _state_kind(step_group, k)) for k in state_names], count_socket)
    for k in state_names:
        b.set_input(rin.inputs[k], init[k])
    n = group_node(b, step_group)
    for k in state_names:
        b.link(rin.outputs[k], n.inputs[k])
    for k, v in consts.items():
        b.set_input(n.inputs[k], v)
    for k in state_names:
        b.link(n.outputs[k], rout.inputs[k])
    return {k: rout.outputs[k] for k in state_names}


# ---------------------------------------------------------------------------
# frame and view ray
# ---------------------------------------------------------------------------
def transform(b, v, vector_type, src, dst):
    n = b.node("ShaderNodeVectorTransform", vector_type=vector_type, convert_from=src, convert_to=dst)
    b.link(v, n.inputs["Vector"])
    return n.outputs["Vector"]


def _frame(b, gi, tangent_source, uv_map, cols):
    """Object-space S, T (with lengths from UV Size) and unit N."""
    geo = b.node("ShaderNodeNewGeometry")
    n_obj = common.world_to_object_normal(b, geo.outputs["Normal"], cols)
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
        t_obj = transform(b, tn.outputs["Tangent"], "VECTOR", "WORLD", "OBJECT")
        b_obj = transform(b, nm.outputs["Normal"], "VECTOR", "WORLD", "OBJECT")
        t_unit = b.normalize(b.vsub(t_obj, b.vscale(n_obj, b.dot(n_obj, t_obj))))
        nxt = b.cross(n_obj, t_unit)
        sign = b.math("SIGN", b.dot(b_obj, nxt))
        s_dir, t_dir = t_unit, b.vscale(nxt, sign)
    size = b.separate(gi.outputs["UV Size"])
    return b.vscale(s_dir, size[0]), b.vscale(t_dir, size[1]), n_obj, geo


def to_texture(b, v_obj, S, T, N):
    """(Vs, Vt, Vz) = [S T N]^-1 v, by Cramer's rule. Returns three sockets."""
    det = b.dot(S, b.cross(T, N))
    vs = b.div(b.dot(v_obj, b.cross(T, N)), det)
    vt = b.div(b.dot(v_obj, b.cross(N, S)), det)
    vz = b.div(b.dot(v_obj, b.cross(S, T)), det)
    return vs, vt, vz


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
    cols: tuple     # the object matrix's columns (for the normal transforms)


def view_ray(b, gi, normal):
    """The texture-space eye ray every marching group starts from (``normal``: the spec's NormalSource)."""
    # The material links a UV Map node here (shader group inputs cannot fall
    # back to a UV map by themselves); z is dropped so uv(z) stays 2D.
    t0 = b.vmath("MULTIPLY", gi.outputs["UV"], (1.0, 1.0, 0.0))
    cols = common.object_columns(b)
    S, T, N, geo = _frame(b, gi, normal.tangent_source, normal.uv_map, cols)
    e_obj = b.normalize(transform(b, geo.outputs["Incoming"], "VECTOR", "WORLD", "OBJECT"))
    vs, vt, vz = to_texture(b, e_obj, S, T, N)
    vz_safe = b.math("MAXIMUM", vz, MIN_VZ)
    return ViewRay(t0, S, T, N, geo, e_obj, vs, vt, vz, b.div(vs, vz_safe), b.div(vt, vz_safe), cols)


def ray_vector(b, ray):
    """(V.xy / V.z, 0): the UV shift per unit of z."""
    return b.combine(ray.rs, ray.rt, 0.0)


def z_range(b, H, m):
    """(z_top, z_bottom) = ((1 - m) H, -m H)."""
    return b.mul(b.sub(1.0, m), H), b.mul(b.mul(m, -1.0), H)


# ---------------------------------------------------------------------------
# after the hit: mask, normal, shadow
# ---------------------------------------------------------------------------
def clamp_mask(b, uv, wrap):
    """1 inside [0, 1]^2 with wrap CLAMP (rays leaving the texture see nothing); 1 with REPEAT."""
    if wrap != "CLAMP":
        return 1.0
    sx, sy, _ = b.separate(uv)
    return b.mul(b.mul(b.math("GREATER_THAN", sx, -1e-7), b.math("LESS_THAN", sx, 1.0 + 1e-7)),
                 b.mul(b.math("GREATER_THAN", sy, -1e-7), b.math("LESS_THAN", sy, 1.0 + 1e-7)))


def _height_normal(b, hgroup, uv, S, T, N, H, width, height):
    """Object-space normal of the relief at uv from central differences.

    The surface P = s S + t T + (h - m) H N has tangents S + H h_s N and
    T + H h_t N; their cross product, turned toward N, is the normal the
    Displace modifier's geometry has.
    """
    es, et = 1.0 / width, 1.0 / height

    def h_at(ds, dt):
        n = group_node(b, hgroup)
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


def shading_normal(b, ray, hgroup, uv_hit, H, height_image, normal, wrap):
    """World-space shading normal at the hit: the height's own (``normal.source`` HEIGHT: central
    differences one texel apart, the Displace modifier's normal) or the normal / hybrid map's."""
    if normal.source == "HEIGHT":
        w, h = height_image.size
        n_obj = _height_normal(b, hgroup, uv_hit, ray.S, ray.T, ray.N, H, max(w, 1), max(h, 1))
    else:
        n_obj = _map_normal(b, normal.image, uv_hit, ray.S, ray.T, ray.N, normal.source, wrap)
    return common.object_to_world_normal(b, n_obj, ray.cols)


def count_nodes(group):
    """Nodes in ``group`` including nested groups (each instance counted)."""
    total = 0
    for node in group.nodes:
        total += 1
        if node.bl_idname == "ShaderNodeGroup" and node.node_tree is not None:
            total += count_nodes(node.node_tree)
    return total
