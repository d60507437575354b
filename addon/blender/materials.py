# SPDX-License-Identifier: GPL-3.0-or-later
"""Materials for every technique of BumpKit, all driven by one H and m.

:func:`build_material` ``(obj, spec)`` makes a NEW material on a mesh object
(appended to its slots, made active, and assigned to all faces unless
``spec.assign`` is False; the user's materials stay untouched in their
slots). ``spec`` is an :class:`addon.spec.MaterialSpec` (bpy-free, frozen);
its parts and their defaults:

    MaterialSpec(technique, height_image, height_scale=0.05, midlevel=1.0,
                 color_image=None, wrap="REPEAT", march=March(), shadow=Shadow(),
                 normal=NormalSource(), lighting=Lighting(), name=None, assign=True)
    March(steps=32, min_steps=8, refine_steps=6, sampling="EXACT",
          engine="NODES" | "OSL" | "AUTO", loop=None | "REPEAT" | "UNROLLED")
    Shadow(mode="NONE" | "HARD" | "SOFT" | "DISC", steps=16, softness=0.1,
           direction=(0, 0, 1), light=None, sun_angle=0.00918)   # light: followed by drivers
    Lighting(occlusion="NONE" | "HEIGHT" | "MAP", occlusion_image=None, cavity_image=None, ...)
                                              # marching techniques: lighting.py (the light split)
    NormalSource(normal_image=None, hybrid_image=None, hybrid_channel=None,
                 tangent_source="MIKKTSPACE" | "ATTRIBUTE", uv_map="")

Per technique (the row of ``techniques.TABLE`` says which options it uses;
:meth:`MaterialSpec.check` refuses the others):

FLAT, BUMP        ``MaterialSpec(id, height, height_scale=H, midlevel=m,
                  color_image=c)``; BUMP: Blender's Bump node, Distance = H
NORMAL_MAP        as BUMP; the Normal Map node (tangent space) on a map baked
                  from the height with k = H / texel_size (matches the
                  Displace modifier), or on ``normal=NormalSource(normal_image=n)``
PARALLAX, PARALLAX_LIMITED, RELIEF, POM
                  plus ``march=March(steps=, min_steps= (POM), refine_steps=
                  (RELIEF), sampling=)``, ``shadow=Shadow(mode, direction=...)``,
                  ``wrap``, ``normal=NormalSource(tangent_source=...)``; the node
                  groups of nodes/parallax.py, or with ``March(engine="OSL")``
                  shaders/bumpkit_parallax.osl (the caller switches the scene
                  to Cycles OSL: osl.enable_osl)
PPDM              as RELIEF; nodes/ppdm.py on a distance atlas of the height
                  (baked when missing); ``engine="OSL"``: shaders/bumpkit_ppdm.osl
EXACT             ``march=March(steps= (most cells a ray visits), sampling=,
                  engine=)``, ``wrap``, tangent source, normal/hybrid image;
                  nodes/exact.py on a cell image (baked when missing) or
                  shaders/bumpkit_exact.osl; no shadow
CONE              ``march=March(steps=, sampling=)``, ``wrap``, tangent source;
                  nodes/cone.py on a cone map (baked when missing), or with
                  ``engine="OSL"`` shaders/bumpkit_cone.osl; no shadow, no
                  normal/hybrid image
DISPLACE_MODIFIER :func:`add_displace_copy` (a subdivided copy of the object
                  with Blender's Displace modifier) carrying a FLAT material;
                  the copy's name is in ``material["bumpkit_displace_object"]``

The dispatcher checks the spec, the object and the height image (every
technique refuses a height image with NaN or infinite pixels), fills in what
only Blender knows (a hybrid image's channel from its alpha mode, a light
object's direction) and hands over to the family's builder
(``techniques.SHADING``, ``PARALLAX``, ``DISTANCE``, ``GEOMETRY``).

Float images that BumpKit samples as data (height, normal, hybrid, and the
distance atlas, cone map and normal map it bakes) get
``use_half_precision = False``: Blender sets it True by default, also for a
32-bit EXR, and Eevee then samples a half-float texture (errors up to 2.4e-4
measured, nodes/sampling.py). It is a GPU upload setting only (the pixels and
the file stay as they are) and Cycles ignores it, so it is set on the user's
image rather than on a copy, which would break the image's links.

Every material records ``bumpkit_technique``, ``bumpkit_height_scale`` and
``bumpkit_midlevel`` as custom properties.

UV Size (object units per UV unit) and texel sizes are measured in
:mod:`.uv_measure`.

Engines: a marching material has one technique node per Material Output
target (``engines.engine_specs``): Cycles' output samples heights with one
Linear read (exact there; EXACT's four Closest reads cost Cycles about 2x)
or runs the OSL script; Eevee's output keeps the exact reads, always with
node groups (Eevee cannot run OSL). ``March(engine="AUTO")`` takes OSL for
Cycles where the technique has an OSL branch and the scene already renders
with Cycles' OSL on the CPU and the spec needs nothing the shader lacks
(``engines.auto_engine``); it never switches the scene. The engine built is
``material["bumpkit_engine"]``. :func:`parallax_node` ``(material, engine)``
finds the node an engine renders.
"""

from dataclasses import replace

import bpy
import numpy as np
from mathutils import Vector

from .. import techniques
from ..core.constants import CONE_RADIUS, DISTANCE_SLICES
from ..core.errors import BumpKitError, MeshError
from ..core.exact import walk_cells
from ..io.distance_maps import ensure_cone_map, ensure_distance_atlas, ensure_exact_cells
from ..spec import March, NormalSource, Shadow
from . import compat, engines, lighting, material_sources, osl
from .uv_measure import attribute_lengths, frame_uv_size, texel_size, uv_name, uv_size  # noqa: F401 - public here too (adaptive, material_sources, compare)
from .images import BAKED_PROP, alpha_below_one, array_to_image, check_finite_height, height_of_image, set_non_color
from .displace import MAX_SUBDIV_LEVELS, add_displace_copy, subdivision_levels  # noqa: F401 - public here too
from .nodes import cone, ppdm
from .nodes import exact as exact_nodes
from .nodes import parallax as px
from .nodes import sampling as sampler

TECHNIQUES = techniques.IDS
#: Techniques with an OSL shader (shaders/): the parallax family, PPDM, CONE and EXACT.
OSL_TECHNIQUES = techniques.osl_ids()
GRID_NAME = "BumpKit UV Grid"


# ---------------------------------------------------------------------------
# images
# ---------------------------------------------------------------------------
def uv_grid_image():
    """Blender's generated UV grid (1024 px): makes UV shifts visible."""
    img = bpy.data.images.get(GRID_NAME)
    if img is None:
        img = bpy.data.images.new(GRID_NAME, 1024, 1024)
        img.generated_type = "UV_GRID"
    return img


def baked_normal_image(height_image, strength, wrap="REPEAT"):
    """A float normal map baked from ``height_image`` with strength k (reused when present)."""
    from ..core import heightmap

    name = f"{height_image.name} normal k={strength:.6g}" + (" clamp" if wrap == "CLAMP" else "")
    existing = bpy.data.images.get(name)
    if existing is not None and existing.get(BAKED_PROP) == height_image.name:
        return existing
    if existing is not None:
        raise BumpKitError(f"image {name!r} exists and is not a BumpKit bake of {height_image.name!r}; rename it")
    height, _ = height_of_image(height_image)
    n = heightmap.bake_normal_map(height, strength=strength, wrap=wrap.lower(), bits=32)
    # Stored as (n + 1) / 2 so the Normal Map node (which expects that) decodes it.
    img = array_to_image(name, (np.asarray(n[..., :3], np.float32) + 1.0) * 0.5, float_buffer=True)
    img[BAKED_PROP] = height_image.name
    return img


# ---------------------------------------------------------------------------
# material building
# ---------------------------------------------------------------------------
class _Mat:
    """A material's tree with a Principled BSDF wired to a Material Output."""

    def __init__(self, name):
        self.mat = compat.new_material(name)
        self.nt = self.mat.node_tree
        self.nt.nodes.clear()
        self.out = self.node("ShaderNodeOutputMaterial", (600, 0))
        self.bsdf = self.node("ShaderNodeBsdfPrincipled", (300, 0))
        self.link(self.bsdf.outputs["BSDF"], self.out.inputs["Surface"])

    def node(self, kind, loc=(0, 0), **props):
        n = self.nt.nodes.new(kind)
        n.location = loc
        for k, v in props.items():
            setattr(n, k, v)
        return n

    def link(self, a, b):
        return self.nt.links.new(a, b)

    def image(self, image, uv_socket, loc, extension="REPEAT"):
        tex = self.node("ShaderNodeTexImage", loc, interpolation="Linear", extension=extension)
        tex.image = image
        self.link(uv_socket, tex.inputs["Vector"])
        return tex


def _check_object(obj):
    if obj is None or obj.type != "MESH":
        raise MeshError(f"{'no object' if obj is None else repr(obj.name)}: BumpKit materials need a mesh object")
    uv_name(obj.data)


def _check_height(image, channel=None):
    if tuple(image.size) == (0, 0):
        raise BumpKitError(f"height image {image.name!r} has no pixels (file missing?)")
    check_finite_height(image, channel)


def full_precision(image):
    """Make Eevee upload a float ``image`` as 32-bit float (see the module docstring)."""
    if getattr(image, "is_float", False) and getattr(image, "use_half_precision", False):
        image.use_half_precision = False


def _attach(obj, mat, assign):
    mesh = obj.data
    mesh.materials.append(mat)
    index = len(mesh.materials) - 1
    obj.active_material_index = index
    if assign and len(mesh.polygons):
        mesh.polygons.foreach_set("material_index", np.full(len(mesh.polygons), index, np.int32))
        mesh.update()


def _record(mat, spec):
    mat["bumpkit_technique"] = spec.technique
    mat["bumpkit_height_scale"] = float(spec.height_scale)
    mat["bumpkit_midlevel"] = float(spec.midlevel)


def light_direction_of(light_obj, target_obj):
    """World-space unit vector toward ``light_obj`` from ``target_obj``'s origin (a sun: its +Z axis)."""
    if light_obj.type == "LIGHT" and light_obj.data.type == "SUN":
        d = light_obj.matrix_world.to_3x3() @ Vector((0.0, 0.0, 1.0))
    else:
        d = light_obj.matrix_world.translation - target_obj.matrix_world.translation
    if d.length == 0.0:
        raise BumpKitError(f"light {light_obj.name!r} sits at the object's origin: no direction")
    return tuple(d.normalized())


def _resolve(obj, spec):
    """The spec with what only Blender knows filled in: the hybrid channel and the light's direction."""
    normal, shadow = spec.normal, spec.shadow
    if normal.hybrid_image is not None and normal.hybrid_channel is None:
        channel = "ALPHA" if normal.hybrid_image.alpha_mode == "CHANNEL_PACKED" else "BLUE"
        normal = replace(normal, hybrid_channel=channel)
    if shadow.light is not None:
        # The light stays in the spec: the material follows it through drivers (lighting.add_drivers).
        shadow = replace(shadow, direction=light_direction_of(shadow.light, obj))
    march = spec.march
    if march.engine == "AUTO":
        march = replace(march, engine=engines.auto_engine(spec, bpy.context.scene))
    spec = spec.with_(normal=normal, shadow=shadow, march=march)
    if spec.hybrid_height and not spec.row.uses("hybrid_image"):
        # FLAT, BUMP, NORMAL_MAP, the Displace modifier: a plain image of the hybrid's height.
        return spec.with_(height_image=material_sources.hybrid_height_image(normal.hybrid_image,
                                                                            spec.height_channel),
                          normal=replace(normal, hybrid_image=None, hybrid_channel=None))
    # A hybrid map alone is the one texture: every height read samples its alpha / blue.
    return spec.with_(height_image=spec.height_source)


def build_material(obj, spec):
    """A new material on ``obj`` as ``spec`` (an :class:`addon.spec.MaterialSpec`) says.

    See the module docstring. Checks the spec (:meth:`MaterialSpec.check`),
    the object (a mesh with a UV map) and the height image (pixels, all
    finite: every technique refuses NaN or infinite heights), then hands over
    to the builder of the technique's family. Nothing half-built is left
    behind when a builder refuses. Returns the bpy.types.Material.
    """
    spec.check()
    _check_object(obj)
    spec = _resolve(obj, spec)
    _check_height(spec.height_image, spec.height_channel)
    for img in (spec.height_image, spec.normal.normal_image, spec.normal.hybrid_image):
        if img is not None:
            set_non_color(img)
            full_precision(img)
    return _FAMILIES[spec.row.family](obj, spec)


def _name(spec):
    return spec.name or f"BumpKit {spec.technique} [{spec.height_image.name}]"


def _build_geometry(obj, spec):
    """DISPLACE_MODIFIER: a displaced copy of ``obj`` carrying a FLAT material;
    DISPLACE_ADAPTIVE: :func:`_build_adaptive`."""
    if spec.technique == "DISPLACE_ADAPTIVE":
        from . import adaptive  # it builds on this module's FLAT material

        return adaptive.build_adaptive(obj, spec)
    height = spec.height_image
    if alpha_below_one(height):
        # The modifier's image texture folds alpha into the height; its height alone (conventions.md).
        height = material_sources.hybrid_height_image(height, None)
    copy = add_displace_copy(obj, height, height_scale=spec.height_scale, midlevel=spec.midlevel)
    flat = spec.with_(technique="FLAT", name=_name(spec), assign=True, march=March(), shadow=Shadow(),
                      normal=NormalSource())
    mat = build_material(copy, flat)
    _record(mat, spec)
    mat["bumpkit_displace_object"] = copy.name
    return mat


def _building(build):
    """Run a family builder on a new material; remove the material if the builder refuses."""
    def run(obj, spec):
        m = _Mat(_name(spec))
        try:
            build(m, obj, spec)
        except BaseException:
            bpy.data.materials.remove(m.mat)
            raise
        _record(m.mat, spec)
        _attach(obj, m.mat, spec.assign)
        return m.mat
    run.__doc__ = build.__doc__
    return run


def _uv_node(m, mesh):
    uv_map = uv_name(mesh)
    return uv_map, m.node("ShaderNodeUVMap", (-900, 0), uv_map=uv_map).outputs["UV"]


@_building
def _build_shading(m, obj, spec):
    """FLAT, BUMP, NORMAL_MAP: the colour at the plain UV; a Bump or Normal Map node."""
    mesh = obj.data
    uv_map, uv = _uv_node(m, mesh)
    ext = "REPEAT" if spec.wrap == "REPEAT" else "EXTEND"
    color = spec.color_image if spec.color_image is not None else uv_grid_image()
    ctex = m.image(color, uv, (0, 200))
    m.link(ctex.outputs["Color"], m.bsdf.inputs["Base Color"])
    if spec.technique == "BUMP":
        htex = m.image(spec.height_image, uv, (-400, -200), ext)
        bump = m.node("ShaderNodeBump", (0, -200))
        bump.inputs["Strength"].default_value = 1.0
        bump.inputs["Distance"].default_value = float(spec.height_scale)
        m.link(htex.outputs["Color"], bump.inputs["Height"])
        m.link(bump.outputs["Normal"], m.bsdf.inputs["Normal"])
    elif spec.technique == "NORMAL_MAP":
        nimg = spec.normal.normal_image
        size = None
        if nimg is None:
            texel = texel_size(mesh, spec.height_image, uv_map)
            k = float(spec.height_scale) / texel
            nimg = baked_normal_image(spec.height_image, k, spec.wrap)
            full_precision(nimg)
            m.mat["bumpkit_normal_strength"] = k
            w, h = spec.height_image.size
            size = (texel * w, texel * h, 0.0)
        ntex = m.image(nimg, uv, (-400, -200), ext)
        if spec.normal.tangent_source == "ATTRIBUTE":
            nmap = material_sources.bumpkit_normal_map_node(m, mesh, nimg, size)
        else:
            nmap = m.node("ShaderNodeNormalMap", (0, -200), space="TANGENT", uv_map=uv_map)
        m.link(ntex.outputs["Color"], nmap.inputs["Color"])
        m.link(nmap.outputs["Normal"], m.bsdf.inputs["Normal"])
        m.mat["bumpkit_normal_image"] = nimg.name


def _group_node(m, group):
    node = m.node("ShaderNodeGroup", (-500, 0))
    node.node_tree = group
    return node


def _parallax_node(m, spec, uv, mesh, uv_map):
    """The parallax family's group node (or OSL script node) and its UV Size."""
    if spec.march.use_osl:
        return osl.add_parallax_script_node(m.nt, spec.with_(normal=replace(spec.normal, uv_map=uv_map)),
                                            uv_socket=uv), (1.0, 1.0)
    size = frame_uv_size(mesh, uv_map, spec.normal.tangent_source)
    return _group_node(m, px.ensure_parallax_group(spec)), size


def _distance_node(m, spec, uv, mesh, uv_map):
    """PPDM (group or OSL, on a distance atlas) or CONE (group or OSL, on a cone map), baked when missing."""
    wrap = spec.wrap.lower()
    # Measured first: a mesh without the asked-for tangents is refused before any bake.
    size = (1.0, 1.0) if spec.march.use_osl else frame_uv_size(mesh, uv_map, spec.normal.tangent_source)
    if spec.row.needs_exact_cells:
        return _exact_node(m, spec, uv, uv_map), size
    if spec.technique == "CONE":
        cone_map, layout = ensure_cone_map(spec.height_image, radius=CONE_RADIUS, wrap=wrap,
                                           channel=spec.height_channel)
        full_precision(cone_map)
        m.mat["bumpkit_cone_map"] = cone_map.name
        if spec.march.use_osl:
            return osl.add_cone_script_node(m.nt, spec.with_(normal=replace(spec.normal, uv_map=uv_map)), cone_map,
                                            layout, uv_socket=uv), size
        return _group_node(m, cone.ensure_cone_group(spec, cone_map, layout)), size
    atlas, layout = ensure_distance_atlas(spec.height_image, slices=DISTANCE_SLICES, wrap=wrap,
                                          channel=spec.height_channel)
    full_precision(atlas)
    m.mat["bumpkit_atlas"] = atlas.name
    if spec.march.use_osl:
        node = osl.add_ppdm_script_node(m.nt, spec.with_(normal=replace(spec.normal, uv_map=uv_map)), atlas,
                                        layout, uv_socket=uv)
        return node, size
    cells = (ensure_exact_cells(spec.height_image, wrap=wrap, channel=spec.height_channel)
             if spec.march.finish_cells else None)
    if cells is not None:
        full_precision(cells[0])
        m.mat["bumpkit_exact_cells"] = cells[0].name
    return _group_node(m, ppdm.ensure_ppdm_group(spec, atlas, layout, cells=cells)), size


def _exact_node(m, spec, uv, uv_map):
    """EXACT: the OSL shader on its packed pyramid, or the node group on the baked cell image."""
    if spec.march.use_osl:
        return osl.add_exact_script_node(m.nt, spec.with_(normal=replace(spec.normal, uv_map=uv_map)), uv_socket=uv)
    cells, layout = ensure_exact_cells(spec.height_image, wrap=spec.wrap.lower(), channel=spec.height_channel)
    full_precision(cells)
    m.mat["bumpkit_exact_cells"] = cells.name
    try:
        return _group_node(m, exact_nodes.ensure_exact_group(spec, cells, layout))
    except ValueError as exc:
        raise BumpKitError(str(exc)) from exc


def _set_march_inputs(node, spec, size):
    values = {"Height Scale": float(spec.height_scale), "Midlevel": float(spec.midlevel),
              "Steps": spec.march.steps, "Min Steps": spec.march.min_steps,
              # only rows with the refine_steps option refine (CONE's script has the input: 0, as its groups)
              "Refine Steps": spec.march.refine_steps if spec.row.uses("refine_steps") else 0,
              "UV Size": (size[0], size[1], 0.0),
              "Finish Cells": spec.march.finish_cells, "Step Texels": float(spec.march.step_texels),
              "Search Steps": spec.march.search_steps,
              "Walk Cells": walk_cells(spec.march.steps, spec.march.search_steps) if spec.march.search_steps else 1,
              "Shadow Steps": spec.shadow.steps, "Light Direction": tuple(spec.shadow.direction),
              "Shadow Softness": float(spec.shadow.softness)}
    for key, value in values.items():
        sock = node.inputs.get(key)  # each group has the inputs its technique uses
        if sock is not None:
            sock.default_value = value


def _surface_chains(m, spec, nodes, color, occlusions, bounces=None):
    """Colour at the marched UV, the group's normal, shadow and clamp mask into the BSDF(s).

    ``bounces``: the relief's own bounced light (lighting.bounce_images) for the light split, or None.

    ``nodes``: ``{target: technique node}`` (``engine_specs``' targets). One
    surface chain per Material Output target (ALL, or CYCLES and EEVEE). The
    colour read differs per engine too: the marched UV jumps between
    neighbouring pixels, so Eevee's mipmapped Linear read picks a coarse level
    there (grey speckles along every step edge) and needs the exact bilinear
    read; Cycles' Linear read has no mipmaps, and for an sRGB image it differs
    from a mix of decoded Closest reads, so Cycles keeps it. Each engine
    compiles only its own output.
    """
    exact = spec.march.sampling == "EXACT"
    splits = []
    chains = [(target, m.bsdf, m.out) for target in nodes if target != "EEVEE"]
    if "EEVEE" in nodes:
        m.out.target = "CYCLES"
        bsdf_e = m.node("ShaderNodeBsdfPrincipled", (300, -500))
        out_e = m.node("ShaderNodeOutputMaterial", (600, -500))
        out_e.target = "EEVEE"
        m.link(bsdf_e.outputs["BSDF"], out_e.inputs["Surface"])
        chains.append(("EEVEE", bsdf_e, out_e))
    for target, bsdf, out in chains:
        node = nodes[target]
        if target == "EEVEE" and exact:
            base, _alpha = sampler.add_bilinear_node(m.nt, color, node.outputs["UV"], wrap="REPEAT",
                                                     mode="EXACT", channel="COLOR")
        else:
            base = m.image(color, node.outputs["UV"], (0, 250)).outputs["Color"]
        if spec.lighting.cavity_image is not None:
            base = lighting.multiply(m, base, lighting.cavity_factor(m, spec.lighting.cavity_image, node.outputs["UV"],
                                                             spec.lighting.cavity_strength))
        if spec.shadow.on and not lighting.needs_split(spec):
            mul = m.node("ShaderNodeMix", (150, 250), data_type="RGBA", blend_type="MULTIPLY")
            mul.inputs["Factor"].default_value = 1.0
            m.link(base, mul.inputs[6])
            m.link(node.outputs["Shadow"], mul.inputs[7])
            base = mul.outputs[2]
        m.link(base, bsdf.inputs["Base Color"])
        m.link(node.outputs["Normal"], bsdf.inputs["Normal"])
        if spec.wrap == "CLAMP":
            # Rays that leave a clamped texture see nothing: a silhouette.
            transp = m.node("ShaderNodeBsdfTransparent", (300, -300))
            mix = m.node("ShaderNodeMixShader", (450, 0))
            m.link(node.outputs["Mask"], mix.inputs["Fac"])
            m.link(transp.outputs["BSDF"], mix.inputs[1])
            m.link(bsdf.outputs["BSDF"], mix.inputs[2])
            m.link(mix.outputs["Shader"], out.inputs["Surface"])
        if lighting.needs_split(spec) and target != "EEVEE":
            # The split's weight is measured against Cycles' lighting (one sun, a uniform world,
            # no light from below the polygon); Eevee's own world and shadows are not that, and it
            # scored 2.5 to 4 dB lower inside with it (make demo), so its output shades plainly.
            reads = lighting.bounce_reads(m, spec, node, bounces) if bounces is not None else None
            splits.append(lighting.weigh_closure(m, spec, node, bsdf, occlusions[target], base, reads))
    if spec.wrap == "CLAMP":
        compat.set_dithered(m.mat)
    return splits


def _marching(make_node):
    """A builder for a marching family from its node maker: one technique node per engine target."""
    def build(m, obj, spec):
        mesh = obj.data
        uv_map, uv = _uv_node(m, mesh)
        nodes = {}
        for k, (target, tspec) in enumerate(engines.engine_specs(spec)):
            node, size = make_node(m, tspec, uv, mesh, uv_map)
            node.label = f"BumpKit {spec.technique}" + (engines.EEVEE_LABEL if target == "EEVEE" else "")
            node.location = (-500, -600 * k)
            _set_march_inputs(node, tspec, size)
            m.link(uv, node.inputs["UV"])
            nodes[target] = node
            if target != "EEVEE":
                m.mat["bumpkit_uv_size"] = size
        color = spec.color_image if spec.color_image is not None else uv_grid_image()
        texel = texel_size(mesh, spec.height_image, uv_map) if spec.lighting.occlusion == "HEIGHT" else None
        occlusions = {target: lighting.occlusion_read(m, spec, node, texel) for target, node in nodes.items()}
        bounces = None
        if lighting.needs_split(spec) and spec.lighting.bounce and texel is not None:
            bounces = lighting.bounce_images(obj, spec, texel, color, uv_map)
        splits = _surface_chains(m, spec, nodes, color, occlusions, bounces)
        driven = set()
        for k, node in enumerate(nodes.values()):  # the split nodes are driven once
            driven.update(lighting.add_drivers(obj, spec, node, splits if k == 0 else []))
        if driven:
            m.mat["bumpkit_driven"] = ", ".join(sorted(driven))
        m.mat["bumpkit_engine"] = spec.march.engine
    build.__doc__ = make_node.__doc__
    return _building(build)


_FAMILIES = {
    techniques.SHADING: _build_shading,
    techniques.PARALLAX: _marching(_parallax_node),
    techniques.DISTANCE: _marching(_distance_node),
    techniques.GEOMETRY: _build_geometry,
}


def parallax_node(material, engine="CYCLES"):
    """The BumpKit technique node (group or script) of a material built here that ``engine``
    ("CYCLES" or "EEVEE") renders, or None. Materials with one node serve both engines with it."""
    found = [n for n in material.node_tree.nodes if n.label.startswith("BumpKit ")]
    for node in found:
        if node.label.endswith(engines.EEVEE_LABEL) == (engine == "EEVEE"):
            return node
    return found[0] if found else None


#: Shared with ``adaptive.py`` and ``material_sources.py`` (the builders that live beside this module).
group_node, material_name, record = _group_node, _name, _record
