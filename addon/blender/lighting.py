# SPDX-License-Identifier: GPL-3.0-or-later
"""The sun's and the world's light on a marched surface: occlusion, weights, drivers, cavity.

A shader cannot tell which light a sample came from (Cycles evaluates one
closure for its sun, world and bounce samples; the Light Path node describes
the ray that arrived, not the light being sampled; the Ambient Occlusion node
traces the real geometry, which here is a flat polygon), so the sun's shadow
and the world's occlusion cannot be applied to "their" light separately. What
is exact for a Lambertian surface under one sun and a uniform world is one
weight on the whole closure (core/sunlight.light_weight):

    k = (S E cos_l / pi + A W + (1 - A) rho (E cos_g / pi + W)) / (E cos_l / pi + W (1 + cos_b) / 2)

S the visible fraction of the sun disc (shadow mode DISC, or the HARD / SOFT
factor), A the occlusion of the world (baked from the height by core/ao.py,
or a given map, read at the marched UV), E the sun's Strength, W the world's
radiance, cos_l from the marched shading normal, rho the base colour's
luminance (one bounce), b the shading normal's tilt from the polygon's (the
polygon's closure gets no light from under its own plane). The denominator,
what the closure receives, also carries Cycles' bump terminator term, which
fades the light on a tilted normal (core/sunlight.terminator_term: a tilt of
40 degrees loses 10 % of a uniform sky): ``E cos_l G / pi + W F(b)``, the
group built for this Blender's term (nodes/light_split.py). k multiplies the
BSDF's base colour (Cycles does not clamp it, so k may exceed 1). The specular
has its own factor on the Specular IOR Level (the group's Specular output,
core/specular.py): its sun light times the shadow and its sky light times the
lobe's visible share, through the Fresnel curve of the scaled F0 (scaling F0
by x dims a grazing lobe by only about x^p, p down to 0.26).

The relief's own light (split v2, :func:`bounce_images`): on a flat, evenly
mapped surface the (1 - A) rho term gives way to the light the relief's
faces send each other, gathered from the height (core/bounce.py) per unit
sun strength and world radiance, in colour, and added as the BSDF's emission
(albedo times it): a weight scales only what the flat polygon receives, and
a face turned from the sun receives nothing. The glossy lobe's hidden share
(the group's Reflection output, a sun-disc march toward the mirrored eye)
mirrors the relief's mean radiance B / (1 - A), times the specular's
directional albedo (Karis 2014's fit for GGX with Schlick's Fresnel), also
as emission.

Drivers (:func:`add_drivers`): with a light object the material follows the
light live: Light Direction (a sun's +Z axis; any other light from the
object's origin to it), Sun Angle (a sun's Angle) and Sun Strength (a sun's
Strength, 0 while it is hidden from renders); World Radiance follows the
scene world's Background colour times strength (luminance) when its colour
is not linked to other nodes. Without them the spec's numbers are used.
"""

import bpy

import numpy as np

from ..core import ao as core_ao
from ..core import bounce as core_bounce
from ..core import exact as core_exact
from ..core import facets as core_facets
from ..core import specular as core_specular
from ..core.errors import BumpKitError, ImageReadError
from ..core.raymarch import view_to_texture
from ..core.texture import sample_bilinear, texel_centres_uv
from ..io.distance_maps import ensure_exact_cells
from .images import BAKED_PROP, array_to_image, height_of_image, image_to_array, set_non_color
from .uv_measure import planar_frame
from .nodes import common
from .nodes import exact as exact_nodes
from .nodes.light_split import EXPONENT_SOCKETS, SLOPE_SOCKETS, ensure_split_group

#: The world's luminance from linear RGB (Rec. 709), as the comparison's metrics weigh it.
LUMA = (0.2126, 0.7152, 0.0722)
#: Default occlusion radius in units of H: a ray 7 degrees above the horizon rises H in 8 H.
RADIUS_PER_HEIGHT = 8.0
AO_DIRECTIONS = 16
#: Gathers of the relief's own light (core/bounce.py): the second adds light bounced twice.
BOUNCES = 2
#: The bounces EXACT's per-triangle light stands for: Cycles' default Diffuse bounces (4), the third
#: and fourth extrapolated from the two gathers (core/bounce.bounce_tail). Measured in the comparison
#: (EXACT, 256 px white noise and terraces, 16 samples) +0.1 to +0.2 dB; the texel bake keeps two
#: bounces: on maps over 512 px its half-size copy is already 1 to 2 % too bright on thin ridges,
#: where the tail cost 0.4 to 1.7 dB.
BOUNCE_DEPTH = 4
#: Azimuths of the bounce gather: on samples/bricks.png at 30 deg (96 px, 64 samples) 4, 8 and 16
#: score within 0.1 dB of each other; 8 keeps a margin for relief that is not axis-aligned.
BOUNCE_DIRECTIONS = 8
#: The texel bounce images' largest side: a larger map is averaged down by powers of two first
#: (core/bounce.coarse); a 512 x 512 bake takes about 5 s on two cores.
BOUNCE_MAX_SIZE = 512
#: EXACT's per-triangle bounce up to this largest side (larger maps take the texel bake). On
#: 1024 px maps it scored 1.0 to 3.4 dB above the texel bake of the half-size copy (the issue's
#: setup: scanned-like 36.5 / 36.3 / 36.2 -> 39.9 / 39.6 / 39.0, 4-texel ridges 31.8 / 32.8 / 34.0
#: -> 33.3 / 34.1 / 35.2) for a bounce bake of 51 s instead of 4.5 on the scanned-like map, 90 s on
#: 1-texel walls and 172 s on terraces (BENCHMARKS.md, docs/comparison.md).
FACET_BOUNCE_MAX_SIZE = 1024
#: The per-triangle bakes' revision (the custom property ``REVISION_PROP`` of each image): 2 splits
#: the folded cells as Blender does (core/exact.Grid.flips), 3 walks the senders' sun shadow cell by
#: cell (core/sunlight.grid_horizon), 4 reads each band of gathered rays where it meets the relief
#: (core/bounce.crossing) and adds the third and fourth bounce (core/bounce.bounce_tail), 5 takes the
#: occlusion's horizons where the lines cross the cells (core/facets.crossing_distances). An older
#: bake is baked again.
FACET_REVISION = 5
#: The texel bounce bakes' revision: 2 reads the gathered rays where they meet the relief.
BOUNCE_REVISION = 2
REVISION_PROP = "bumpkit_bake_revision"


def needs_split(spec):
    """Whether the material weighs its closure by the light split (DISC shadows or an occlusion)."""
    return spec.shadow.mode == "DISC" or spec.lighting.splits


def occlusion_radius(height_scale, texel, radius=None):
    """The occlusion (and bounce) radius in object units: ``radius``, else 8 H, at least 2 texels."""
    return float(radius) if radius is not None else max(RADIUS_PER_HEIGHT * float(height_scale), 2.0 * texel)


def _current(img, height_image, revision):
    """Whether ``img`` is BumpKit's bake of ``height_image`` at ``revision`` (1: the texel bakes)."""
    return img is not None and img.get(BAKED_PROP) == height_image.name and img.get(REVISION_PROP, 1) == revision


def _occlusion_bake(kind, bake, height_image, height_scale, texel, wrap, radius, channel, revision=1):
    """The occlusion image ``"NAME {kind} H=... r=..."`` of ``height_image``, baked by
    ``bake(height, radius)`` (float pixels) once and reused (at ``revision``); a user's image of
    that name is refused."""
    radius = occlusion_radius(height_scale, texel, radius)
    name = common.fit_name(f"{height_image.name} {kind} H={height_scale:.6g} r={radius:.6g}"
                           + (" clamp" if wrap == "CLAMP" else "") + (f" {channel}" if channel else ""))
    existing = bpy.data.images.get(name)
    if _current(existing, height_image, revision):
        return existing
    if existing is not None and existing.get(BAKED_PROP) is None:
        raise BumpKitError(f"image {existing.name!r} exists and is not a BumpKit bake; rename it")
    height, _ = height_of_image(height_image, channel=channel)
    img = array_to_image(name, bake(height, radius), float_buffer=True, overwrite=existing is not None)
    img[BAKED_PROP] = height_image.name
    if revision != 1:
        img[REVISION_PROP] = revision
    return img


def occlusion_image(height_image, height_scale, texel, wrap="REPEAT", radius=None, channel=None):
    """The ambient-occlusion image of ``height_image`` (core/ao.py), baked once and reused;
    ``channel``: a hybrid map's height channel ('A' / 'B'), None for a height map."""
    def bake(height, r):
        return core_ao.ambient_occlusion(height, float(height_scale), float(texel), radius=r,
                                         directions=AO_DIRECTIONS, wrap=wrap.lower())
    return _occlusion_bake("AO", bake, height_image, height_scale, texel, wrap, radius, channel)


def per_triangle(spec):
    """Whether the material's occlusion and bounce are per hit triangle (core/facets.py): EXACT,
    whose hits lie on the Displace grid's triangles and shade with their face normals. Measured in
    the comparison (walls, 256 px, H = 0.08, Cycles, 160 px, 128 samples, 45 degrees), PSNR inside
    against the texel occlusion and bounce: the world alone 35.7 -> 37.3 dB, the sun alone 33.1 ->
    38.1, both 34.1 -> 38.8."""
    return bool(spec.row.needs_exact_cells)


def facet_occlusion_image(height_image, height_scale, texel, wrap="REPEAT", radius=None, channel=None):
    """EXACT's occlusion per hit triangle (core/facets.py) of the Displace grid its cells image holds
    (io/distance_maps.ensure_exact_cells: one cell per texel), in the cells' gather layout: red the
    first triangle's, green the second's (cells split as Blender splits them). Baked once and reused."""
    def bake(height, r):
        grid = core_exact.displace_grid(height, None, wrap.lower())
        occ = core_facets.facet_occlusion(grid.vertices, float(height_scale), float(texel), radius=r,
                                          directions=AO_DIRECTIONS, wrap=wrap.lower())
        return np.concatenate([occ, np.zeros(occ.shape[:2] + (1,), np.float32)], axis=-1)
    return _occlusion_bake("facet AO", bake, height_image, height_scale, texel, wrap, radius, channel,
                           FACET_REVISION)


def _srgb_to_linear(c):
    c = np.asarray(c, np.float32)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def albedo_image(color):
    """The colour image's pixels as linear RGB albedo ``(H, W, 3)`` in [0, 1] (sRGB byte images decoded)."""
    rgba = image_to_array(color)[..., :3]
    if not color.is_float and color.colorspace_settings.name in ("sRGB", "sRGB EOTF"):
        rgba = _srgb_to_linear(rgba)
    # A float image may hold anything: light is reflected, never made (albedo in [0, 1], NaN as black).
    return np.clip(np.nan_to_num(rgba, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)


def albedo_on_texels(color, shape, wrap="REPEAT"):
    """The base colour, linear RGB, at the height map's texel centres ``(H, W, 3)``: an image read
    bilinearly there (sRGB byte images decoded), or one RGBA colour."""
    if not hasattr(color, "pixels"):
        return np.broadcast_to(np.asarray(tuple(color)[:3], np.float32), tuple(shape) + (3,))
    rgba = albedo_image(color)
    rows, cols = shape
    s, t = texel_centres_uv(cols, rows)
    return sample_bilinear(rgba, s, t, "repeat" if wrap == "REPEAT" else "clamp").astype(np.float32)


def _current_matrix(obj):
    """The object's world matrix as it is now: ``matrix_world`` is only brought up to date by a
    depsgraph update, so an object just made or moved by a script still shows the old one; without
    a parent or constraints the world matrix is the basis."""
    if obj.parent is None and len(obj.constraints) == 0:
        return obj.matrix_basis
    return obj.matrix_world


def light_in_texture_space(obj, spec, frame):
    """``(light_ts, sun_angle)``: toward the spec's light (its object now, else the spec's direction)
    in the texture space of the planar ``frame`` (S, T, N) of ``obj``; None when it cannot be told."""
    light = spec.shadow.light
    sun_angle = float(spec.shadow.sun_angle)
    if light is not None and light.type == "LIGHT" and light.data.type == "SUN":
        world = np.array(_current_matrix(light).col[2][:3], np.float64)
        sun_angle = float(light.data.angle)
    elif light is not None:
        world = np.array(_current_matrix(light).translation - _current_matrix(obj).translation, np.float64)
    else:
        world = np.asarray(spec.shadow.direction, np.float64)
    m3 = np.array(_current_matrix(obj).to_3x3(), np.float64)
    if abs(np.linalg.det(m3)) < 1e-20 or not np.linalg.norm(world) > 0.0:
        return None
    local = np.linalg.solve(m3, world)
    S, T, N = frame
    return view_to_texture(local, S, T, N)[0], sun_angle


def bounce_images(obj, spec, texel, color, uv_map=None):
    """``(sun, world)``: float images of the light the relief bounces onto itself (core/bounce.py),
    per unit sun strength and world radiance, baked once per light direction and reused; None where
    the surface is not one flat, evenly mapped plane (a curved surface sees the sun at a different
    angle on every texel), or the light is unknown: the split then takes its one-bounce estimate."""
    frame = planar_frame(obj.data, uv_map)
    if frame is None:
        return None
    found = light_in_texture_space(obj, spec, frame)
    if found is None:
        return None
    light_ts, sun_angle = found
    height_image = spec.height_image
    radius = occlusion_radius(spec.height_scale, texel, spec.lighting.occlusion_radius)
    color_name = color.name if hasattr(color, "name") else "rgb" + ",".join(f"{c:.4g}" for c in tuple(color)[:3])
    key = (f"H={spec.height_scale:.6g} m={spec.midlevel:.6g} r={radius:.6g} t={texel:.6g} "
           f"l={light_ts[0]:.4g},{light_ts[1]:.4g},{light_ts[2]:.4g} a={sun_angle:.4g} c={color_name}"
           + (" clamp" if spec.wrap == "CLAMP" else "") + (f" {spec.height_channel}" if spec.height_channel else ""))
    if per_triangle(spec) and max(height_image.size) <= FACET_BOUNCE_MAX_SIZE:
        return _facet_bounce_images(spec, texel, color, light_ts, sun_angle, radius, key)
    names, found, done = _baked_images(height_image, "bounce", ("sun", "world"), key, BOUNCE_REVISION)
    if done:
        return found
    height, _ = height_of_image(height_image, channel=spec.height_channel)
    height, factor = core_bounce.coarse(height, BOUNCE_MAX_SIZE, max_factor=radius / (4.0 * texel),
                                        wrap=spec.wrap.lower())
    try:
        albedo = albedo_on_texels(color, height.shape, spec.wrap)
    except ImageReadError:
        return None  # a colour image without pixels renders pink anyway; the split keeps its estimate
    occlusion = None
    if factor == 1:
        # The world's light on the relief is its occlusion, baked already for the split (same radius).
        occ = occlusion_image(height_image, spec.height_scale, texel, spec.wrap, spec.lighting.occlusion_radius,
                              spec.height_channel)
        occlusion = image_to_array(occ)[..., 0]
    parts = core_bounce.bounce_light(height, float(spec.height_scale), float(texel) * factor, albedo, light_ts,
                                     sun_angle, radius, BOUNCE_DIRECTIONS, spec.wrap.lower(), float(spec.midlevel),
                                     BOUNCES, occlusion=occlusion)
    out = []
    for name, existing, part in zip(names, found, parts):
        img = array_to_image(name, part, float_buffer=True, overwrite=existing is not None)
        img[BAKED_PROP] = height_image.name
        img[REVISION_PROP] = BOUNCE_REVISION
        out.append(img)
    return tuple(out)


def _baked_images(height_image, kind, parts, key, revision=1):
    """``(names, found, done)`` of the bakes ``"NAME {kind} {part} {key}"``: ``found`` the images of
    those names (None where missing), ``done`` whether all are BumpKit's bakes of this height at
    ``revision`` (then ``found`` is a tuple to reuse). A user's image under one of the names is refused."""
    names = [common.fit_name(f"{height_image.name} {kind} {part} {key}") for part in parts]
    found = [bpy.data.images.get(n) for n in names]
    if all(_current(img, height_image, revision) for img in found):
        return names, tuple(found), True
    for existing in found:
        if existing is not None and existing.get(BAKED_PROP) is None:
            raise BumpKitError(f"image {existing.name!r} exists and is not a BumpKit bake; rename it")
    return names, found, False


def _facet_bounce_images(spec, texel, color, light_ts, sun_angle, radius, key):
    """EXACT's bounce per hit triangle (core/facets.facet_bounce): four float images in the cells'
    gather layout, sun first, sun second, world first, world second (triangles of the cells split as
    Blender splits them); None as :func:`bounce_images`."""
    height_image = spec.height_image
    names, found, done = _baked_images(height_image, "facet bounce",
                                       ("sun upper", "sun lower", "world upper", "world lower"), key, FACET_REVISION)
    if done:
        return found
    if hasattr(color, "pixels"):
        try:
            albedo = albedo_image(color)
        except ImageReadError:
            return None
    else:
        albedo = np.asarray(tuple(color)[:3], np.float32)
    wrap = spec.wrap.lower()
    height, _ = height_of_image(height_image, channel=spec.height_channel)
    grid = core_exact.displace_grid(height, None, wrap)
    occ = image_to_array(facet_occlusion_image(height_image, spec.height_scale, texel, spec.wrap,
                                               spec.lighting.occlusion_radius, spec.height_channel))[..., :2]
    sun, world = core_facets.facet_bounce(grid, height, float(spec.height_scale), float(texel), albedo, light_ts,
                                          sun_angle, radius, BOUNCE_DIRECTIONS, float(spec.midlevel), BOUNCES,
                                          occlusion=occ, depth=BOUNCE_DEPTH)
    out = []
    for name, existing, part in zip(names, found, (sun[0], sun[1], world[0], world[1])):
        img = array_to_image(name, part, float_buffer=True, overwrite=existing is not None)
        img[BAKED_PROP] = height_image.name
        img[REVISION_PROP] = FACET_REVISION
        out.append(img)
    return tuple(out)


def _link_facet(m, node, read):
    """A facet read at the EXACT node's hit: its UV and the triangle it hit in that cell."""
    m.link(node.outputs["UV"], read.inputs["UV"])
    m.link(node.outputs["Facet"], read.inputs["Facet"])


def bounce_reads(m, spec, node, images):
    """The bounce images read at the marched UV: ``(sun, world)`` colour sockets (EXACT's four
    per-triangle images through two facet reads)."""
    ext = "REPEAT" if spec.wrap == "REPEAT" else "EXTEND"
    m.mat["bumpkit_bounce_images"] = ", ".join(img.name for img in images)
    if len(images) == 4:
        _, layout = ensure_exact_cells(spec.height_image, wrap=spec.wrap.lower(), channel=spec.height_channel)
        out = []
        for k, pair in enumerate((images[:2], images[2:])):
            read = m.node("ShaderNodeGroup", (0, -650 - 200 * k))
            read.node_tree = exact_nodes.ensure_facet_read_group(pair, layout)
            _link_facet(m, node, read)
            out.append(read.outputs["Color"])
        return tuple(out)
    return tuple(m.image(img, node.outputs["UV"], (0, -650 - 200 * k), ext).outputs["Color"]
                 for k, img in enumerate(images))


def occlusion_read(m, spec, node, texel=None):
    """The occlusion read at the marched UV (baked from the height with ``texel`` object units per
    texel, or the given map), or None without an occlusion; records the image on the material."""
    light = spec.lighting
    if light.occlusion == "NONE":
        return None
    if light.occlusion == "MAP":
        img = light.occlusion_image
        set_non_color(img)
    elif per_triangle(spec):
        # EXACT shades its hit with the triangle's face normal: the occlusion about that normal,
        # per triangle, read at the cell it hit.
        img = facet_occlusion_image(spec.height_image, spec.height_scale, texel, spec.wrap, light.occlusion_radius,
                                    spec.height_channel)
        m.mat["bumpkit_occlusion_image"] = img.name
        _, layout = ensure_exact_cells(spec.height_image, wrap=spec.wrap.lower(), channel=spec.height_channel)
        read = m.node("ShaderNodeGroup", (0, -450))
        read.node_tree = exact_nodes.ensure_facet_read_group([img], layout)
        _link_facet(m, node, read)
        return read.outputs["Value"]
    else:
        img = occlusion_image(spec.height_image, spec.height_scale, texel, spec.wrap, light.occlusion_radius,
                              spec.height_channel)
    m.mat["bumpkit_occlusion_image"] = img.name
    ext = "REPEAT" if spec.wrap == "REPEAT" else "EXTEND"
    return m.image(img, node.outputs["UV"], (0, -450), ext).outputs["Color"]


def multiply(m, color, factor):
    """color * factor (a Mix node, RGBA Multiply, factor 1)."""
    mul = m.node("ShaderNodeMix", (150, 400), data_type="RGBA", blend_type="MULTIPLY")
    mul.inputs["Factor"].default_value = 1.0
    m.link(color, mul.inputs[6])
    m.link(factor, mul.inputs[7])
    return mul.outputs[2]


def weigh_closure(m, spec, tech_node, bsdf, occlusion_socket, albedo_socket=None, bounce_sockets=None):
    """Weigh ``bsdf`` by the light split: its base colour times k, its specular level times the
    split's Specular factor; returns the split node.

    ``bounce_sockets``: the gathered bounce (sun, world) read at the marched UV; without them
    the split takes the one-bounce estimate from ``albedo_socket``."""
    split = m.node("ShaderNodeGroup", (150, -150))
    split.node_tree = ensure_split_group()
    split.label = "BumpKit Light Split"
    m.link(tech_node.outputs["Shadow"], split.inputs["Shadow"])
    m.link(tech_node.outputs["Normal"], split.inputs["Normal"])
    if occlusion_socket is not None:
        m.link(occlusion_socket, split.inputs["Occlusion"])
    if bounce_sockets is not None and spec.lighting.bounce:
        m.link(bounce_sockets[0], split.inputs["Bounce Sun"])
        m.link(bounce_sockets[1], split.inputs["Bounce World"])
    elif albedo_socket is not None and spec.lighting.bounce:
        luma = m.node("ShaderNodeRGBToBW", (0, -300))
        m.link(albedo_socket, luma.inputs["Color"])
        m.link(luma.outputs["Val"], split.inputs["Albedo"])
    split.inputs["Light Direction"].default_value = tuple(spec.shadow.direction)
    lighting = spec.lighting
    split.inputs["Sun Strength"].default_value = 1.0 if lighting.sun_strength is None else lighting.sun_strength
    split.inputs["World Radiance"].default_value = 0.0 if lighting.world_radiance is None else lighting.world_radiance
    # k on the base colour (diffuse, no clamp in Cycles: k may exceed 1), the Specular factor on
    # the Specular IOR Level: one closure, where mixing the BSDF against nothing twice (a Mix Shader
    # clamps its factor to 1) evaluated it twice.
    k = split.outputs["Weight"]
    # The socket, not the link: relinking Base Color below frees the link.
    base_from = bsdf.inputs["Base Color"].links[0].from_socket if bsdf.inputs["Base Color"].is_linked else None
    mul = m.node("ShaderNodeMix", (150, 100), data_type="RGBA", blend_type="MULTIPLY")
    mul.inputs["Factor"].default_value = 1.0
    if base_from is not None:
        m.link(base_from, mul.inputs[6])
    else:
        mul.inputs[6].default_value = bsdf.inputs["Base Color"].default_value
    m.link(k, mul.inputs[7])
    m.link(mul.outputs[2], bsdf.inputs["Base Color"])
    # The specular's own factor on the level (core/specular.py): dimmed by the sun's shadow and
    # the lobe's visible share, through the Fresnel curve of the scaled F0.
    level = m.node("ShaderNodeMath", (150, -50), operation="MULTIPLY")
    level.inputs[0].default_value = bsdf.inputs["Specular IOR Level"].default_value
    m.link(split.outputs["Specular"], level.inputs[1])
    rough = float(bsdf.inputs["Roughness"].default_value)
    ior = float(bsdf.inputs["IOR"].default_value)
    f0 = ((ior - 1.0) / (ior + 1.0)) ** 2 * 2.0 * level.inputs[0].default_value
    split.inputs["Roughness"].default_value = rough
    split.inputs["F0"].default_value = f0
    if f0 > 0.0:
        view_p0, view_p1 = core_specular.exponent_fit(rough, f0)
        half_p0, half_p1 = core_specular.exponent_fit(0.0, f0)  # a mirror at the half vector: the sun's
        for name, c in zip(EXPONENT_SOCKETS + SLOPE_SOCKETS, view_p0 + half_p0 + view_p1 + half_p1):
            split.inputs[name].default_value = c
    if "Reflection" in tech_node.outputs:
        m.link(tech_node.outputs["Reflection"], split.inputs["Reflection"])
        tech_node.inputs["Roughness"].default_value = rough  # the lobe's width in its march
    elif occlusion_socket is not None:
        m.link(occlusion_socket, split.inputs["Reflection"])  # the lobe's view of the sky, roughly
    if bounce_sockets is not None and spec.lighting.bounce:
        # The relief's own light is added, not weighed: a weight scales only what the flat polygon
        # receives, and a face turned from the sun receives nothing of it (k would be 0 / 0), while
        # its neighbours light it. Added as the BSDF's emission it is also free of sampling noise.
        glow = m.node("ShaderNodeMix", (150, -250), data_type="RGBA", blend_type="MULTIPLY")
        glow.inputs["Factor"].default_value = 1.0
        if base_from is not None:
            m.link(base_from, glow.inputs[6])
        else:
            glow.inputs[6].default_value = mul.inputs[6].default_value
        m.link(split.outputs["Bounce"], glow.inputs[7])
        if "Reflection" in tech_node.outputs:
            both = m.node("ShaderNodeVectorMath", (300, -250), operation="ADD")
            m.link(glow.outputs[2], both.inputs[0])
            m.link(split.outputs["Glossy"], both.inputs[1])
            m.link(both.outputs["Vector"], bsdf.inputs["Emission Color"])
        else:
            m.link(glow.outputs[2], bsdf.inputs["Emission Color"])
        bsdf.inputs["Emission Strength"].default_value = 1.0
        # The flat plane cannot light itself: no light samples on its emission.
        m.mat.cycles.emission_sampling = "NONE"
    m.link(level.outputs["Value"], bsdf.inputs["Specular IOR Level"])
    return split


def cavity_factor(m, cavity_image, uv_socket, strength, loc=(0, 450)):
    """min(1, 2 c) mixed toward 1 by ``1 - strength``: concave texels darken, convex ones stay."""
    tex = m.image(cavity_image, uv_socket, loc)
    dark = m.node("ShaderNodeMath", (loc[0] + 200, loc[1]), operation="MULTIPLY", use_clamp=True)
    m.link(tex.outputs["Color"], dark.inputs[0])
    dark.inputs[1].default_value = 2.0
    mix = m.node("ShaderNodeMix", (loc[0] + 400, loc[1]), data_type="FLOAT")
    mix.inputs["Factor"].default_value = float(strength)
    mix.inputs["A"].default_value = 1.0
    m.link(dark.outputs["Value"], mix.inputs["B"])
    return mix.outputs["Result"]


# ---------------------------------------------------------------------------
# drivers
# ---------------------------------------------------------------------------
def _var(driver, name, id_type, id_block, path):
    v = driver.variables.new()
    v.name = name
    v.type = "SINGLE_PROP"
    v.targets[0].id_type = id_type
    v.targets[0].id = id_block
    v.targets[0].data_path = path
    return v


def _transform_var(driver, name, obj, channel):
    v = driver.variables.new()
    v.name = name
    v.type = "TRANSFORMS"
    v.targets[0].id = obj
    v.targets[0].transform_type = channel
    v.targets[0].transform_space = "WORLD_SPACE"
    return v


def drive_direction(socket, light, obj):
    """Light Direction <- the light: a sun's +Z axis (RNA stores matrix_world by columns: [2][i]), else light - object origin."""
    is_sun = light.type == "LIGHT" and light.data.type == "SUN"
    for i, axis in enumerate("XYZ"):
        fc = socket.driver_add("default_value", i)
        d = fc.driver
        d.type = "SCRIPTED"
        if is_sun:
            _var(d, "a", "OBJECT", light, f"matrix_world[2][{i}]")
            d.expression = "a"
        else:
            _transform_var(d, "l", light, f"LOC_{axis}")
            _transform_var(d, "o", obj, f"LOC_{axis}")
            d.expression = "l - o"


def _drive_scalar(socket, id_type, id_block, paths, expression):
    fc = socket.driver_add("default_value")
    d = fc.driver
    d.type = "SCRIPTED"
    for name, path in paths.items():
        _var(d, name, id_type, id_block, path)
    d.expression = expression


def _world_of(obj):
    scenes = list(obj.users_scene)
    scene = scenes[0] if scenes else bpy.context.scene
    return scene.world


def drive_world(socket, world):
    """World Radiance <- the world's Background: luminance of Color times Strength (None: left as is)."""
    if world is None or world.node_tree is None:
        return False
    bg = next((n for n in world.node_tree.nodes if n.bl_idname == "ShaderNodeBackground"), None)
    if bg is None or bg.inputs["Color"].is_linked or bg.inputs["Strength"].is_linked:
        return False
    base = f'node_tree.nodes["{bg.name}"].inputs'
    paths = {f"c{i}": f"{base}[0].default_value[{i}]" for i in range(3)}
    paths["s"] = f"{base}[1].default_value"
    expr = f"({LUMA[0]} * c0 + {LUMA[1]} * c1 + {LUMA[2]} * c2) * s"
    _drive_scalar(socket, "WORLD", world, paths, expr)
    return True


def add_drivers(obj, spec, tech_node, splits):
    """Live drivers from ``spec.shadow.light`` (and the scene's world) into the technique node and the
    split nodes; returns the names of the driven inputs."""
    driven = []
    light = spec.shadow.light
    if "Sun Angle" in tech_node.inputs:
        tech_node.inputs["Sun Angle"].default_value = float(spec.shadow.sun_angle)
    is_sun = light is not None and light.type == "LIGHT" and light.data.type == "SUN"
    if light is not None:
        for node in [tech_node] + list(splits):
            if "Light Direction" in node.inputs:
                drive_direction(node.inputs["Light Direction"], light, obj)
                driven.append("Light Direction")
        if is_sun and "Sun Angle" in tech_node.inputs:
            _drive_scalar(tech_node.inputs["Sun Angle"], "LIGHT", light.data, {"a": "angle"}, "a")
            driven.append("Sun Angle")
    world = _world_of(obj)
    for split in splits:
        if is_sun and spec.lighting.sun_strength is None:
            _drive_scalar(split.inputs["Sun Strength"], "OBJECT", light, {"e": "data.energy", "h": "hide_render"},
                          "e * (1 - h)")
            driven.append("Sun Strength")
        if spec.lighting.world_radiance is None and drive_world(split.inputs["World Radiance"], world):
            driven.append("World Radiance")
    return sorted(set(driven))
