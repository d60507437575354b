# SPDX-License-Identifier: GPL-3.0-or-later
"""DISPLACE_ADAPTIVE: real geometry the way a Cycles user makes it.

A Simple Subdivision Surface modifier with Cycles' adaptive subdivision (the
dicing rate in pixels) and material displacement of the height (Displacement
Only, object space, Scale H, Midlevel m). Blender's version differences (the
settings on the modifier in 5.0, on the object plus the Experimental feature
set in 4.x) are in :func:`addon.blender.compat.adaptive_subdivision`.
"""

from ..spec import March, NormalSource, Shadow
from . import compat, materials


ADAPTIVE_MODIFIER = "BumpKit Adaptive Subdivision"


def add_material_displacement(mat, obj, height_image, *, height_scale, midlevel, wrap="REPEAT"):
    """Material displacement of ``mat``: (h(uv) - m) * H along the normal, object units
    (Displacement node, space OBJECT), method Displacement Only. Returns the Displacement node."""
    tree = mat.node_tree
    out = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.is_active_output)
    uv = tree.nodes.new("ShaderNodeUVMap")
    uv.uv_map = materials.uv_name(obj.data)
    tex = tree.nodes.new("ShaderNodeTexImage")
    tex.image = height_image
    tex.interpolation = "Linear"
    tex.extension = "EXTEND" if wrap == "CLAMP" else "REPEAT"
    tree.links.new(uv.outputs["UV"], tex.inputs["Vector"])
    disp = tree.nodes.new("ShaderNodeDisplacement")
    disp.space = "OBJECT"
    disp.inputs["Midlevel"].default_value = float(midlevel)
    disp.inputs["Scale"].default_value = float(height_scale)
    tree.links.new(tex.outputs["Color"], disp.inputs["Height"])
    tree.links.new(disp.outputs["Displacement"], out.inputs["Displacement"])
    mat.displacement_method = "DISPLACEMENT"
    return disp


def build_adaptive(obj, spec):
    """DISPLACE_ADAPTIVE: ``obj`` itself displaced by its material, diced by Cycles' adaptive
    subdivision (a SIMPLE Subdivision Surface, last in the stack, at ``spec.dicing_rate`` pixels).

    Cycles only: Eevee neither dices adaptively nor displaces by material the same way. Where
    Blender marks adaptive subdivision experimental (4.x), the object's scenes are switched to
    Cycles' Experimental feature set; their names are in ``material["bumpkit_experimental_scenes"]``.
    """
    flat = spec.with_(technique="FLAT", name=materials.material_name(spec), march=March(), shadow=Shadow(), normal=NormalSource())
    mat = materials.build_material(obj, flat)
    add_material_displacement(mat, obj, spec.height_image, height_scale=spec.height_scale,
                              midlevel=spec.midlevel, wrap=spec.wrap)
    mod = obj.modifiers.get(ADAPTIVE_MODIFIER)
    if mod is None or mod.type != "SUBSURF":
        mod = obj.modifiers.new(ADAPTIVE_MODIFIER, "SUBSURF")
    mod.subdivision_type = "SIMPLE"
    compat.subsurf_keep_uvs(mod)
    # Cycles dices adaptively only the last modifier of the stack.
    obj.modifiers.move(list(obj.modifiers).index(mod), len(obj.modifiers) - 1)
    switched = compat.adaptive_subdivision(obj, mod, spec.dicing_rate)
    materials.record(mat, spec)
    mat["bumpkit_dicing_rate"] = float(spec.dicing_rate)
    mat["bumpkit_experimental_scenes"] = switched
    return mat
