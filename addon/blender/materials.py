# SPDX-License-Identifier: GPL-3.0-or-later
"""Materials for every technique of BumpKit, all driven by one H and m.

:func:`build_material` makes a NEW material on an object (appended to its
slots, made active, and assigned to all faces unless ``assign=False``; the
user's materials stay untouched in their slots). Techniques:

FLAT              colour image at the plain UV, no relief
BUMP              Blender's Bump node on the height, Distance = H
NORMAL_MAP        Normal Map node (tangent space) on a normal map baked from
                  the height with k = H / texel_size (conventions: matches the
                  Displace modifier); or on ``normal_image`` when given
PARALLAX, PARALLAX_LIMITED, RELIEF, POM
                  the node groups of addon/nodes/parallax.py (or the OSL
                  shader with ``use_osl``)
PPDM              addon/nodes/ppdm.py on a distance atlas of the height (baked
                  when missing); with ``use_osl`` shaders/bumpkit_ppdm.osl
CONE              relaxed cone step mapping (Dummer 2006; Policarpo and
                  Oliveira 2007), addon/nodes/ppdm.ensure_cone_group on a cone
                  map of the height (baked when missing); nodes only
DISPLACE_MODIFIER :func:`add_displace_copy` (a subdivided copy of the object
                  with Blender's Displace modifier) carrying a FLAT material;
                  the copy's name is in ``material["bumpkit_displace_object"]``

Float images that BumpKit samples as data (height, normal, hybrid, and the
distance atlas, cone map and normal map it bakes) get
``use_half_precision = False``: Blender sets it True by default, also for a
32-bit EXR, and Eevee then samples a half-float texture (errors up to 2.4e-4
measured, nodes/sampling.py). It is a GPU upload setting only (the pixels and
the file stay as they are) and Cycles ignores it, so it is set on the user's
image rather than on a copy, which would break the image's links.

Every material records ``bumpkit_technique``, ``bumpkit_height_scale`` and
``bumpkit_midlevel`` as custom properties.

UV Size: the parallax groups scale unit tangent frames by the object units
per UV unit along s and t. :func:`uv_size` measures it on the mesh (the
area-weighted mean of |dP/ds| and |dP/dt| over its triangles); it is exact
for UV maps with a uniform scale (planes, cylinders, boxes) and an average
elsewhere (a UV sphere's |dP/ds| shrinks toward the poles). Texture-space
attributes (``tangent_source='ATTRIBUTE'`` after the tangent operator's
texture-space mode) carry the exact per-corner lengths and use (1, 1).
"""

import math

import bpy
import numpy as np

from ..core.errors import BumpKitError, MeshError
from .images import set_non_color, array_to_image
from .nodes import parallax as px
from .nodes import sampling as sampler

TECHNIQUES = ("FLAT", "BUMP", "NORMAL_MAP", "PARALLAX", "PARALLAX_LIMITED", "RELIEF", "POM", "PPDM", "CONE",
              "DISPLACE_MODIFIER")
#: Techniques with an OSL shader (shaders/): the parallax family and PPDM.
OSL_TECHNIQUES = px.TECHNIQUES + ("PPDM",)
#: Cone-map radius (texels) searched for each texel's widest empty cone.
CONE_RADIUS = 32
GRID_NAME = "BumpKit UV Grid"
BAKED_PROP = "bumpkit_baked_from"
MAX_SUBDIV_LEVELS = 8


# ---------------------------------------------------------------------------
# mesh measurements
# ---------------------------------------------------------------------------
def _uv_name(mesh):
    layers = mesh.uv_layers
    if len(layers) == 0:
        raise MeshError(f"mesh '{mesh.name}' has no UV map: add one (UV > Unwrap) first")
    for layer in layers:
        if layer.active_render:
            return layer.name
    return layers.active.name if layers.active else layers[0].name


def _triangles(mesh, uv_map):
    """Positions (n, 3, 3) and UVs (n, 3, 2) of the mesh's loop triangles."""
    mesh.calc_loop_triangles()
    nt = len(mesh.loop_triangles)
    if nt == 0:
        raise MeshError(f"mesh '{mesh.name}' has no faces")
    loops = np.empty(nt * 3, np.int32)
    mesh.loop_triangles.foreach_get("loops", loops)
    verts = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", verts)
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    mesh.uv_layers[uv_map].data.foreach_get("uv", uv)
    p = co.reshape(-1, 3)[verts[loops]].reshape(nt, 3, 3).astype(np.float64)
    t = uv.reshape(-1, 2)[loops].reshape(nt, 3, 2).astype(np.float64)
    return p, t


def uv_size(mesh, uv_map=None):
    """Object units per UV unit along s and t: ``(|S|, |T|)`` area-weighted means.

    Per triangle, S and T solve ``dP = S ds + T dt`` on two edges (Lengyel
    2001); triangles with a degenerate UV area are left out.
    """
    p, t = _triangles(mesh, uv_map or _uv_name(mesh))
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    det = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    ok = np.abs(det) > 1e-12
    if not ok.any():
        raise MeshError(f"mesh '{mesh.name}': every face has a zero UV area")
    r = 1.0 / det[ok]
    S = (e1[ok] * d2[ok, 1:2] - e2[ok] * d1[ok, 1:2]) * r[:, None]
    T = (e2[ok] * d1[ok, 0:1] - e1[ok] * d2[ok, 0:1]) * r[:, None]
    area = 0.5 * np.linalg.norm(np.cross(e1[ok], e2[ok]), axis=1)
    w = area / area.sum() if area.sum() > 0 else np.full(area.shape, 1.0 / area.size)
    return float(np.sum(np.linalg.norm(S, axis=1) * w)), float(np.sum(np.linalg.norm(T, axis=1) * w))


def _attribute_lengths(mesh):
    """Mean lengths of the stored tangent attributes, or None when missing."""
    out = []
    for name in (px.TANGENT_ATTR, px.BITANGENT_ATTR):
        attr = mesh.attributes.get(name)
        if attr is None or attr.domain != "CORNER" or attr.data_type != "FLOAT_VECTOR":
            return None
        buf = np.empty(len(mesh.loops) * 3, np.float32)
        attr.data.foreach_get("vector", buf)
        out.append(float(np.linalg.norm(buf.reshape(-1, 3), axis=1).mean()))
    return out


def _frame_uv_size(mesh, uv_map, tangent_source):
    if tangent_source == "ATTRIBUTE":
        lengths = _attribute_lengths(mesh)
        if lengths is None:
            raise MeshError(
                f"mesh '{mesh.name}' has no '{px.TANGENT_ATTR}' / '{px.BITANGENT_ATTR}' corner attributes: "
                "run BumpKit > Compute Tangents first, or use the MikkTSpace tangent source")
        su, sv = uv_size(mesh, uv_map)
        # Unit vectors are the tangent-space mode: scale them like MikkTSpace's.
        if abs(lengths[0] - 1.0) < 1e-3 and abs(lengths[1] - 1.0) < 1e-3:
            return su, sv
        return 1.0, 1.0
    return uv_size(mesh, uv_map)


def texel_size(mesh, image, uv_map=None):
    """Object units one texel of ``image`` spans: sqrt(|S|/W * |T|/H) (one number for k = H / texel)."""
    su, sv = uv_size(mesh, uv_map)
    w, h = image.size
    if w == 0 or h == 0:
        raise BumpKitError(f"image {image.name!r} has no pixels")
    return math.sqrt((su / w) * (sv / h))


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
    from ..ops.bake import height_of_image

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
        self.mat = bpy.data.materials.new(name)
        if self.mat.node_tree is None:  # Blender < 5.0 creates the tree on demand
            self.mat.use_nodes = True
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


def _check_inputs(obj, technique, height_image):
    if obj is None or obj.type != "MESH":
        raise MeshError(f"{'no object' if obj is None else repr(obj.name)}: BumpKit materials need a mesh object")
    if technique not in TECHNIQUES:
        raise BumpKitError(f"unknown technique {technique!r}; use one of {', '.join(TECHNIQUES)}")
    if height_image is None:
        raise BumpKitError("no height image given")
    if tuple(height_image.size) == (0, 0):
        raise BumpKitError(f"height image {height_image.name!r} has no pixels (file missing?)")
    _uv_name(obj.data)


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


def _record(mat, technique, height_scale, midlevel):
    mat["bumpkit_technique"] = technique
    mat["bumpkit_height_scale"] = float(height_scale)
    mat["bumpkit_midlevel"] = float(midlevel)


def build_material(obj, technique, height_image, *, height_scale=0.05, midlevel=1.0, color_image=None,
                   normal_image=None, hybrid_image=None, steps=32, min_steps=8, refine_steps=6, shadow="NONE",
                   light_direction=(0.0, 0.0, 1.0), use_osl=False, tangent_source="MIKKTSPACE", wrap="REPEAT",
                   name=None, shadow_steps=16, shadow_softness=0.1, hybrid_mode=None, loop=None, assign=True,
                   sampling="EXACT"):
    """A new material of ``technique`` on ``obj`` (see the module docstring).

    Parameters
    ----------
    obj : bpy.types.Object, a mesh with a UV map
    technique : one of TECHNIQUES
    height_image : bpy.types.Image (set to Non-Color here)
    height_scale, midlevel : H (object units) and m, shared by every technique
    color_image : base colour (default: Blender's UV grid), sampled at the shifted UV
    normal_image : tangent-space normal map (OpenGL) for the shading normal
    hybrid_image : hybrid map; ``hybrid_mode`` 'ALPHA' or 'BLUE' (default:
        'ALPHA' when its alpha mode is Channel Packed, else 'BLUE')
    steps, min_steps, refine_steps : RELIEF / POM / PPDM steps
    shadow : 'NONE', 'HARD' or 'SOFT' self-shadowing toward ``light_direction``
        (world space, toward the light), with ``shadow_steps`` and ``shadow_softness``
    use_osl : the OSL shader instead of nodes (renders in Cycles with the OSL
        shading system only: the operator switches the scene, this does not)
    tangent_source : 'MIKKTSPACE' or 'ATTRIBUTE'
    wrap : 'REPEAT' or 'CLAMP' (clamped edges get a transparent silhouette)
    name : material name (default "BumpKit TECHNIQUE [height]"; Blender adds
        a suffix when taken, never replacing an existing material)
    loop : None (default of the Blender version), 'REPEAT' or 'UNROLLED'
    assign : put every face of the mesh on the new material slot
    sampling : height reads of the parallax groups: 'EXACT' (bilinear from
        four Closest reads: exact in Eevee too, about 1.5x the Cycles cost) or
        'LINEAR' (one Linear read: exact in Cycles, blurred by Eevee's texture
        filtering at grazing angles); see nodes.parallax.ensure_height_group

    Returns
    -------
    bpy.types.Material
    """
    _check_inputs(obj, technique, height_image)
    if wrap not in px.WRAPS:
        raise BumpKitError(f"unknown wrap {wrap!r}; use REPEAT or CLAMP")
    if shadow not in px.SHADOWS:
        raise BumpKitError(f"unknown shadow {shadow!r}; use NONE, HARD or SOFT")
    if not (math.isfinite(height_scale) and math.isfinite(midlevel)):
        raise BumpKitError("height scale and midlevel must be finite numbers")
    if int(steps) < 1 or int(min_steps) < 1 or int(refine_steps) < 0:
        raise BumpKitError("steps and min steps must be at least 1, refine steps at least 0")
    for img in (height_image, normal_image, hybrid_image):
        if img is not None:
            set_non_color(img)
            full_precision(img)
    if hybrid_image is not None and hybrid_mode is None:
        hybrid_mode = "ALPHA" if hybrid_image.alpha_mode == "CHANNEL_PACKED" else "BLUE"

    if technique == "DISPLACE_MODIFIER":
        copy = add_displace_copy(obj, height_image, height_scale=height_scale, midlevel=midlevel)
        mat = build_material(copy, "FLAT", height_image, height_scale=height_scale, midlevel=midlevel,
                             color_image=color_image, wrap=wrap,
                             name=name or f"BumpKit DISPLACE_MODIFIER [{height_image.name}]", assign=True)
        _record(mat, technique, height_scale, midlevel)
        mat["bumpkit_displace_object"] = copy.name
        return mat

    mesh = obj.data
    uv_map = _uv_name(mesh)
    m = _Mat(name or f"BumpKit {technique} [{height_image.name}]")
    try:
        mat = m.mat
        ext = "REPEAT" if wrap == "REPEAT" else "EXTEND"
        uvn = m.node("ShaderNodeUVMap", (-900, 0), uv_map=uv_map)
        uv = uvn.outputs["UV"]
        color = color_image if color_image is not None else uv_grid_image()

        if technique in ("FLAT", "BUMP", "NORMAL_MAP"):
            ctex = m.image(color, uv, (0, 200))
            m.link(ctex.outputs["Color"], m.bsdf.inputs["Base Color"])
            if technique == "BUMP":
                htex = m.image(height_image, uv, (-400, -200), ext)
                bump = m.node("ShaderNodeBump", (0, -200))
                bump.inputs["Strength"].default_value = 1.0
                bump.inputs["Distance"].default_value = float(height_scale)
                m.link(htex.outputs["Color"], bump.inputs["Height"])
                m.link(bump.outputs["Normal"], m.bsdf.inputs["Normal"])
            elif technique == "NORMAL_MAP":
                nimg = normal_image
                if nimg is None:
                    k = float(height_scale) / texel_size(mesh, height_image, uv_map)
                    nimg = baked_normal_image(height_image, k, wrap)
                    full_precision(nimg)
                    mat["bumpkit_normal_strength"] = k
                ntex = m.image(nimg, uv, (-400, -200), ext)
                nmap = m.node("ShaderNodeNormalMap", (0, -200), space="TANGENT", uv_map=uv_map)
                m.link(ntex.outputs["Color"], nmap.inputs["Color"])
                m.link(nmap.outputs["Normal"], m.bsdf.inputs["Normal"])
                mat["bumpkit_normal_image"] = nimg.name
            _record(mat, technique, height_scale, midlevel)
            _attach(obj, mat, assign)
            return mat

        if normal_image is not None:
            normal_source, nimg = "NORMAL_MAP", normal_image
        elif hybrid_image is not None:
            normal_source, nimg = f"HYBRID_{hybrid_mode}", hybrid_image
        else:
            normal_source, nimg = "HEIGHT", None
        if not use_osl:
            size = _frame_uv_size(mesh, uv_map, tangent_source)
        if technique == "CONE" and (normal_source != "HEIGHT" or shadow != "NONE"):
            raise BumpKitError("CONE shades with the height's own normal and has no self-shadowing; "
                               "drop the normal/hybrid image and set shadow to NONE")
        if use_osl:
            if technique not in OSL_TECHNIQUES:
                raise BumpKitError(f"OSL offers {', '.join(OSL_TECHNIQUES)}, not {technique}; use the node groups")
            if normal_source != "HEIGHT":
                raise BumpKitError("the OSL shader shades with the height's own normal; drop the normal/hybrid image")
            try:
                from . import osl
            except ImportError as exc:  # pragma: no cover - depends on the other parts
                raise BumpKitError(f"OSL shaders are not available in this build ({exc})") from exc
            # MikkTSpace gives no lengths in OSL; the shader solves S, T from derivatives instead.
            osl_tangents = "ATTRIBUTE" if tangent_source == "ATTRIBUTE" else "DERIVATIVES"
        if use_osl and technique == "PPDM":
            from ..io.distance_maps import ensure_distance_atlas
            from .nodes.ppdm import add_ppdm_script_node

            atlas, layout = ensure_distance_atlas(height_image, slices=16, wrap=wrap.lower())
            full_precision(atlas)
            node = add_ppdm_script_node(
                m.nt, height_image, atlas, layout, uv_socket=uv, height_scale=height_scale, midlevel=midlevel,
                steps=int(steps), refine_steps=int(refine_steps), shadow=shadow, shadow_steps=int(shadow_steps),
                shadow_softness=float(shadow_softness), light_direction=tuple(light_direction),
                tangent_source=osl_tangents, uv_map=uv_map)
            mat["bumpkit_atlas"] = atlas.name
            size = (1.0, 1.0)
        elif use_osl:
            node = osl.add_parallax_script_node(
                m.nt, technique, height_image, uv_socket=uv, height_scale=height_scale, midlevel=midlevel,
                steps=int(steps), min_steps=int(min_steps), refine_steps=int(refine_steps), wrap=wrap, shadow=shadow,
                shadow_steps=int(shadow_steps), shadow_softness=float(shadow_softness),
                light_direction=tuple(light_direction),
                tangent_source=osl_tangents, uv_map=uv_map)
            size = (1.0, 1.0)
        elif technique == "PPDM":
            try:
                from ..io.distance_maps import ensure_distance_atlas
                from .nodes.ppdm import ensure_ppdm_group
            except ImportError as exc:  # pragma: no cover - depends on the other parts
                raise BumpKitError(f"PPDM is not available in this build ({exc})") from exc
            atlas, layout = ensure_distance_atlas(height_image, slices=16, wrap=wrap.lower())
            full_precision(atlas)
            group = ensure_ppdm_group(height_image, atlas, layout, steps=steps, unrolled=None if loop is None else
                                      (loop == "UNROLLED"), tangent_source=tangent_source,
                                      normal_source=normal_source, normal_image=nimg, shadow=shadow,
                                      shadow_steps=shadow_steps)
            node = m.node("ShaderNodeGroup", (-500, 0))
            node.node_tree = group
            mat["bumpkit_atlas"] = atlas.name
        elif technique == "CONE":
            from ..io.distance_maps import ensure_cone_map
            from .nodes.ppdm import ensure_cone_group

            cone, layout = ensure_cone_map(height_image, radius=CONE_RADIUS, wrap=wrap.lower())
            full_precision(cone)
            group = ensure_cone_group(height_image, cone, layout, steps=int(steps),
                                      unrolled=None if loop is None else (loop == "UNROLLED"),
                                      tangent_source=tangent_source)
            node = m.node("ShaderNodeGroup", (-500, 0))
            node.node_tree = group
            mat["bumpkit_cone_map"] = cone.name
        else:
            group = px.ensure_parallax_group(technique, height_image, loop=loop, steps=int(steps),
                                             min_steps=int(min_steps), refine_steps=int(refine_steps),
                                             tangent_source=tangent_source, wrap=wrap, normal_source=normal_source,
                                             normal_image=nimg, shadow=shadow, shadow_steps=int(shadow_steps),
                                         sampling=sampling)
            node = m.node("ShaderNodeGroup", (-500, 0))
            node.node_tree = group
        node.label = f"BumpKit {technique}"
        values = {"Height Scale": float(height_scale), "Midlevel": float(midlevel), "Steps": int(steps),
                  "Min Steps": int(min_steps), "Refine Steps": int(refine_steps), "UV Size": (size[0], size[1], 0.0),
                  "Shadow Steps": int(shadow_steps), "Light Direction": tuple(light_direction),
                  "Shadow Softness": float(shadow_softness)}
        for key, value in values.items():
            sock = node.inputs.get(key)
            if sock is not None:
                sock.default_value = value
        m.link(uv, node.inputs["UV"])
        # One surface chain per engine where they need different colour reads: the marched UV
        # jumps between neighbouring pixels, so Eevee's mipmapped Linear read picks a coarse
        # level there (grey speckles along every step edge) and needs the exact bilinear read;
        # Cycles' Linear read has no mipmaps, and for an sRGB image it differs from a mix of
        # decoded Closest reads, so Cycles keeps it. Each engine compiles only its own output.
        chains = [("ALL" if sampling != "EXACT" else "CYCLES", m.bsdf, m.out)]
        if sampling == "EXACT":
            m.out.target = "CYCLES"
            bsdf_e = m.node("ShaderNodeBsdfPrincipled", (300, -500))
            out_e = m.node("ShaderNodeOutputMaterial", (600, -500))
            out_e.target = "EEVEE"
            m.link(bsdf_e.outputs["BSDF"], out_e.inputs["Surface"])
            chains.append(("EEVEE", bsdf_e, out_e))
        for target, bsdf, out in chains:
            if target == "EEVEE":
                base, _alpha = sampler.add_bilinear_node(m.nt, color, node.outputs["UV"], wrap="REPEAT",
                                                         mode="EXACT", channel="COLOR")
            else:
                base = m.image(color, node.outputs["UV"], (0, 250)).outputs["Color"]
            if shadow != "NONE":
                mul = m.node("ShaderNodeMix", (150, 250), data_type="RGBA", blend_type="MULTIPLY")
                mul.inputs["Factor"].default_value = 1.0
                m.link(base, mul.inputs[6])
                m.link(node.outputs["Shadow"], mul.inputs[7])
                base = mul.outputs[2]
            m.link(base, bsdf.inputs["Base Color"])
            m.link(node.outputs["Normal"], bsdf.inputs["Normal"])
            if wrap == "CLAMP":
                # Rays that leave a clamped texture see nothing: a silhouette.
                transp = m.node("ShaderNodeBsdfTransparent", (300, -300))
                mix = m.node("ShaderNodeMixShader", (450, 0))
                m.link(node.outputs["Mask"], mix.inputs["Fac"])
                m.link(transp.outputs["BSDF"], mix.inputs[1])
                m.link(bsdf.outputs["BSDF"], mix.inputs[2])
                m.link(mix.outputs["Shader"], out.inputs["Surface"])
        if wrap == "CLAMP" and hasattr(mat, "surface_render_method"):
            mat.surface_render_method = "DITHERED"
        mat["bumpkit_uv_size"] = size
        _record(mat, technique, height_scale, midlevel)
        _attach(obj, mat, assign)
        return mat
    except BaseException:
        # Leave nothing half-built behind (a missing PPDM part, a refused bake...).
        bpy.data.materials.remove(m.mat)
        raise


def parallax_node(material):
    """The BumpKit technique node (group or script) of a material built here, or None."""
    for node in material.node_tree.nodes:
        if node.label.startswith("BumpKit "):
            return node
    return None


# ---------------------------------------------------------------------------
# ground truth: the Displace modifier
# ---------------------------------------------------------------------------
def subdivision_levels(mesh, image, uv_map=None):
    """Simple-subdivision levels giving at least one quad per height texel on every face."""
    uv_map = uv_map or _uv_name(mesh)
    n = len(mesh.loops)
    uv = np.empty(n * 2, np.float32)
    mesh.uv_layers[uv_map].data.foreach_get("uv", uv)
    uv = uv.reshape(-1, 2)
    starts = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    if starts.size == 0:
        raise MeshError(f"mesh '{mesh.name}' has no faces")
    lo = np.minimum.reduceat(uv, starts, axis=0)
    hi = np.maximum.reduceat(uv, starts, axis=0)
    w, h = image.size
    texels = float(np.max(np.maximum((hi[:, 0] - lo[:, 0]) * w, (hi[:, 1] - lo[:, 1]) * h)))
    return int(min(MAX_SUBDIV_LEVELS, max(0, math.ceil(math.log2(max(texels, 1.0))))))


def add_displace_copy(obj, height_image, *, height_scale, midlevel, subdivisions=None):
    """A subdivided copy of ``obj`` displaced by Blender's Displace modifier.

    Simple subdivision (``subdivisions`` levels; default: enough for one quad
    per height texel, at most MAX_SUBDIV_LEVELS), then Displace with
    direction NORMAL, texture coordinates UV, strength H, mid_level m, on an
    IMAGE texture of the height image (extension repeat). The copy has its
    own mesh and is linked to the same collections; ``obj`` is not changed.
    """
    if obj is None or obj.type != "MESH":
        raise MeshError("the Displace ground truth needs a mesh object")
    if height_image is None:
        raise BumpKitError("no height image given")
    uv_map = _uv_name(obj.data)
    set_non_color(height_image)
    copy = obj.copy()
    copy.data = obj.data.copy()
    copy.name = f"{obj.name} BumpKit Displace"
    for coll in obj.users_collection:
        coll.objects.link(copy)
    levels = subdivision_levels(obj.data, height_image, uv_map) if subdivisions is None else int(subdivisions)
    if levels > 0:
        sub = copy.modifiers.new("BumpKit Subdivide", "SUBSURF")
        sub.subdivision_type = "SIMPLE"
        sub.levels = levels
        sub.render_levels = levels
        if hasattr(sub, "uv_smooth"):
            sub.uv_smooth = "NONE"
    tex = bpy.data.textures.new(f"BumpKit height [{height_image.name}]", "IMAGE")
    tex.image = height_image
    tex.extension = "REPEAT"
    tex.use_interpolation = True
    if hasattr(tex, "use_mipmap"):
        tex.use_mipmap = False
    disp = copy.modifiers.new("BumpKit Displace", "DISPLACE")
    disp.texture = tex
    disp.direction = "NORMAL"
    disp.texture_coords = "UV"
    disp.uv_layer = uv_map
    disp.strength = float(height_scale)
    disp.mid_level = float(midlevel)
    copy["bumpkit_height_scale"] = float(height_scale)
    copy["bumpkit_midlevel"] = float(midlevel)
    return copy
