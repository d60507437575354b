# SPDX-License-Identifier: GPL-3.0-or-later
"""OSL script nodes (Cycles only, CPU or OptiX): the parallax family, PPDM, CONE and EXACT.

Every script-node adder lives here and takes the material spec
(``addon/spec.py``): :func:`add_parallax_script_node`
(``shaders/bumpkit_parallax.osl``), :func:`add_ppdm_script_node`
(``shaders/bumpkit_ppdm.osl``), :func:`add_cone_script_node`
(``shaders/bumpkit_cone.osl``, on the min-corner cone image of
:func:`cone_file_for_osl`) and :func:`add_exact_script_node`
(``shaders/bumpkit_exact.osl``, on the packed grid and maximum mipmap of
:func:`pyramid_file`). The parallax shader (beside the add-on package);
its definitions are those of :mod:`addon.core.raymarch`. It is loaded as an
*internal* text datablock (so nothing is written next to the add-on, which an
external script's ``.oso`` would be) and compiled through Cycles' own OSL
path, which needs ``oslquery`` importable (inside Blender it is; with the bpy
wheel the project's ``.pth`` puts Blender's bundled site-packages on the path).

Sockets of the Script node (names as the node groups of addon/nodes/parallax.py):
inputs "Height File" (string, a path), "Slope File" (string: the height's
per-texel slopes, :func:`slope_file_for_osl`), "Slope Scale" and "Slope Offset"
(where that file is read: ``(s, t) * scale + offset``), "Technique" (int: 0 PARALLAX,
1 PARALLAX_LIMITED, 2 RELIEF, 3 POM), "UV", "Tangent", "Bitangent" (object
space S = dP/ds, T = dP/dt with lengths), "Use Derivatives" (int: 1 = solve S,
T from the screen-space derivatives of P and UV instead), "Height Scale",
"Midlevel", "Steps" (POM: the maximum), "Min Steps", "Refine Steps", "Wrap"
(0 repeat, 1 clamp), "Light Direction" (world space, toward the light),
"Shadow Mode" (0 none, 1 hard, 2 soft), "Shadow Steps", "Shadow Softness";
outputs "UV", "Depth", "Normal" (world space), "Mask", "Shadow".

OSL's texture() reads image *files* by path: a packed, generated or edited
image is first written to a float EXR in BumpKit's user folder
(:func:`image_file_for_osl`); the user's own files are never written.
"""

import hashlib
import json
import os

import bpy
import numpy as np

from .. import techniques
from ..core.constants import BITANGENT_ATTR, TANGENT_ATTR
from ..core.errors import BumpKitError
from . import compat
from ..io.imageio import write_image

SHADER_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "shaders")
PARALLAX_SHADER = "bumpkit_parallax.osl"
PPDM_SHADER = "bumpkit_ppdm.osl"
EXACT_SHADER = "bumpkit_exact.osl"
CONE_SHADER = "bumpkit_cone.osl"
#: Bumped when the shader's interface changes (text datablock names carry it).
REVISION = 2
#: Bumped when the slope file's contents change for the same height file.
SLOPE_FILE_VERSION = 1
#: Technique codes of shaders/bumpkit_parallax.osl (the rows' ``osl`` field).
TECHNIQUE_CODES = techniques.osl_codes("bumpkit_parallax")
SHADOW_CODES = {"NONE": 0, "HARD": 1, "SOFT": 2}
WRAP_CODES = {"REPEAT": 0, "CLAMP": 1, "repeat": 0, "clamp": 1}


def shader_path(name=PARALLAX_SHADER):
    """Absolute path of a shader shipped in ``shaders/``."""
    path = os.path.join(SHADER_DIR, name)
    if not os.path.isfile(path):
        raise BumpKitError(f"{path}: the OSL shader is missing from the installation")
    return path


def enable_osl(scene):
    """Cycles with Open Shading Language on the CPU (OSL does not run on the GPU but OptiX)."""
    scene.render.engine = "CYCLES"
    scene.cycles.shading_system = True


def ensure_text(name=PARALLAX_SHADER):
    """The shader's source as a text datablock ``"<name> v<REVISION>"``, refreshed from disk."""
    source = open(shader_path(name), encoding="utf-8").read()
    text_name = f"{name} v{REVISION}"
    text = bpy.data.texts.get(text_name)
    if text is None:
        text = bpy.data.texts.new(text_name)
    if text.as_string() != source:
        text.clear()
        text.write(source)
    return text


def compile_script_node(node):
    """Compile a Script node through Cycles; raise :class:`BumpKitError` on failure.

    Returns the list of (level, message) Cycles reported.
    """
    try:
        from cycles import osl as cycles_osl
    except ImportError as exc:  # pragma: no cover - a build without Cycles
        raise BumpKitError("Cycles is not available: OSL shaders need Cycles") from exc
    messages = []

    def report(kind, message):
        messages.append((sorted(kind)[0] if kind else "INFO", str(message)))

    try:
        ok = cycles_osl.update_script_node(node, report)
    except ImportError as exc:
        raise BumpKitError(
            "OSL compile needs the 'oslquery' module (bundled with Blender; with the bpy wheel, "
            "run through the project's .venv, whose .pth adds Blender's site-packages)") from exc
    if not ok:
        detail = "; ".join(m for _, m in messages) or "no message"
        raise BumpKitError(f"OSL shader {node.name!r} failed to compile: {detail}")
    return messages


def image_file_for_osl(image, folder=None):
    """A file path OSL's texture() can read with the pixels of ``image``.

    A clean, unpacked image whose file exists and has no alpha is used where
    it is. Otherwise (alpha in the file, which a texture lookup could multiply
    into the height; packed, generated, edited in Blender, or missing on disk)
    its pixels, as stored and without alpha, are
    written to a float EXR named after the image and a hash of its pixels in
    ``folder`` (default: BumpKit's extension user folder, else the temporary
    folder); the same pixels reuse the same file.
    """
    if image is None:
        raise BumpKitError("no height image given for the OSL shader")
    path = bpy.path.abspath(image.filepath_raw or image.filepath, library=image.library) if image.filepath else ""
    if (path and os.path.isfile(path) and image.packed_file is None and not image.is_dirty
            and image.source == "FILE" and _without_alpha(path)):
        return os.path.abspath(path)
    from .images import image_to_array

    pixels = image_to_array(image)  # (H, W, 4) file order
    return _cached_exr(folder, _file_stem(image.name), pixels[:, :, :3])


def _cached_exr(folder, prefix, pixels, key=""):
    """A float32 EXR of ``pixels`` in ``folder`` (default BumpKit's user folder), named
    ``PREFIX-<digest of the pixels, their shape and key>.exr``; an existing one is reused,
    never replaced. Returns its path."""
    pixels = np.ascontiguousarray(pixels)
    digest = hashlib.sha1(pixels.tobytes() + f"|{pixels.shape}|{key}".encode("utf-8")).hexdigest()[:16]
    folder = folder or user_folder()
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, f"{prefix}-{digest}.exr")
    if not os.path.isfile(path):
        write_image(path, pixels, bits=32, overwrite=False)
    return path


def _file_stem(name):
    """``name`` as a safe file-name part: letters, digits and ``-_.`` kept, the rest ``_``, 48 at most."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)[:48]


def slope_file_for_osl(height_file, wrap="repeat", folder=None, luminance=True):
    """The 2-channel float32 EXR of the height's per-texel slopes that the shaders read
    for the shading normal (:mod:`addon.core.slopes`); returns ``(path, transform)``.

    ``height_file`` is read as OSL's texture() reads it: integer codes divided
    by their largest value, alpha associated as OpenImageIO's texture system
    does, one or two channels give channel 0, three or more the Rec.709
    luminance of RGB (the shaders' ``rgb`` branch; ``luminance=False``: channel
    0 always). ``transform`` is
    :func:`addon.core.slopes.slope_transform` (``scale_s, offset_s, scale_t,
    offset_t``). The file goes to ``folder`` (default BumpKit's user folder),
    named by a digest of the height file's path, modification time and size
    and of ``wrap``; an existing file of that name is reused.
    """
    from ..core.constants import REC709
    from ..core.image import check_finite, normalize_pixels
    from ..core.slopes import central_slopes, slope_transform
    from ..io.imageio import read_image

    wrap = wrap.lower()
    height_file = os.path.abspath(os.fspath(height_file))
    if not os.path.isfile(height_file):
        raise BumpKitError(f"{height_file}: no such height file for the OSL shader")
    info = os.stat(height_file)
    key = f"{SLOPE_FILE_VERSION}|{height_file}|{info.st_mtime_ns}|{info.st_size}|{wrap}|{bool(luminance)}"
    digest = hashlib.sha1(key.encode("utf-8")).hexdigest()[:16]
    folder = folder or user_folder()
    os.makedirs(folder, exist_ok=True)
    out = os.path.join(folder, f"slopes-{_file_stem(os.path.basename(height_file))}-{digest}.exr")
    if not os.path.isfile(out):
        data = read_image(height_file, unassociated_alpha=False)
        values = normalize_pixels(data.pixels)
        check_finite(values, height_file)
        if luminance and values.shape[2] >= 3:
            height = values[:, :, :3].astype(np.float64) @ np.asarray(REC709, dtype=np.float64)
        else:
            height = values[:, :, 0].astype(np.float64)
        d_s, d_t = central_slopes(height, wrap)
        write_image(out, np.stack([d_s, d_t], axis=2).astype(np.float32), bits=32, overwrite=False)
    return out, slope_transform(_image_size(height_file), wrap)


def _image_size(path):
    """``(rows, cols)`` from a file's header (nothing else is read)."""
    from ..io import imageio

    io = imageio.oiio()
    inp = io.ImageInput.open(os.fspath(path))
    if inp is None:
        raise BumpKitError(f"{path}: cannot open image ({io.geterror()})")
    try:
        spec = inp.spec()
        return spec.height, spec.width
    finally:
        inp.close()


def _without_alpha(path):
    """True for a file BumpKit reads whose header has one or three channels."""
    from ..io import imageio

    if os.path.splitext(path)[1].lower() not in imageio.READ_EXTENSIONS:
        return True  # another format Blender reads: used as before
    return imageio.image_channels(path) in (1, 3)


def user_folder():
    from .. import base_package

    folder = compat.extension_user_folder(base_package(), "osl_textures")
    if folder is not None:
        return folder
    from ..io.atomic import private_temp_folder

    # Per user and per process: nobody else can plant a file there. Removed at exit unless this
    # session saved (or opened) a .blend, whose OSL nodes may point at the files.
    return private_temp_folder("osl", at_exit="remove_unless", keep_if=_blend_has_a_file)


def _blend_has_a_file():
    return bool(bpy.data.filepath)


def osl_tangents(normal):
    """The shaders' frame: 'ATTRIBUTE' (texture-space corner attributes) or 'DERIVATIVES'
    (MikkTSpace gives no lengths in OSL; the shader solves S, T from derivatives instead)."""
    return "ATTRIBUTE" if normal.tangent_source == "ATTRIBUTE" else "DERIVATIVES"


def _height_file(spec, height_file):
    if height_file is None:
        height_file = image_file_for_osl(spec.height_image)
    height_file = os.path.abspath(bpy.path.abspath(os.fspath(height_file)))
    if not os.path.isfile(height_file):
        # OSL's texture() would silently read zeros from a missing file.
        raise BumpKitError(f"{height_file}: no such height file for the OSL shader")
    return height_file


def _script_node(tree, name, shader, scene):
    if scene is not None:
        enable_osl(scene)
    node = tree.nodes.new("ShaderNodeScript")
    node.name = node.label = name
    node.mode = "INTERNAL"
    node.script = ensure_text(shader)
    compile_script_node(node)
    return node


def _set_file(inputs, name, path, transform):
    """``NAME File`` and the read's ``NAME Scale`` / ``NAME Offset`` (``scale_s, offset_s, scale_t, offset_t``)."""
    a_s, b_s, a_t, b_t = transform
    inputs[f"{name} File"].default_value = str(path)
    inputs[f"{name} Scale"].default_value = (a_s, a_t, 0.0)
    inputs[f"{name} Offset"].default_value = (b_s, b_t, 0.0)


def _set_height_files(inputs, height_file, wrap, luminance=True):
    """The height file and the slope file of its shading normal (:func:`slope_file_for_osl`)."""
    inputs["Height File"].default_value = str(height_file)
    _set_file(inputs, "Slope", *slope_file_for_osl(height_file, wrap, luminance=luminance))


def _set_common_inputs(node, spec, height_file, wrap, luminance):
    """The inputs both shaders share: height and its slopes, H, m, steps, shadow, frame."""
    inputs = node.inputs
    _set_height_files(inputs, height_file, wrap, luminance)
    inputs["Height Scale"].default_value = float(spec.height_scale)
    inputs["Midlevel"].default_value = float(spec.midlevel)
    inputs["Steps"].default_value = int(spec.march.steps)
    inputs["Refine Steps"].default_value = int(spec.march.refine_steps)
    inputs["Light Direction"].default_value = tuple(spec.shadow.direction)
    inputs["Shadow Mode"].default_value = SHADOW_CODES[spec.shadow.mode]
    inputs["Shadow Steps"].default_value = int(spec.shadow.steps)
    inputs["Shadow Softness"].default_value = float(spec.shadow.softness)
    inputs["Use Derivatives"].default_value = 1 if osl_tangents(spec.normal) == "DERIVATIVES" else 0


def add_parallax_script_node(tree, spec, *, height_file=None, uv_socket=None, scene=None):
    """Add a compiled ``bumpkit_parallax`` Script node for ``spec`` to ``tree`` and wire its inputs.

    Parameters
    ----------
    tree : bpy.types.ShaderNodeTree (a material's)
    spec : addon.spec.MaterialSpec of PARALLAX, PARALLAX_LIMITED, RELIEF or POM
        (``march.steps`` is POM's maximum; ``normal.tangent_source``
        ATTRIBUTE reads the texture-space attributes ``bumpkit_tangent`` /
        ``bumpkit_bitangent``, MIKKTSPACE solves the frame per pixel from
        derivatives; ``normal.uv_map`` for the UV Map node)
    height_file : a path OSL can read (default: the spec's height image, see
        :func:`image_file_for_osl`); then ``spec.height_image`` may be None
    uv_socket : an output socket giving the start UV; default a new UV Map node
    scene : if given, switched to Cycles with OSL (:func:`enable_osl`)

    Returns
    -------
    bpy.types.ShaderNodeScript, with outputs "UV", "Depth", "Normal", "Mask", "Shadow".
    """
    spec.check_options()
    if spec.technique not in TECHNIQUE_CODES:
        raise BumpKitError(f"unknown technique {spec.technique!r}; OSL offers {sorted(TECHNIQUE_CODES)}")
    height_file = _height_file(spec, height_file)
    node = _script_node(tree, f"BumpKit OSL {spec.technique}", PARALLAX_SHADER, scene)
    _set_common_inputs(node, spec, height_file, spec.wrap, luminance=True)
    node.inputs["Technique"].default_value = TECHNIQUE_CODES[spec.technique]
    node.inputs["Min Steps"].default_value = int(spec.march.min_steps)
    node.inputs["Step Texels"].default_value = float(spec.march.step_texels)
    node.inputs["Wrap"].default_value = WRAP_CODES[spec.wrap]
    link_frame_inputs(tree, node, uv_socket, spec.normal.uv_map, osl_tangents(spec.normal))
    return node


def add_ppdm_script_node(tree, spec, atlas_image, layout, *, uv_socket=None, scene=None, atlas_file=None,
                         height_file=None):
    """Add a compiled ``bumpkit_ppdm`` Script node for ``spec`` (technique PPDM) and wire its inputs.

    As :func:`add_parallax_script_node`; ``atlas_image, layout`` from
    :func:`addon.io.distance_maps.ensure_distance_atlas` (the wrap is the
    layout's). The images are read by path (a packed or generated atlas is
    written to BumpKit's user folder as a float EXR first, never over a
    user's file). Returns the node, with outputs "UV", "Depth", "Normal",
    "Mask", "Shadow".
    """
    from ..core.distance import check_layout

    spec.check_options()
    check_layout(layout)
    atlas_file = atlas_file or image_file_for_osl(atlas_image)
    height_file = _height_file(spec, height_file)
    node = _script_node(tree, "BumpKit OSL PPDM", PPDM_SHADER, scene)
    # The PPDM shader reads the height as the parallax shader does (RGB: Rec.709 luminance).
    _set_common_inputs(node, spec, height_file, "clamp" if layout.get("wrap") == "clamp" else "repeat",
                       luminance=True)
    i = node.inputs
    i["Atlas File"].default_value = str(atlas_file)
    i["Slices"].default_value = int(layout["slices"])
    i["Tile Width"].default_value = int(layout["tile_width"])
    i["Tile Height"].default_value = int(layout["tile_height"])
    i["Border"].default_value = int(layout["border"])
    i["Wrap"].default_value = 1 if layout.get("wrap") == "clamp" else 0
    link_frame_inputs(tree, node, uv_socket, spec.normal.uv_map, osl_tangents(spec.normal))
    return node


def cone_file_for_osl(cone_image, layout, folder=None):
    """The min-corner image of a cone map (:func:`addon.core.sphere_trace.min_corner_image`) that the
    CONE shader reads with one Closest lookup per step; returns ``(path, transform)``.

    ``cone_image, layout`` from :func:`addon.io.distance_maps.ensure_cone_map`
    (tile 1 holds the cone ratios; the wrap is the layout's). A one-channel
    float32 EXR in ``folder`` (default BumpKit's user folder), named by a
    digest of its pixels and wrap; an existing file of that name is reused,
    never replaced.
    """
    from ..core.distance import check_layout, unpack_atlas
    from ..core.sphere_trace import min_corner_image
    from .images import image_to_array

    check_layout(layout)
    if layout["slices"] != 2:
        raise BumpKitError(f"image {cone_image.name!r} is not a two-tile cone map (layout has "
                           f"{layout['slices']} tiles)")
    wrap = "clamp" if layout.get("wrap") == "clamp" else "repeat"
    cones = unpack_atlas(image_to_array(cone_image)[:, :, 0], layout)[1]
    image, transform = min_corner_image(cones, wrap)
    return _cached_exr(folder, "cone-corners", image, wrap), transform


def add_cone_script_node(tree, spec, cone_image, layout, *, uv_socket=None, scene=None, height_file=None):
    """Add a compiled ``bumpkit_cone`` Script node for ``spec`` (technique CONE) and wire its inputs.

    As :func:`add_ppdm_script_node`, on ``cone_image, layout`` from
    :func:`addon.io.distance_maps.ensure_cone_map` (the wrap is the layout's;
    the shader reads the min-corner image of :func:`cone_file_for_osl`).
    "Refine Steps" is 0 as the node groups' (the row has no refinement
    option); "Slices" sets the bisection's slab H / Slices when it is raised.
    Returns the node, with outputs "UV", "Depth", "Normal", "Mask", "Shadow"
    (1) and "Iterations" (the cone steps each ray took before its exit).
    """
    from ..core.constants import DISTANCE_SLICES

    spec.check_options()
    if spec.technique != "CONE":
        raise BumpKitError(f"the CONE shader draws technique CONE, not {spec.technique!r}")
    cone = cone_file_for_osl(cone_image, layout)
    height_file = _height_file(spec, height_file)
    wrap = "clamp" if layout.get("wrap") == "clamp" else "repeat"
    node = _script_node(tree, "BumpKit OSL CONE", CONE_SHADER, scene)
    i = node.inputs
    _set_file(i, "Cone", *cone)
    _set_height_files(i, height_file, wrap)
    i["Height Scale"].default_value = float(spec.height_scale)
    i["Midlevel"].default_value = float(spec.midlevel)
    i["Steps"].default_value = int(spec.march.steps)
    i["Refine Steps"].default_value = int(spec.march.refine_steps) if spec.row.uses("refine_steps") else 0
    i["Slices"].default_value = int(DISTANCE_SLICES)
    i["Tile Width"].default_value = int(layout["tile_width"])
    i["Tile Height"].default_value = int(layout["tile_height"])
    i["Wrap"].default_value = WRAP_CODES[wrap]
    i["Use Derivatives"].default_value = 1 if osl_tangents(spec.normal) == "DERIVATIVES" else 0
    link_frame_inputs(tree, node, uv_socket, spec.normal.uv_map, osl_tangents(spec.normal))
    return node


def pyramid_file(height, grid="DISPLACE", cells=None, wrap="repeat", folder=None, levels=None):
    """Write the packed grid and maximum mipmap of ``height`` ((H, W) file order) for the EXACT
    shader as a one-channel float EXR; return ``(path, layout)`` (:func:`addon.core.exact.pack_pyramid`).

    ``grid`` 'DISPLACE' | 'TEXELS' (:func:`addon.core.exact.make_grid`); the
    file is named by a hash of its pixels and layout in ``folder`` (default
    BumpKit's user folder); an existing file of that name is reused, never replaced.
    """
    from ..core import exact

    g = exact.make_grid(grid, np.asarray(height, dtype=np.float64), cells, wrap)
    image, layout = exact.pack_pyramid(g, levels)
    return _cached_exr(folder, "exact-pyramid", image, json.dumps(layout, sort_keys=True)), layout


def add_exact_script_node(tree, spec, *, uv_socket=None, scene=None, pyramid=None, max_iterations=None):
    """Add a compiled ``bumpkit_exact`` Script node for ``spec`` (technique EXACT) and wire its inputs.

    As :func:`add_parallax_script_node`. ``pyramid``: ``(path, layout)`` from
    :func:`pyramid_file`; default the Displace surface of ``spec.height_image``
    (one quad per texel, ``spec.wrap``). ``max_iterations``: the traversal's
    budget (pyramid nodes and cells; default ``4 * march.steps``, the
    iterations of a ray that crosses ``march.steps`` cells). Returns the node,
    with outputs "UV", "Depth", "Mask", "Normal" (the hit triangle's), "Shadow"
    (1), "Facet" (1 on the hit cell's first triangle; cells split as Blender splits
    the displaced quads, :meth:`addon.core.exact.Grid.flips`) and "Reads" (texture
    reads of the march).
    """
    spec.check_options()
    if spec.technique != "EXACT":
        raise BumpKitError(f"the EXACT shader draws technique EXACT, not {spec.technique!r}")
    if pyramid is None:
        if spec.height_image is None:
            raise BumpKitError("no height image given")
        from .images import height_from_image

        pyramid = pyramid_file(height_from_image(spec.height_image), wrap=spec.wrap.lower())
    path, layout = pyramid
    path = os.path.abspath(bpy.path.abspath(os.fspath(path)))
    if not os.path.isfile(path):
        # OSL's texture() would silently read zeros from a missing file.
        raise BumpKitError(f"{path}: no such pyramid file for the OSL shader")
    iterations = 4 * int(spec.march.steps) if max_iterations is None else int(max_iterations)
    if iterations < 1:
        raise BumpKitError(f"max_iterations must be at least 1, got {iterations}")
    node = _script_node(tree, "BumpKit OSL EXACT", EXACT_SHADER, scene)
    i = node.inputs
    i["Pyramid File"].default_value = path
    i["Height Scale"].default_value = float(spec.height_scale)
    i["Midlevel"].default_value = float(spec.midlevel)
    i["Wrap"].default_value = WRAP_CODES[layout["wrap"]]
    for socket, value in (("Vertex Cols", layout["vertex_cols"]), ("Vertex Rows", layout["vertex_rows"]),
                          ("Cells X", layout["cells"][0]), ("Cells Y", layout["cells"][1]),
                          ("Levels", layout["levels"]), ("Max Iterations", iterations)):
        i[socket].default_value = int(value)
    for socket, value in (("Per U", layout["per_uv"][0]), ("Per V", layout["per_uv"][1]),
                          ("Offset X", layout["offset"][0]), ("Offset Y", layout["offset"][1])):
        i[socket].default_value = float(value)
    i["Use Derivatives"].default_value = 1 if osl_tangents(spec.normal) == "DERIVATIVES" else 0
    link_frame_inputs(tree, node, uv_socket, spec.normal.uv_map, osl_tangents(spec.normal))
    return node


def link_frame_inputs(tree, node, uv_socket, uv_map, tangent_source):
    """Feed a script node's UV (a UV Map node when ``uv_socket`` is None) and, for
    stored frames, its Tangent / Bitangent from BumpKit's corner attributes."""
    inputs = node.inputs
    x, y = node.location
    if uv_socket is None:
        uv = tree.nodes.new("ShaderNodeUVMap")
        uv.uv_map = uv_map
        uv.location = (x - 400, y)
        uv_socket = uv.outputs["UV"]
    tree.links.new(uv_socket, inputs["UV"])
    if tangent_source == "ATTRIBUTE":
        for i, (name, socket) in enumerate(((TANGENT_ATTR, "Tangent"), (BITANGENT_ATTR, "Bitangent"))):
            attr = tree.nodes.new("ShaderNodeAttribute")
            attr.attribute_type = "GEOMETRY"
            attr.attribute_name = name
            attr.location = (x - 400, y - 150 * (i + 1))
            tree.links.new(attr.outputs["Vector"], inputs[socket])
