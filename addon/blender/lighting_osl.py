# SPDX-License-Identifier: GPL-3.0-or-later
"""The texture-space lighting OSL Script node (Cycles only, CPU or OptiX).

The shader is ``shaders/bumpkit_texture_lighting.osl``; its sockets have the
names of the node group of :mod:`addon.blender.nodes.texture_lighting`
("Color", "Strength", "Hybrid Blue", "Baked Size", "Light Direction",
"Shininess", "Exact"; outputs "Diffuse", "Specular") plus "Tangent" and
"Bitangent", which :func:`add_texture_lighting_script_node` links from
BumpKit's texture-space corner attributes.
"""

from ..core.errors import BumpKitError
from . import osl

SHADER = "bumpkit_texture_lighting.osl"


def add_texture_lighting_script_node(tree, *, light_direction=(0.0, 0.0, 1.0), shininess=32.0, exact=True,
                                     strength=1.0, baked_size=(0.0, 0.0, 0.0), scene=None):
    """Add a compiled ``bumpkit_texture_lighting`` Script node to ``tree``.

    Its Tangent / Bitangent come from Attribute nodes (``bumpkit_tangent`` /
    ``bumpkit_bitangent``, TEXTURE space); link the map's colour into its
    "Color" input. ``scene``: if given, switched to Cycles with OSL.

    Returns the bpy.types.ShaderNodeScript.
    """
    if len(tuple(light_direction)) != 3 or len(tuple(baked_size)) != 3:
        raise BumpKitError("light_direction and baked_size need three components each")
    if scene is not None:
        osl.enable_osl(scene)
    node = tree.nodes.new("ShaderNodeScript")
    node.name = node.label = "BumpKit OSL Texture-Space Lighting"
    node.mode = "INTERNAL"
    node.script = osl.ensure_text(SHADER)
    osl.compile_script_node(node)
    inputs = node.inputs
    inputs["Light Direction"].default_value = tuple(light_direction)
    inputs["Shininess"].default_value = float(shininess)
    inputs["Exact"].default_value = 1.0 if exact else 0.0
    inputs["Strength"].default_value = float(strength)
    inputs["Baked Size"].default_value = tuple(baked_size)
    x, y = node.location
    for i, (name, socket) in enumerate((("bumpkit_tangent", "Tangent"), ("bumpkit_bitangent", "Bitangent"))):
        attr = tree.nodes.new("ShaderNodeAttribute")
        attr.attribute_type = "GEOMETRY"
        attr.attribute_name = name
        attr.location = (x - 400, y - 150 * (i + 1))
        tree.links.new(attr.outputs["Vector"], inputs[socket])
    return node

