# SPDX-License-Identifier: GPL-3.0-or-later
"""Shader node group for EXACT: the first hit with the triangulated height field.

The numpy authority is :func:`addon.core.exact.intersect` with ``levels=0``
(the plain DDA) and ``max_cells = Steps``: the eye ray visits the grid's cells
in ray order (Amanatides and Woo 1987) and intersects each cell's two
triangles exactly (``exact._cell_hit``), split as Blender splits the displaced
quads: on the UV diagonal, or on the other one where the quad folds
(``exact.Grid.flips``; the fold ``A2, B2`` comes from the height scale and the
frame's lengths, :func:`_fold`, so it follows the live inputs).
The surface and the grid are those of ``core/exact.py`` (its module
docstring): vertices with heights ``g``, grid coordinates
``x = s cx - ox``, ``y = (1 - t) cy - oy``; the ray at descent ``tau``
(object units below z_top) is at ``x_top + tau dx``, ``y_top + tau dy``.

Cells are read from a gather image (:func:`addon.core.exact.gather_cells`,
baked by :func:`addon.io.distance_maps.ensure_exact_cells`): one Closest read
per cell gives its four vertex heights, unfiltered in both engines.

Loop: one cell per iteration, ``Steps`` iterations (a repeat zone whose count
is the unlinked group input on 5.0+, Cycles runs all of them; a step after the
hit changes nothing). A ray that spends its cells without a hit ends where it
left its last cell (above the surface), as the reference's ``max_cells``.
Give Steps the most cells a ray crosses: ``(|dx| + |dy|) H + 2``
(:func:`cells_needed`).

No maximum mipmap here (the OSL shader has one): a pyramid level costs a
second branch in every iteration, and the node graph computes both branches
every iteration (no branching in SVM or GLSL node code), so it would double
the body to save iterations that Cycles runs anyway (constant count).

Precision: positions are taken relative to the cell the ray starts in
(float32 keeps ~1e-5 of a cell over a thousand cells); a point on a cell
boundary is pushed ``CELL_NUDGE_F32`` cells along the ray to pick the cell it enters.

Outputs as every marching group (march.OUTPUTS). The shading normal is the
hit triangle's face normal (:func:`addon.core.exact.facet_slopes`: the
Displace plane's flat shading, the comparison's reference on the plane), or
with a normal / hybrid map the map's (march.shading_normal). Shadow: the
march toward the sun (sun disc, hard or soft, as the parallax family's) and
the Reflection output's march toward the mirrored eye start at the exact hit
and read the relief on the same triangles (:func:`ensure_grid_height_group`).

Name: ``"BumpKit EXACT v1 [height] {cells}"`` plus tags (``unrolled32``,
``attr``, ``uv=MAP``, ``clamp``, ``exact``).
"""

from ...core.constants import CELL_NUDGE_F32
from ...core.exact import walk_cells
from . import common, march, shadow
from .common import TreeBuilder

VERSION = 1
# 8: the Reflection output is the glossy lobe's sky share (Roughness input, sunlight.reflection_share).
REVISION = 8
#: Most cells a ray may visit (the Steps input's maximum).
MAX_CELLS = 1024

CELL_STATE = ("Tau", "Done")
SEARCH_CONSTS = ("XL", "YL", "OX", "OY", "DX", "DY", "A2", "B2", "Ztop", "H", "m", "DT")
CELL_CONSTS = ("XL", "YL", "OX", "OY", "DX", "DY", "IX", "IY", "BX", "BY", "PX", "PY", "SX", "SY",
               "ISD", "NSD", "ISM", "NSM", "A2", "B2", "ZM", "NH", "Ztop", "H", "m")


def cells_needed(dx, dy, height_scale):
    """Cells a ray of grid slopes (dx, dy) per unit descent crosses over the depth H (plus its ends)."""
    return int((abs(dx) + abs(dy)) * float(height_scale)) + 2


def _read_cell(b, image, layout, ci, cj):
    """(g00, g10, g01, g11) of cell (ci, cj) (grid indices, floats) from the gather image."""
    cols, rows = layout["gather_size"]
    if layout["wrap"] == "repeat":
        a = b.math("FLOORED_MODULO", ci, float(cols))
        c = b.math("FLOORED_MODULO", cj, float(rows))
    else:
        a = b.add(_clamp(b, ci, -1.0, float(cols - 2)), 1.0)
        c = b.add(_clamp(b, cj, -1.0, float(rows - 2)), 1.0)
    u = b.div(b.add(a, 0.5), float(cols))
    v = b.sub(1.0, b.div(b.add(c, 0.5), float(rows)))  # file row c is Blender row rows - 1 - c
    tex = b.node("ShaderNodeTexImage", interpolation="Closest", extension="EXTEND")
    tex.image = image
    b.link(b.combine(u, v, 0.0), tex.inputs["Vector"])
    g00, g10, g01 = b.separate(tex.outputs["Color"])
    return g00, g10, g01, tex.outputs["Alpha"]


def _select(b, f, a, c):
    """c where f = 1, a where f = 0 (f exactly 0 or 1): march.lerp, one Mix node, exact at both ends."""
    return march.lerp(b, f, a, c)


def _clamp(b, x, lo, hi):
    """min(max(x, lo), hi) as one Clamp node."""
    n = b.node("ShaderNodeClamp", clamp_type="MINMAX")
    for name, v in (("Value", x), ("Min", lo), ("Max", hi)):
        b.set_input(n.inputs[name], v)
    return n.outputs["Result"]


def _flip(b, diffs, a2, b2):
    """1 where the cell folds and Blender splits it on the other diagonal (core.exact.Grid.flips)."""
    px0, px1, qy0, qy1 = diffs
    dot = b.madd(b.mul(qy0, qy1), b2, b.madd(b.mul(px0, px1), a2, 1.0))
    return b.math("LESS_THAN", dot, 0.0)


def _cell_planes(b, g, a2, b2):
    """``(flip, first, second)``: the cell's split and its triangles as ``(alpha, P, Q)`` with
    ``g = alpha + fx P + fy Q`` (core.exact.cell_planes)."""
    g00, g10, g01, g11 = g
    diffs = px0, px1, qy0, qy1 = b.sub(g10, g00), b.sub(g11, g01), b.sub(g01, g00), b.sub(g11, g10)
    flip = _flip(b, diffs, a2, b2)
    first = (g00, _select(b, flip, px0, px1), qy0)
    second = (_select(b, flip, b.sub(b.add(g01, g10), g11), g00), _select(b, flip, px1, px0), qy1)
    return flip, first, second


def _on_first(b, fx, fy, flip):
    """1 on the cell's first triangle (core.exact.on_first), with the node groups' 1e-7 tolerance."""
    return _select(b, flip, b.math("LESS_THAN", b.add(fx, fy), 1.0 + 1e-7),
                   b.math("LESS_THAN", b.sub(fx, fy), 1e-7))


def _cell_hit(b, o, g, fx0, fy0, lo, hi):
    """The exact crossing of core.exact._cell_hit in nodes: (hit 0/1, tau). The cell's diagonal is
    ``fx + fy = 1``, or ``fx = fy`` where it folds (A2, B2: the fold of core.exact.blender_split)."""
    flip, *planes = _cell_planes(b, g, o["A2"], o["B2"])
    dx, dy = o["DX"], o["DY"]
    lines = []
    for alpha, p, q in planes:
        # c = z_top + m H - (alpha + fx0 P + fy0 Q) H, k = 1 + (dx P + dy Q) H.
        c = b.madd(b.add(alpha, b.madd(fx0, p, b.mul(fy0, q))), o["NH"], o["ZM"])
        k = b.madd(b.madd(dy, q, b.mul(dx, p)), o["H"], 1.0)
        lines.append((c, k))
    # The diagonal at tau: num - tau * (dx + sigma dy) = 0, num = kappa - fx0 - sigma fy0; ISD / ISM
    # the inverse of dx + dy / dx - dy, 0 where that is 0: the diagonal then lies at lo (clamped).
    num = _select(b, flip, b.sub(1.0, b.add(fx0, fy0)), b.sub(fy0, fx0))
    nslope = _select(b, flip, o["NSD"], o["NSM"])
    t_mid = _clamp(b, b.mul(num, _select(b, flip, o["ISD"], o["ISM"])), lo, hi)

    def piece(p, q):
        mid = b.mul(b.add(p, q), 0.5)
        first = b.math("GREATER_THAN", b.madd(mid, nslope, num), -1e-7)
        return _select(b, first, lines[1][0], lines[0][0]), _select(b, first, lines[1][1], lines[0][1])

    def root(c, k, p, q):
        # Blender's Divide gives 0 for k = 0: clamped to p, as the reference's lo.
        return _clamp(b, b.div(c, k), p, q)

    c1, k1 = piece(lo, t_mid)
    c2, k2 = piece(t_mid, hi)
    hit1 = b.math("LESS_THAN", b.sub(c1, b.mul(t_mid, k1)), 1e-30)
    hit2 = b.math("LESS_THAN", b.sub(c2, b.mul(hi, k2)), 1e-30)
    tau = _select(b, hit1, root(c2, k2, t_mid, hi), root(c1, k1, lo, t_mid))
    return b.math("MAXIMUM", hit1, hit2), tau


def ensure_cell_step_group(cells_image, layout):
    """One DDA step: state Tau (descent), Done (0/1); constants CELL_CONSTS (see _build).

    Only Tau and Done are carried: Cycles computes, sweep by sweep, every node whose inputs are
    ready, so a value that the next step does not need (the hit triangle's slopes, carried as
    state) keeps each step's cell read alive and overflows the SVM stack past ~16 steps
    (measured, bpy 5.0.1); the slopes are read once after the loop instead (:func:`facet_normal`)."""
    name = common.fit_name(f"BumpKit EXACT Cell Step v{VERSION} {{{cells_image.name}}}")

    def build(g):
        march.step_sockets(g, CELL_STATE, CELL_CONSTS)
        b = TreeBuilder(g)
        gi, go = march.io_nodes(b)
        o = gi.outputs
        tau = o["Tau"]
        x = b.madd(tau, o["DX"], o["XL"])
        y = b.madd(tau, o["DY"], o["YL"])
        i = b.math("FLOOR", b.add(x, o["SX"]))
        j = b.math("FLOOR", b.add(y, o["SY"]))
        # Where the ray leaves cell (i, j): the far side along each axis (BX, BY: 1e30 for a
        # ray parallel to it, whose IX / IY is 0).
        leave_x = b.madd(b.sub(b.add(i, o["PX"]), o["XL"]), o["IX"], o["BX"])
        leave_y = b.madd(b.sub(b.add(j, o["PY"]), o["YL"]), o["IY"], o["BY"])
        leave = b.math("MINIMUM", b.math("MINIMUM", leave_x, leave_y), o["H"])
        hi = b.math("MAXIMUM", leave, tau)
        g4 = _read_cell(b, cells_image, layout, b.add(i, o["OX"]), b.add(j, o["OY"]))
        hit, th = _cell_hit(b, o, g4, b.sub(o["XL"], i), b.sub(o["YL"], j), tau, hi)
        # A rounding that keeps the ray in the cell it leaves must not stall it.
        onward = b.math("MAXIMUM", leave, b.madd(o["H"], 1e-7, tau))
        nxt = _select(b, o["Done"], _select(b, hit, onward, th), tau)
        done = b.math("MAXIMUM", b.math("MAXIMUM", o["Done"], hit), b.math("GREATER_THAN", leave, b.sub(o["H"], 1e-30)))
        b.link(b.math("MINIMUM", nxt, o["H"]), go.inputs["Tau"])
        b.link(done, go.inputs["Done"])

    return common.get_or_create(name, REVISION, build)


def ensure_search_step_group(cells_image, layout):
    """One search step (core.exact.search_start): state Tau (the last sample above the surface),
    Done (a sample on or below it was met); constants SEARCH_CONSTS. The next sample is at
    ``min(Tau + DT, H)``; it is above where ``Ztop - tau > (g - m) H`` on the triangles, read from
    one cell as the cell step reads it (grid coordinates relative to the start cell ``OX, OY``)."""
    name = common.fit_name(f"BumpKit EXACT Search Step v{VERSION} {{{cells_image.name}}}")

    def build(g):
        march.step_sockets(g, CELL_STATE, SEARCH_CONSTS)
        b = TreeBuilder(g)
        gi, go = march.io_nodes(b)
        o = gi.outputs
        t = b.math("MINIMUM", b.add(o["Tau"], o["DT"]), o["H"])
        x, y = b.madd(t, o["DX"], o["XL"]), b.madd(t, o["DY"], o["YL"])
        i, j = b.math("FLOOR", x), b.math("FLOOR", y)
        fx, fy = b.sub(x, i), b.sub(y, j)
        height = _cell_height(b, _read_cell(b, cells_image, layout, b.add(i, o["OX"]), b.add(j, o["OY"])), fx, fy,
                              (o["A2"], o["B2"]))
        above = b.math("GREATER_THAN", b.sub(o["Ztop"], t), b.mul(b.sub(height, o["m"]), o["H"]))
        done = b.math("MAXIMUM", o["Done"], march.not_(b, above))
        b.link(_select(b, done, t, o["Tau"]), go.inputs["Tau"])
        b.link(done, go.inputs["Done"])

    return common.get_or_create(name, REVISION, build)


def search(b, cells_image, layout, consts, count_socket, loop, unrolled):
    """The search before the walk: ``count_socket`` even steps of the descent
    (:func:`ensure_search_step_group`); returns the descent the walk starts at."""
    step = ensure_search_step_group(cells_image, layout)
    keys = {k: consts[k] for k in SEARCH_CONSTS if k != "DT"}
    keys["DT"] = b.div(consts["H"], b.math("MAXIMUM", count_socket, 1.0))
    init = {"Tau": 0.0, "Done": b.math("LESS_THAN", consts["H"], 1e-30)}
    state = march.run_loop(b, step, CELL_STATE, init, keys, count_socket, loop, unrolled, guard=count_socket)
    return state["Tau"]


def group_name(spec, cells_image, loop):
    tags = [f"unrolled{spec.march.steps}"] if loop == "UNROLLED" else []
    if spec.march.search_steps:
        tags.append("search" + (f"{spec.march.search_steps}" if loop == "UNROLLED" else ""))
    tags += march.frame_tags(spec.normal, spec.wrap, exact=spec.march.sampling == "EXACT")
    tags += march.shading_tags(spec.normal, spec.shadow, loop, march.reflects(spec))
    return march.tagged_name(f"BumpKit EXACT v{VERSION}", tags,
                             f"{march.image_tag(spec.height_image)} {{{cells_image.name}}}")


def ensure_exact_group(spec, cells_image, layout):
    """Get or build the EXACT group of ``spec`` on ``cells_image, layout``
    (:func:`addon.io.distance_maps.ensure_exact_cells`; its wrap is the group's).

    Inputs UV, Height Scale, Midlevel, Steps (most cells a ray visits; keep
    unlinked for Cycles), UV Size; outputs UV, Depth, Normal, Mask, Shadow (1), Facet (1 on the
    hit cell's first triangle, for the per-triangle reads, :func:`ensure_facet_read_group`).
    Raises ValueError for options it cannot build.
    """
    loop = march.resolve_loop(spec.march.loop)
    spec = spec.with_(wrap="CLAMP" if layout["wrap"] == "clamp" else "REPEAT")
    march.check_choices(spec, loop)
    if not 1 <= int(spec.march.steps) <= MAX_CELLS:
        raise ValueError(f"EXACT steps (cells per ray) must be between 1 and {MAX_CELLS}, got {spec.march.steps}")
    g = common.get_or_create(group_name(spec, cells_image, loop), REVISION,
                             lambda g: _build(g, spec, cells_image, layout, loop))
    g["bumpkit_technique"] = "EXACT"
    g["bumpkit_loop"] = loop
    return g


def hit_triangle(b, cells_image, layout, consts, tau):
    """``(first, gx, gy)`` of the triangle hit at descent ``tau``: 1 on its cell's first triangle
    (core.exact.on_first; the facet images' red) and its slopes in grid units. One cell read at the
    hit, pushed CELL_NUDGE_F32 back along the ray into the cell it was found in."""
    o = consts
    x = b.sub(b.madd(tau, o["DX"], o["XL"]), o["SX"])
    y = b.sub(b.madd(tau, o["DY"], o["YL"]), o["SY"])
    i, j = b.math("FLOOR", x), b.math("FLOOR", y)
    g = _read_cell(b, cells_image, layout, b.add(i, o["OX"]), b.add(j, o["OY"]))
    flip, (_, p1, q1), (_, p2, q2) = _cell_planes(b, g, o["A2"], o["B2"])
    first = _on_first(b, b.sub(x, i), b.sub(y, j), flip)
    return first, _select(b, first, p2, p1), _select(b, first, q2, q1)


def facet_normal(b, layout, slopes, ray, H):
    """World-space face normal of the hit triangle of grid slopes ``(gx, gy)``:
    (S + H g_s N) x (T + H g_t N) turned toward N, g_s = cx gx, g_t = -cy gy
    (core.exact.facet_slopes); the Displace plane's flat shading."""
    (cx, cy) = layout["per_uv"]
    gx, gy = slopes
    du = b.vadd(ray.S, b.vscale(ray.N, b.mul(H, b.mul(gx, cx))))
    dv = b.vadd(ray.T, b.vscale(ray.N, b.mul(H, b.mul(gy, -cy))))
    n = b.cross(du, dv)
    n = b.normalize(b.vscale(n, b.math("SIGN", b.dot(n, ray.N))))
    return common.object_to_world_normal(b, n, ray.cols)


def _fold(b, layout, ray, H):
    """``(a2, b2)`` of the grid for the frame ``ray`` and height scale ``H``: ``a = H cx / |S|``,
    ``b = H cy / |T|`` (core.exact.blender_split), live with the inputs."""
    (cx, cy) = layout["per_uv"]
    a = b.div(b.mul(H, cx), b.vmath("LENGTH", ray.S))
    c = b.div(b.mul(H, cy), b.vmath("LENGTH", ray.T))
    return b.mul(a, a), b.mul(c, c)


def _safe_inverse(b, d):
    """(1 / d, 0 where d = 0), and 1e30 where d = 0 (else 0)."""
    zero = b.math("COMPARE", d, 0.0, 0.0)
    return b.div(b.sub(1.0, zero), b.add(d, zero)), b.mul(zero, 1e30)


def ray_consts(b, ray, r, H, m, layout):
    """The cell steps' constants for the eye ray (CELL_CONSTS) and z_top; the cells split as
    Blender splits the displaced quads (A2, B2 from the frame's lengths, :func:`_fold`)."""
    cx, cy = layout["per_uv"]
    z_top, _ = march.z_range(b, H, m)
    x_top, y_top = _grid_xy(b, layout, march.uv_at(b, ray.t0, r, z_top))
    dx, dy = b.mul(ray.rs, -cx), b.mul(ray.rt, cy)
    bx0, by0 = b.math("FLOOR", x_top), b.math("FLOOR", y_top)
    ix, big_x = _safe_inverse(b, dx)
    iy, big_y = _safe_inverse(b, dy)
    sd, sm = b.add(dx, dy), b.sub(dx, dy)
    isd, _ = _safe_inverse(b, sd)
    ism, _ = _safe_inverse(b, sm)
    a2, b2 = _fold(b, layout, ray, H)
    consts = {"XL": b.sub(x_top, bx0), "YL": b.sub(y_top, by0), "OX": bx0, "OY": by0, "DX": dx, "DY": dy,
              "IX": ix, "IY": iy, "BX": big_x, "BY": big_y,
              "PX": b.math("GREATER_THAN", dx, 0.0), "PY": b.math("GREATER_THAN", dy, 0.0),
              "SX": b.mul(b.math("SIGN", dx), CELL_NUDGE_F32), "SY": b.mul(b.math("SIGN", dy), CELL_NUDGE_F32),
              "ISD": isd, "NSD": b.mul(sd, -1.0), "ISM": ism, "NSM": b.mul(sm, -1.0), "A2": a2, "B2": b2,
              "ZM": b.madd(m, H, z_top), "NH": b.mul(H, -1.0), "Ztop": z_top, "H": H, "m": m}
    return consts, z_top


def traverse(b, cells_image, layout, consts, tau_start, count_socket, loop, unrolled):
    """Run the cell steps from descent ``tau_start``; returns the final state {Tau, Done, GX, GY}."""
    step = ensure_cell_step_group(cells_image, layout)
    init = {"Tau": tau_start, "Done": b.math("LESS_THAN", consts["H"], 1e-30)}
    return march.run_loop(b, step, CELL_STATE, init, consts, count_socket, loop, unrolled, guard=count_socket)


def _grid_xy(b, layout, uv):
    """Grid coordinates ``x = s cx - ox``, ``y = (1 - t) cy - oy`` of ``uv`` (core.exact.Grid.to_grid)."""
    (cx, cy), (ox, oy) = layout["per_uv"], layout["offset"]
    s, t, _ = b.separate(uv)
    return b.sub(b.mul(s, cx), ox), b.sub(b.mul(b.sub(1.0, t), cy), oy)


def _cell_at(b, layout, uv):
    """``(i, j, fx, fy)``: the cell holding ``uv`` (grid indices) and the offsets in it."""
    x, y = _grid_xy(b, layout, uv)
    i, j = b.math("FLOOR", x), b.math("FLOOR", y)
    return i, j, b.sub(x, i), b.sub(y, j)


def _cell_height(b, g4, fx, fy, fold):
    """g at offsets ``(fx, fy)`` in the cell whose four vertex heights ``g4`` were read, on the
    triangle that holds them (cells split as ``fold = (a2, b2)`` says)."""
    flip, (a1, p1, q1), (a2, p2, q2) = _cell_planes(b, g4, *fold)
    first = _on_first(b, fx, fy, flip)
    g1 = b.madd(fy, q1, b.madd(fx, p1, a1))
    g2 = b.madd(fy, q2, b.madd(fx, p2, a2))
    return _select(b, first, g2, g1)


def grid_height(b, cells_image, layout, uv, fold):
    """g(uv) on the triangulated grid (core.exact.Grid.height) from one cell read; ``fold`` the
    grid's ``(a2, b2)`` (:func:`_fold`)."""
    i, j, fx, fy = _cell_at(b, layout, uv)
    return _cell_height(b, _read_cell(b, cells_image, layout, i, j), fx, fy, fold)


def grid_z(b, cells_image, layout, uv, H, m, fold):
    """(g(uv) - m) H on the triangulated grid."""
    return b.mul(b.sub(grid_height(b, cells_image, layout, uv, fold), m), H)


def facet_read(b, image, layout, uv, first):
    """The value of the hit triangle (``first``: 1 on its cell's first triangle, :func:`hit_triangle`)
    from a per-cell image in the cells' gather layout (core/facets.py: red the first triangle's,
    green the second's): one Closest read of the cell holding ``uv``."""
    i, j, _, _ = _cell_at(b, layout, uv)
    first_value, second_value, _, _ = _read_cell(b, image, layout, i, j)
    return _select(b, first, second_value, first_value)


def facet_color_read(b, first_image, second_image, layout, uv, first):
    """The colour of the hit triangle: the first triangles' image or the second's, each per cell in
    the cells' gather layout (one Closest read of each)."""
    i, j, _, _ = _cell_at(b, layout, uv)
    colours = [b.combine(*_read_cell(b, img, layout, i, j)[:3]) for img in (first_image, second_image)]
    return b.mix_vector(first, colours[1], colours[0])


def ensure_facet_read_group(images, layout):
    """Group (inputs UV and Facet, the EXACT group's outputs; output Value, or Color for two images):
    the value per hit triangle of one image (:func:`facet_read`; EXACT's occlusion,
    blender/lighting.facet_occlusion_image) or the colour of two (:func:`facet_color_read`; its
    bounced light)."""
    images = tuple(images)
    name = common.fit_name(f"BumpKit EXACT Facet Read v{VERSION} {{{', '.join(img.name for img in images)}}}")

    def build(g):
        common.add_socket(g, "UV", "INPUT", "VECTOR")
        common.add_socket(g, "Facet", "INPUT", "FLOAT", 1.0)
        b = TreeBuilder(g)
        gi, go = march.io_nodes(b)
        uv, first = gi.outputs["UV"], gi.outputs["Facet"]
        if len(images) == 1:
            common.add_socket(g, "Value", "OUTPUT", "FLOAT")
            b.link(facet_read(b, images[0], layout, uv, first), go.inputs["Value"])
        else:
            common.add_socket(g, "Color", "OUTPUT", "COLOR")
            b.link(facet_color_read(b, images[0], images[1], layout, uv, first), go.inputs["Color"])

    return common.get_or_create(name, REVISION, build)


def ensure_grid_height_group(cells_image, layout):
    """Height sampler group on the triangles (inputs UV and Fold, the cells' ``(a2, b2, 0)``, the
    constants A2, B2 of :func:`ray_consts`; output Height, as march.ensure_height_group): the
    surface EXACT's hits lie on, cells split as Blender splits them, for the marches toward the
    sun and the glossy lobe that start there (a bilinear read differs from the triangles by up to a
    quarter of a texel's rise, and a start under the surface shadows the point itself: thin walls
    lost their lit sides). Marked ``bumpkit_fold`` for
    march.surface_z's callers."""
    name = common.fit_name(f"BumpKit EXACT Grid Height v{VERSION} {{{cells_image.name}}}")

    def build(g):
        common.add_socket(g, "UV", "INPUT", "VECTOR")
        common.add_socket(g, "Fold", "INPUT", "VECTOR", (0.0, 0.0, 0.0))
        common.add_socket(g, "Height", "OUTPUT", "FLOAT")
        b = TreeBuilder(g)
        gi, go = march.io_nodes(b)
        fold = b.separate(gi.outputs["Fold"])[:2]
        b.link(grid_height(b, cells_image, layout, gi.outputs["UV"], fold), go.inputs["Height"])

    g = common.get_or_create(name, REVISION, build)
    g["bumpkit_fold"] = True
    return g


HORIZON_STATE = ("I", "Best", "Dist")
HORIZON_CONSTS = ("XL", "YL", "OX", "OY", "GX", "GY", "IX", "IY", "BX", "BY", "PX", "PY", "NX", "NY", "NG",
                  "ISD", "ISM", "A2", "B2", "D", "R", "W", "N", "Z0", "H", "m", "TanTop")


def ensure_horizon_step_group(cells_image, layout):
    """One step of the horizon toward the sun over the triangles, cell by cell
    (core.sunlight.grid_horizon): the tangent at the cell's diagonal ahead of the step's start and
    just before the cell's exit (at most the reach R); then on to the exit where W (the steps
    suffice for every cell up to the reach), else to ``max(exit, Dist + D)``. State I, Best, Dist
    (horizontal object units from the hit); positions are ``(XL, YL) + Dist (GX, GY)`` in grid
    units relative to the hit's cell ``(OX, OY)``. Steps past N or the reach, or once Best
    reaches TanTop, change nothing."""
    name = common.fit_name(f"BumpKit EXACT Horizon Step v{VERSION} {{{cells_image.name}}}")

    def build(g):
        march.step_sockets(g, HORIZON_STATE, HORIZON_CONSTS)
        b = TreeBuilder(g)
        gi, go = march.io_nodes(b)
        o = gi.outputs
        j = b.add(o["I"], 1.0)
        dist = o["Dist"]
        left = b.sub(o["R"], dist)
        go_on = b.mul(b.mul(b.math("LESS_THAN", o["Best"], o["TanTop"]), b.math("LESS_THAN", j, b.add(o["N"], 0.5))),
                      b.math("GREATER_THAN", left, 0.0))
        x, y = b.madd(dist, o["GX"], o["XL"]), b.madd(dist, o["GY"], o["YL"])
        i, jj = b.math("FLOOR", b.add(x, o["NX"])), b.math("FLOOR", b.add(y, o["NY"]))
        fx, fy = b.sub(x, i), b.sub(y, jj)
        g4 = _read_cell(b, cells_image, layout, b.add(i, o["OX"]), b.add(jj, o["OY"]))
        flip, (a1, p1, q1), (a2, p2, q2) = _cell_planes(b, g4, o["A2"], o["B2"])

        def rise(px, py, first=None):
            g1 = b.madd(py, q1, b.madd(px, p1, a1))
            if first is not None:
                g1 = _select(b, first, b.madd(py, q2, b.madd(px, p2, a2)), g1)
            return b.sub(b.mul(b.sub(g1, o["m"]), o["H"]), o["Z0"])

        def tangent(r, at):
            return b.div(r, b.math("MAXIMUM", at, 1e-12))

        def exit_time(f, pos, inv, big):
            return b.madd(_select(b, pos, b.mul(f, -1.0), b.sub(1.0, f)), inv, big)

        t_exit = _clamp(b, b.math("MINIMUM", exit_time(fx, o["PX"], o["IX"], o["BX"]),
                                  exit_time(fy, o["PY"], o["IY"], o["BY"])), 0.0, left)
        # The diagonal ahead (fx + fy = 1, or fx = fy where the cell folds): on it both planes agree.
        s_mid = b.mul(_select(b, flip, b.sub(b.sub(1.0, fx), fy), b.sub(fy, fx)),
                      _select(b, flip, o["ISD"], o["ISM"]))
        on = b.mul(b.math("GREATER_THAN", s_mid, 0.0), b.math("LESS_THAN", s_mid, t_exit))
        mid = _select(b, on, -1e6, tangent(rise(b.madd(s_mid, o["GX"], fx), b.madd(s_mid, o["GY"], fy)),
                                           b.add(dist, s_mid)))
        s_end = b.math("MAXIMUM", b.sub(t_exit, o["NG"]), 0.0)
        ex, ey = b.madd(s_end, o["GX"], fx), b.madd(s_end, o["GY"], fy)
        end = tangent(rise(ex, ey, _on_first(b, ex, ey, flip)), b.add(dist, s_end))
        best = b.math("MAXIMUM", o["Best"], b.math("MAXIMUM", mid, end))
        b.link(j, go.inputs["I"])
        b.link(_select(b, go_on, o["Best"], best), go.inputs["Best"])
        move = _select(b, o["W"], b.math("MAXIMUM", t_exit, o["D"]), t_exit)
        b.link(_select(b, go_on, dist, b.add(dist, move)), go.inputs["Dist"])

    return common.get_or_create(name, REVISION, build)


def horizon_walk(cells_image, layout, loop, unrolled):
    """The ``walk`` of shadow.disc_shadow_march for EXACT: the horizon toward the sun over the
    triangles cell by cell (:func:`ensure_horizon_step_group`), ``unrolled`` steps at most."""
    cx, cy = layout["per_uv"]

    def walk(b, c, fold, count_socket):
        x0, y0 = _grid_xy(b, layout, c["UV0"])
        bx, by = b.math("FLOOR", x0), b.math("FLOOR", y0)
        ds, dt, _ = b.separate(c["Dir"])
        gx, gy = b.mul(ds, cx), b.mul(dt, -cy)
        ix, big_x = _safe_inverse(b, gx)
        iy, big_y = _safe_inverse(b, gy)
        ng = b.div(CELL_NUDGE_F32, b.math("MAXIMUM", b.math("MAXIMUM", b.math("ABSOLUTE", gx),
                                                                  b.math("ABSOLUTE", gy)), 1e-12))
        a2, b2, _ = b.separate(fold)
        reach = b.mul(c["N"], c["D"])
        consts = {"XL": b.sub(x0, bx), "YL": b.sub(y0, by), "OX": bx, "OY": by, "GX": gx, "GY": gy,
                  "IX": ix, "IY": iy, "BX": big_x, "BY": big_y, "PX": b.math("GREATER_THAN", gx, 0.0),
                  "PY": b.math("GREATER_THAN", gy, 0.0), "NX": b.mul(ng, gx), "NY": b.mul(ng, gy), "NG": ng,
                  "ISD": _safe_inverse(b, b.add(gx, gy))[0], "ISM": _safe_inverse(b, b.sub(gx, gy))[0],
                  "A2": a2, "B2": b2, "R": reach}
        # Cell by cell where the steps suffice for every cell up to the reach (core.sunlight.grid_horizon).
        cells = b.add(b.add(b.math("ABSOLUTE", b.math("FLOOR", b.madd(reach, gx, consts["XL"]))),
                            b.math("ABSOLUTE", b.math("FLOOR", b.madd(reach, gy, consts["YL"])))), 2.0)
        consts["W"] = b.math("LESS_THAN", cells, b.add(c["N"], 0.5))
        consts.update((k, c[k]) for k in ("D", "N", "Z0", "H", "m", "TanTop"))
        step = ensure_horizon_step_group(cells_image, layout)
        state = march.run_loop(b, step, HORIZON_STATE, {"I": 0.0, "Best": -1e6, "Dist": 0.0}, consts, count_socket,
                               loop, unrolled)
        return state["Best"]

    return walk


def finish(b, cells_image, layout, ray, r, H, m, z_stop, back, count_socket, loop, unrolled):
    """The exact finish after another march (core.exact.finish): restart at ``z_stop + back``
    (``+ 4 back``, then z_top, where that point is inside the relief) and traverse the cells.
    Returns the hit z."""
    consts, z_top = ray_consts(b, ray, r, H, m, layout)
    z0 = b.math("MINIMUM", b.add(z_stop, back), z_top)
    for wider in (b.mul(back, 4.0), None):
        uv0 = march.uv_at(b, ray.t0, r, z0)
        inside = march.not_(b, b.math("GREATER_THAN", z0, grid_z(b, cells_image, layout, uv0, H, m,
                                                                 (consts["A2"], consts["B2"]))))
        wide = z_top if wider is None else b.math("MINIMUM", b.add(z_stop, wider), z_top)
        z0 = _select(b, inside, z0, wide)
    state = traverse(b, cells_image, layout, consts, b.sub(z_top, z0), count_socket, loop, unrolled)
    return b.sub(z_top, state["Tau"])


def _build(g, spec, cells_image, layout, loop):
    steps = int(spec.march.steps)
    march.add_inputs(g, steps=(steps, MAX_CELLS, "Most cells a ray visits; keep unlinked for Cycles"),
                     shadow=spec.shadow if spec.shadow.on else None)
    b, gi, go, H, m, ray, r = march.begin(g, spec)
    o = gi.outputs
    consts, z_top = ray_consts(b, ray, r, H, m, layout)
    b.next_column()
    searched = int(spec.march.search_steps)
    if searched:
        common.add_socket(g, "Search Steps", "INPUT", "INT", searched, 1, MAX_CELLS,
                          description="Even steps of the descent searched before the walk; keep unlinked for Cycles")
        walk = walk_cells(steps, searched)
        common.add_socket(g, "Walk Cells", "INPUT", "INT", walk, 1, MAX_CELLS,
                          description="Most cells walked after the search: Steps / Search Steps rounded up, plus 3 "
                                      "(core.exact.walk_cells); keep unlinked for Cycles")
        start = search(b, cells_image, layout, consts, o["Search Steps"], loop, searched)
        b.next_column()
        state = traverse(b, cells_image, layout, consts, start, o["Walk Cells"], loop, walk)
    else:
        state = traverse(b, cells_image, layout, consts, 0.0, o["Steps"], loop, steps)
    z_hit = b.sub(z_top, state["Tau"])
    uv_hit = march.uv_at(b, ray.t0, r, z_hit)
    b.next_column()
    sampling = spec.march.sampling == "EXACT"
    first, *slopes = hit_triangle(b, cells_image, layout, consts, state["Tau"])
    if spec.normal.source == "HEIGHT":
        normal = facet_normal(b, layout, slopes, ray, H)
    else:
        hgroup = march.ensure_height_group(spec.height_image, spec.wrap, sampling)
        normal = march.shading_normal(b, ray, hgroup, uv_hit, H, spec.height_image, spec.normal, spec.wrap)
    lit = 1.0
    # The marches toward the sun and the glossy lobe start at the exact hit and read the relief on
    # the same triangles (core/sunlight.sun_shadow with the grid).
    relief = ensure_grid_height_group(cells_image, layout) if spec.shadow.on or march.reflects(spec) else None
    fold = b.combine(consts["A2"], consts["B2"], 0.0) if relief is not None else None
    if spec.shadow.on:
        lit = shadow.shadow_march(b, gi, ray, relief, uv_hit, z_top, spec.height_image, spec.wrap, spec.shadow, loop,
                                  sampling, fold=fold, walk=horizon_walk(cells_image, layout, loop, spec.shadow.steps))
    march.set_outputs(b, go, uv_hit, b.mul(z_hit, -1.0), normal, march.clamp_mask(b, uv_hit, spec.wrap), lit)
    common.add_socket(g, "Facet", "OUTPUT", "FLOAT")
    b.link(first, go.inputs["Facet"])
    shadow.add_reflection(g, b, gi, go, ray, relief, uv_hit, z_top, spec, spec.height_image, loop, sampling, normal,
                          fold)
