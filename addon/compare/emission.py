# SPDX-License-Identifier: GPL-3.0-or-later
"""``--shading emission``: a comparison material rewired to show its shifted UV's colour alone."""

from ..core.errors import BumpKitError


def emission_only(mat):
    """Rewire ``mat`` so that its surface is an Emission of the Principled BSDF's base colour.

    The base colour keeps whatever drives it (the technique's shifted UV);
    the shadow factor multiplied into it stays, lighting goes. Displacement
    and a clamped silhouette's transparency stay connected. Cycles' emission
    sampling is set to NONE: an emissive surface is not sampled as a light
    (there is nothing left to light; sampling it would cost time and memory
    that no technique needs).
    """
    tree = mat.node_tree
    outs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"]
    fallback = next((n for n in tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled"), None)
    if not outs or fallback is None:
        raise BumpKitError(f"material {mat.name!r} has no Principled BSDF to turn into emission")
    emit = None
    for out in outs:
        # Each output (one per engine in the marched materials) keeps its own base colour.
        bsdf = _upstream_principled(out) or fallback
        emit = tree.nodes.new("ShaderNodeEmission")
        emit.inputs["Strength"].default_value = 1.0
        base = bsdf.inputs["Base Color"]
        if base.is_linked:
            tree.links.new(base.links[0].from_socket, emit.inputs["Color"])
        else:
            emit.inputs["Color"].default_value = base.default_value
        # Replace the BSDF where it enters the output (or the clamp's mix with transparency).
        target = out.inputs["Surface"]
        for link in list(bsdf.outputs["BSDF"].links):
            if link.to_node.bl_idname == "ShaderNodeMixShader" or link.to_node == out:
                target = link.to_socket
        tree.links.new(emit.outputs["Emission"], target)
    mat.cycles.emission_sampling = "NONE"
    return emit


def _upstream_principled(out):
    """The Principled BSDF that feeds ``out``'s Surface, through mix shaders; None if none."""
    todo = [link.from_node for link in out.inputs["Surface"].links]
    while todo:
        node = todo.pop()
        if node.bl_idname == "ShaderNodeBsdfPrincipled":
            return node
        todo.extend(link.from_node for sock in node.inputs for link in sock.links
                    if sock.type == "SHADER")
    return None
