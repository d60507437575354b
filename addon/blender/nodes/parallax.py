# SPDX-License-Identifier: GPL-3.0-or-later
"""Shader node groups for PARALLAX, PARALLAX_LIMITED, RELIEF and POM.

One group per technique, loop variant, option set and height image (shader
groups have no image sockets, so the Image Texture nodes inside reference the
height image). Names carry the version and the image, e.g.
``"BumpKit POM v1 [height.png]"``; non-default options add a tag before the
image, e.g. ``"BumpKit RELIEF v1 unrolled16+6 attr clamp [height.png]"``.

Built on the marching skeleton of ``march.py`` (frame, eye ray, loops, mask,
normal, shadow, outputs; its docstring has the geometry); this module holds
the linear-search and bisection steps and how the family uses them.
Options come from the material spec (``addon/spec.py``): the technique, the
height image, ``wrap``, ``march`` (steps, min_steps, refine_steps, sampling,
loop), ``shadow`` (mode, steps) and ``normal`` (source image, tangent source,
UV map).

Interface (inputs):
    UV (VECTOR)           texture coordinates of the shading point; link a
                          UV Map node (materials.py does)
    Height Scale (FLOAT)  H, object units
    Midlevel (FLOAT)      m, default 1 (everything carved inward)
    Steps (INT)           linear steps (RELIEF), the maximum (POM). Leave it
                          unlinked: Cycles needs a constant repeat count
                          (measured with bpy 5.0.1, see march.py).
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

from ... import techniques
from ...spec import SHADOW_MODES
from . import common, march, shadow
from .common import TreeBuilder
from .march import count_nodes, ensure_height_group, lerp, not_, surface_z, uv_at  # noqa: F401 - re-exported

VERSION = 1
# 2: steps advance as state (Cycles SVM stack), exact sampling option.
# 3: the shadow march starts on the surface at the hit UV.
# 4: normals through the hand-built inverse transpose (Eevee under non-uniform scale).
# 6: the Reflection output is the glossy lobe's sky share (Roughness input, sunlight.reflection_share).
# 7: POM's interpolation stays between its two samples (heights outside [0, 1]).
REVISION = 7
TECHNIQUES = techniques.ids(family=techniques.PARALLAX)
SHADOWS = SHADOW_MODES


def default_loop():
    return march.resolve_loop(None)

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


def ensure_linear_step_group(image, wrap="REPEAT", exact=False, channel=None):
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
    tag = ("" if wrap == "REPEAT" else " clamp") + (" exact" if exact else "") + march.channel_tag(channel)
    name = f"BumpKit Linear Step v{VERSION}{tag} {march.image_tag(image)}"
    hgroup = ensure_height_group(image, wrap, exact, channel)

    def build(g):
        march.step_sockets(g, LINEAR_STATE, ("Step", "DUV", "Bottom", "UVBottom", "H", "m"),
                           vectors=("UV", "DUV", "UVBottom"))
        b = TreeBuilder(g)
        gi, go = march.io_nodes(b)
        o = gi.outputs
        i = b.add(o["I"], 1.0)
        # The march stops once Found (go = 0): the samples after the hit are
        # ignored anyway, and advancing through Found ties each step to the
        # end of the previous one, which keeps Cycles compiling step by step.
        go_on = not_(b, o["Found"])
        left = b.sub(o["Left"], go_on)
        last = b.math("LESS_THAN", left, 0.5)
        z = lerp(b, last, b.sub(o["Z"], b.mul(o["Step"], go_on)), o["Bottom"])
        uv = b.mix_vector(last, b.vsub(o["UV"], b.vscale(o["DUV"], go_on)), o["UVBottom"])
        zs = surface_z(b, hgroup, uv, o["H"], o["m"])
        d = b.sub(z, zs)
        # z <= zs  <=>  not (zs < z)
        below = not_(b, b.math("LESS_THAN", zs, z))
        below = b.math("MAXIMUM", below, last)
        first = b.mul(not_(b, o["Found"]), below)
        above = b.mul(not_(b, o["Found"]), not_(b, below))
        b.link(i, go.inputs["I"])
        b.link(left, go.inputs["Left"])
        b.link(z, go.inputs["Z"])
        b.link(uv, go.inputs["UV"])
        b.link(b.math("MAXIMUM", o["Found"], below), go.inputs["Found"])
        b.link(lerp(b, above, o["zA"], z), go.inputs["zA"])
        b.link(lerp(b, above, o["dA"], d), go.inputs["dA"])
        b.link(lerp(b, first, o["zB"], z), go.inputs["zB"])
        b.link(lerp(b, first, o["dB"], d), go.inputs["dB"])

    return common.get_or_create(common.fit_name(name), REVISION, build)


BISECT_STATE = ("I", "zA", "zB")


def ensure_bisect_step_group(image, wrap="REPEAT", exact=False, channel=None):
    """One bisection step between zA (above) and zB (at or below).

    Constants: T0, R, N (steps to run: with I >= N the step changes nothing,
    which clamps the unrolled variant), H, m. (Every node depends on zA / zB,
    so Cycles compiles it step by step.)
    """
    tag = ("" if wrap == "REPEAT" else " clamp") + (" exact" if exact else "") + march.channel_tag(channel)
    name = f"BumpKit Bisect Step v{VERSION}{tag} {march.image_tag(image)}"
    hgroup = ensure_height_group(image, wrap, exact, channel)

    def build(g):
        march.step_sockets(g, BISECT_STATE, ("T0", "R", "N", "H", "m"), vectors=("T0", "R"))
        b = TreeBuilder(g)
        gi, go = march.io_nodes(b)
        o = gi.outputs
        active = b.math("LESS_THAN", o["I"], b.sub(o["N"], 0.5))
        c = b.mul(b.add(o["zA"], o["zB"]), 0.5)
        zs = surface_z(b, hgroup, uv_at(b, o["T0"], o["R"], c), o["H"], o["m"])
        below = b.mul(not_(b, b.math("LESS_THAN", zs, c)), active)
        above = b.mul(not_(b, below), active)
        b.link(b.add(o["I"], 1.0), go.inputs["I"])
        b.link(lerp(b, above, o["zA"], c), go.inputs["zA"])
        b.link(lerp(b, below, o["zB"], c), go.inputs["zB"])

    return common.get_or_create(common.fit_name(name), REVISION, build)


# ---------------------------------------------------------------------------
# the technique groups
# ---------------------------------------------------------------------------
def group_name(spec, loop=None):
    """``"BumpKit POM v1 [height]"`` plus tags for non-default options of ``spec``."""
    loop = loop or default_loop()
    m = spec.march
    tags = []
    if loop == "UNROLLED" and spec.row.uses("steps"):  # the searching techniques
        tags.append(f"unrolled{m.steps}" + (f"+{m.refine_steps}" if spec.row.uses("refine_steps") else ""))
    tags += march.frame_tags(spec.normal, spec.wrap, exact=(m.sampling == "EXACT"))
    tags += march.shading_tags(spec.normal, spec.shadow, loop, march.reflects(spec))
    if m.step_texels:
        tags.append("texels")
    # Fitted to 63 bytes (Blender 4.x) stably: get-or-create finds it again.
    return march.tagged_name(f"BumpKit {spec.technique} v{VERSION}", tags, march.image_tag(spec.height_image))


def ensure_parallax_group(spec):
    """Get or build the group of ``spec.technique`` (PARALLAX, PARALLAX_LIMITED, RELIEF, POM).

    From the spec: ``height_image`` (made Non-Color by the caller); ``march``
    (steps, min_steps, refine_steps: defaults of the inputs, for UNROLLED also
    the steps built, the inputs clamped to them; sampling LINEAR = one Linear
    read per sample, exact in Cycles, or EXACT = four Closest reads, exact in
    Eevee too; loop None = the version's default); ``wrap`` (CLAMP: EXTEND
    reads, Mask = 0 outside [0, 1]^2); ``normal`` (tangent source and UV map,
    "" = active; the shading normal's source image); ``shadow`` (mode, and
    steps built when UNROLLED). Raises ValueError for a bad option.
    """
    technique = spec.technique
    if technique not in TECHNIQUES:
        raise ValueError(f"unknown technique {technique!r}; expected one of {TECHNIQUES}")
    loop = march.resolve_loop(spec.march.loop)
    spec = march.with_height_source(spec)
    march.check_choices(spec, loop)
    g = common.get_or_create(group_name(spec, loop), REVISION, lambda g: _build(g, spec, loop))
    g["bumpkit_technique"] = technique
    g["bumpkit_loop"] = loop
    return g


def _texel_steps(b, o, spec, ray):
    """Steps that follow the texture (core.raymarch.texel_steps): one per Step Texels texels that the
    ray crosses over the depth H along its longer axis, between 1 (RELIEF) or Min Steps (POM) and
    Steps. In Cycles the loop still runs Steps times; the linear step masks those past the count."""
    w, h = spec.height_image.size
    H = o["Height Scale"]
    crossed = b.math("MAXIMUM", b.mul(b.math("ABSOLUTE", ray.rs), b.mul(H, float(max(w, 1)))),
                     b.mul(b.math("ABSOLUTE", ray.rt), b.mul(H, float(max(h, 1)))))
    n = b.math("CEIL", b.sub(b.div(crossed, o["Step Texels"]), 1e-6))
    low = o["Min Steps"] if spec.technique == "POM" else 1.0
    return b.math("MINIMUM", b.math("MAXIMUM", n, b.math("MAXIMUM", low, 1.0)), o["Steps"])


def _linear_search(b, o, spec, loop, ray, r, z_top, z_bottom, exact):
    """RELIEF / POM: the linear search (sample 0 outside the loop, 1..Steps inside); returns its state."""
    image, m = spec.height_image, spec.march
    H, mid = o["Height Scale"], o["Midlevel"]
    t0 = ray.t0
    if m.step_texels:
        n_steps = _texel_steps(b, o, spec, ray)
    elif spec.technique == "RELIEF":
        n_steps = o["Steps"]
    else:
        cos_t = b.math("ABSOLUTE", b.dot(ray.e_obj, ray.N))
        n = b.madd(b.sub(o["Min Steps"], o["Steps"]), cos_t, o["Steps"])
        n_steps = b.math("MAXIMUM", 1.0, b.math("FLOOR", b.add(n, 0.5)))
        # The loop runs Steps times; n above Steps cannot be reached.
        n_steps = b.math("MINIMUM", n_steps, o["Steps"])
    if loop == "UNROLLED":
        n_steps = b.math("MINIMUM", n_steps, float(m.steps))
    step = b.div(b.sub(z_top, z_bottom), n_steps)
    lstep = ensure_linear_step_group(image, spec.wrap, exact, spec.height_channel)
    consts = {"Step": step, "DUV": b.vscale(r, step), "Bottom": z_bottom, "UVBottom": uv_at(b, t0, r, z_bottom),
              "H": H, "m": mid}
    z_start = b.add(z_top, step)
    init = {"I": -1.0, "Left": b.add(n_steps, 1.0), "Z": z_start, "UV": uv_at(b, t0, r, z_start),
            "Found": 0.0, "zA": z_top, "dA": 0.0, "zB": z_bottom, "dB": 0.0}
    first = march.run_loop(b, lstep, LINEAR_STATE, init, consts, None, "UNROLLED", 1)
    return march.run_loop(b, lstep, LINEAR_STATE, first, consts, o["Steps"], loop, m.steps)


def _hit(b, o, spec, loop, ray, r, hgroup, exact):
    """(z, uv) at the hit of the family's technique."""
    H, mid = o["Height Scale"], o["Midlevel"]
    t0 = ray.t0
    if not spec.row.uses("steps"):  # one offset, no search: PARALLAX and PARALLAX_LIMITED
        z_hit = surface_z(b, hgroup, t0, H, mid)
        # Offset limiting (Welsh 2004): the shift is not divided by V.z.
        shift = r if spec.technique == "PARALLAX" else b.combine(ray.vs, ray.vt, 0.0)
        return z_hit, uv_at(b, t0, shift, z_hit)
    z_top, z_bottom = march.z_range(b, H, mid)
    state = _linear_search(b, o, spec, loop, ray, r, z_top, z_bottom, exact)
    b.next_column()
    if spec.technique == "RELIEF":
        bis = ensure_bisect_step_group(spec.height_image, spec.wrap, exact, spec.height_channel)
        # A hit at sample 0 leaves zA = zB = z_top: the interval is that point.
        bconsts = {"T0": t0, "R": r, "N": o["Refine Steps"], "H": H, "m": mid}
        binit = {"I": 0.0, "zA": state["zA"], "zB": state["zB"]}
        bs = march.run_loop(b, bis, BISECT_STATE, binit, bconsts, o["Refine Steps"], loop, spec.march.refine_steps)
        z_hit = b.mul(b.add(bs["zA"], bs["zB"]), 0.5)
    else:
        # core/raymarch.pom: f = dA / (dA - dB) where dA > dB, else 0, clamped to [0, 1] (a height
        # outside [0, 1] ends the search past the slab's bottom with dB > 0).
        denom = b.sub(state["dA"], state["dB"])
        f = b.mul(b.div(state["dA"], b.math("MAXIMUM", denom, 1e-12)), b.math("GREATER_THAN", denom, 0.0))
        f = b.math("MINIMUM", b.math("MAXIMUM", f, 0.0), 1.0)
        z_hit = lerp(b, f, state["zA"], state["zB"])
    return z_hit, uv_at(b, t0, r, z_hit)


def _build(g, spec, loop):
    t = spec.row
    m = spec.march
    march.add_inputs(g, steps=(m.steps, 1024, "Linear steps (POM: maximum); keep unlinked for Cycles")
                     if t.uses("steps") else None,
                     min_steps=m.min_steps if t.uses("min_steps") else None,
                     refine_steps=(m.refine_steps, "Bisection steps") if t.uses("refine_steps") else None,
                     shadow=spec.shadow if spec.shadow.on else None)
    if m.step_texels:
        common.add_socket(g, "Step Texels", "INPUT", "FLOAT", float(m.step_texels), 1e-3,
                          description="Texels per step: the step count follows the texture, capped by Steps")
    exact = m.sampling == "EXACT"
    image = spec.height_image
    b, gi, go, H, mid, ray, r = march.begin(g, spec)
    o = gi.outputs
    hgroup = ensure_height_group(image, spec.wrap, exact, spec.height_channel)
    z_top, _ = march.z_range(b, H, mid)
    b.next_column()
    z_hit, uv_hit = _hit(b, o, spec, loop, ray, r, hgroup, exact)
    b.next_column()
    normal = march.shading_normal(b, ray, hgroup, uv_hit, H, image, spec.normal, spec.wrap)
    lit = shadow.shadow_march(b, gi, ray, hgroup, uv_hit, z_top, image, spec.wrap, spec.shadow, loop, exact,
                             spec.height_channel)
    march.set_outputs(b, go, uv_hit, b.mul(z_hit, -1.0), normal, march.clamp_mask(b, uv_hit, spec.wrap), lit)
    shadow.add_reflection(g, b, gi, go, ray, hgroup, uv_hit, z_top, spec, image, loop, exact, normal)
