# SPDX-License-Identifier: GPL-3.0-or-later
"""What a material's shading takes from its spec beyond the family builders of ``materials``.

:func:`hybrid_height_image`: the height of a hybrid map as a plain float image,
for the techniques that read a plain height image; :func:`bumpkit_normal_map_node`:
BumpKit's Normal Map group on the stored frames with the map's Baked Size (the
NORMAL_MAP technique with ``tangent_source='ATTRIBUTE'``).
"""

import bpy

from ..core.constants import BITANGENT_ATTR, TANGENT_ATTR
from ..core.errors import BumpKitError, MeshError
from . import materials
from .images import BAKED_PROP, array_to_image, height_of_image
from .nodes import normal_map


def hybrid_height_image(hybrid_image, channel):
    """The height of a hybrid map (``channel`` 'A' or 'B'; None: the default height, the Rec.709
    luminance of RGB with the alpha left out) as its own float image (reused when present).

    For the techniques that read a plain height image (FLAT, BUMP, NORMAL_MAP's
    bake, the Displace modifier, whose image texture knows no channel and reads an
    alpha channel into its intensity): the marching groups read the hybrid's channel directly.
    """
    name = f"{hybrid_image.name} height" + ("" if channel is None else f" {channel}")
    existing = bpy.data.images.get(name)
    if existing is not None and existing.get(BAKED_PROP) == f"{hybrid_image.name} {channel}":
        return existing
    if existing is not None:
        raise BumpKitError(f"image {name!r} exists and is not BumpKit's height of {hybrid_image.name!r}; rename it")
    height, _ = height_of_image(hybrid_image, channel=channel)
    img = array_to_image(name, height, float_buffer=True)
    img[BAKED_PROP] = f"{hybrid_image.name} {channel}"
    return img


def bumpkit_normal_map_node(m, mesh, nimg, size):
    """BumpKit's Normal Map group on the stored frames (unit vectors: the tangent-space group, else
    the texture-space one), its Baked Size the map's recorded physical bake (``size`` for a map
    baked here), so that the map shades like the Displace modifier at any UV and object scale."""
    lengths = materials.attribute_lengths(mesh)
    if lengths is None:
        raise MeshError(f"mesh '{mesh.name}' has no '{TANGENT_ATTR}' / '{BITANGENT_ATTR}' corner attributes: "
                        "run BumpKit > Compute Tangents first, or use the MikkTSpace tangent source")
    unit = abs(lengths[0] - 1.0) < 1e-3 and abs(lengths[1] - 1.0) < 1e-3
    node = materials.group_node(m, normal_map.ensure_normal_map_group("TANGENT" if unit else "TEXTURE"))
    node.location = (0, -200)
    node.label = "BumpKit NORMAL_MAP"
    baked = normal_map.baked_size(nimg) if size is None else size
    node.inputs["Baked Size"].default_value = tuple(baked)
    m.mat["bumpkit_baked_size"] = tuple(baked)
    return node
