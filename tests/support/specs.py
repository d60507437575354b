# SPDX-License-Identifier: GPL-3.0-or-later
"""Material specs for the tests and benchmarks, from the flat option names they read best with.

``spec("POM", img, steps=8, shadow="HARD")`` is
``MaterialSpec("POM", img, march=March(steps=8), shadow=Shadow("HARD"))``. Every
option is named (no keyword sink); ``None`` keeps the spec's default.
``group_spec`` starts from the node-group builders' own defaults (LINEAR height
reads; 16 steps for PPDM and CONE), as the group tests did before the spec.
"""

from addon import techniques
from addon.spec import March, MaterialSpec, NormalSource, Shadow


def spec(technique, height_image, *, height_scale=0.05, midlevel=1.0, color_image=None, wrap="REPEAT",
         steps=32, min_steps=8, refine_steps=6, sampling="EXACT", use_osl=False, loop=None,
         shadow="NONE", shadow_steps=16, shadow_softness=0.1, light_direction=(0.0, 0.0, 1.0), light=None,
         normal_image=None, hybrid_image=None, hybrid_mode=None, tangent_source="MIKKTSPACE", uv_map="",
         name=None, assign=True):
    return MaterialSpec(
        technique, height_image, height_scale=height_scale, midlevel=midlevel, color_image=color_image, wrap=wrap,
        march=March(steps=steps, min_steps=min_steps, refine_steps=refine_steps, sampling=sampling,
                    engine="OSL" if use_osl else "NODES", loop=loop),
        shadow=Shadow(shadow, steps=shadow_steps, softness=shadow_softness, direction=tuple(light_direction),
                      light=light),
        normal=NormalSource(normal_image=normal_image, hybrid_image=hybrid_image, hybrid_channel=hybrid_mode,
                            tangent_source=tangent_source, uv_map=uv_map),
        name=name, assign=assign)


def group_spec(technique, height_image, *, steps=None, min_steps=8, refine_steps=6, sampling="LINEAR",
               loop=None, unrolled=None, wrap="REPEAT", shadow="NONE", shadow_steps=16, tangent_source="MIKKTSPACE",
               uv_map="", normal_source="HEIGHT", normal_image=None):
    """A spec as the group builders' old defaults; ``unrolled`` True/False is loop UNROLLED/REPEAT,
    ``normal_source`` NORMAL_MAP / HYBRID_ALPHA / HYBRID_BLUE with ``normal_image``."""
    if steps is None:
        steps = 16 if techniques.get(technique).family == techniques.DISTANCE else 32
    if unrolled is not None:
        loop = "UNROLLED" if unrolled else "REPEAT"
    normal = NormalSource(tangent_source=tangent_source, uv_map=uv_map)
    if normal_source == "NORMAL_MAP":
        normal = NormalSource(normal_image=normal_image, tangent_source=tangent_source, uv_map=uv_map)
    elif normal_source != "HEIGHT":
        normal = NormalSource(hybrid_image=normal_image, hybrid_channel=normal_source.split("_", 1)[1],
                              tangent_source=tangent_source, uv_map=uv_map)
    return MaterialSpec(technique, height_image, wrap=wrap,
                        march=March(steps=steps, min_steps=min_steps, refine_steps=refine_steps, sampling=sampling,
                                    loop=loop),
                        shadow=Shadow(shadow, steps=shadow_steps), normal=normal)


def break_technique(monkeypatch, technique, error):
    """Make ``addon.blender.materials.build_material`` raise ``error`` for ``technique`` (a spec id);
    every other technique builds as usual. Undone by ``monkeypatch`` after the test."""
    from addon.blender import materials

    real = materials.build_material

    def build(obj, spec):
        if spec.technique == technique:
            raise error
        return real(obj, spec)

    monkeypatch.setattr(materials, "build_material", build)


def group_material(group, inputs, name="BumpKit test"):
    """A new material holding one node of ``group`` fed by the active UV map, with the
    given input values; returns ``(material, node)`` (the render harness wires its output)."""
    import bpy

    mat = bpy.data.materials.new(name)
    nt = mat.node_tree
    nt.nodes.clear()
    uvn = nt.nodes.new("ShaderNodeUVMap")
    node = nt.nodes.new("ShaderNodeGroup")
    node.node_tree = group
    nt.links.new(uvn.outputs["UV"], node.inputs["UV"])
    for key, value in inputs.items():
        node.inputs[key].default_value = value
    return mat, node
