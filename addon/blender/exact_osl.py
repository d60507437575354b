# SPDX-License-Identifier: GPL-3.0-or-later
"""OSL script node of technique EXACT (Cycles only): ``shaders/bumpkit_exact.osl``.

The shader reads one image, the packed grid and maximum mipmap of
:func:`addon.core.exact.pack_pyramid` (layout in docs/conventions.md), written
here as a one-channel float EXR (:func:`pyramid_file`) in BumpKit's OSL
folder, named by a hash of its pixels and layout so the same surface reuses
the same file. Its definitions are those of :mod:`addon.core.exact`.

Sockets: inputs "Pyramid File", "UV", "Tangent", "Bitangent" (object space S,
T with lengths), "Use Derivatives", "Height Scale", "Midlevel", "Wrap" (0
repeat, 1 clamp), the layout ("Vertex Cols", "Vertex Rows", "Cells X",
"Cells Y", "Levels", "Per U", "Per V", "Offset X", "Offset Y"), "Max
Iterations"; outputs "UV", "Depth", "Mask", "Reads" (texture reads of the
march: one per pyramid node, four per cell tested).
"""

import hashlib
import json
import os

import bpy
import numpy as np

from ..core import exact as ex
from ..core.errors import BumpKitError
from ..io.imageio import write_image
from . import osl

EXACT_SHADER = "bumpkit_exact.osl"


def pyramid_file(height, grid="DISPLACE", cells=None, wrap="repeat", folder=None):
    """Write the packed pyramid of ``height`` ((H, W) file order) for OSL; return ``(path, layout)``.

    ``grid`` 'DISPLACE' | 'TEXELS' (:func:`addon.core.exact.make_grid`); an
    existing file with the same pixels and layout is reused, never replaced.
    """
    g = ex.make_grid(grid, np.asarray(height, dtype=np.float64), cells, wrap)
    image, layout = ex.pack_pyramid(g)
    digest = hashlib.sha1(image.tobytes() + json.dumps(layout, sort_keys=True).encode()).hexdigest()[:16]
    folder = folder or osl.user_folder()
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, f"exact-pyramid-{digest}.exr")
    if not os.path.isfile(path):
        write_image(path, image, bits=32, overwrite=False)
    return path, layout


def add_exact_script_node(tree, pyramid_path, layout, *, uv_socket=None, height_scale=0.05, midlevel=1.0,
                          max_iterations=512, tangent_source="ATTRIBUTE", uv_map="", scene=None):
    """Add a compiled ``bumpkit_exact`` Script node to ``tree`` and wire its inputs.

    pyramid_path, layout : from :func:`pyramid_file`; other parameters as
    :func:`addon.blender.osl.add_parallax_script_node`. Returns the node.
    """
    if tangent_source not in ("ATTRIBUTE", "DERIVATIVES"):
        raise BumpKitError(f"unknown tangent source {tangent_source!r} for OSL; expected ATTRIBUTE or DERIVATIVES")
    path = os.path.abspath(bpy.path.abspath(os.fspath(pyramid_path)))
    if not os.path.isfile(path):
        # OSL's texture() would silently read zeros from a missing file.
        raise BumpKitError(f"{path}: no such pyramid file for the OSL shader")
    if int(max_iterations) < 1:
        raise BumpKitError(f"max_iterations must be at least 1, got {max_iterations}")
    if scene is not None:
        osl.enable_osl(scene)
    node = tree.nodes.new("ShaderNodeScript")
    node.name = node.label = "BumpKit OSL EXACT"
    node.mode = "INTERNAL"
    node.script = osl.ensure_text(EXACT_SHADER)
    osl.compile_script_node(node)
    inputs = node.inputs
    inputs["Pyramid File"].default_value = path
    inputs["Height Scale"].default_value = float(height_scale)
    inputs["Midlevel"].default_value = float(midlevel)
    inputs["Wrap"].default_value = osl.WRAP_CODES[layout["wrap"]]
    inputs["Vertex Cols"].default_value = int(layout["vertex_cols"])
    inputs["Vertex Rows"].default_value = int(layout["vertex_rows"])
    inputs["Cells X"].default_value = int(layout["cells"][0])
    inputs["Cells Y"].default_value = int(layout["cells"][1])
    inputs["Levels"].default_value = int(layout["levels"])
    inputs["Per U"].default_value = float(layout["per_uv"][0])
    inputs["Per V"].default_value = float(layout["per_uv"][1])
    inputs["Offset X"].default_value = float(layout["offset"][0])
    inputs["Offset Y"].default_value = float(layout["offset"][1])
    inputs["Max Iterations"].default_value = int(max_iterations)
    inputs["Use Derivatives"].default_value = 1 if tangent_source == "DERIVATIVES" else 0
    osl.link_frame_inputs(tree, node, uv_socket, uv_map, tangent_source)
    return node
