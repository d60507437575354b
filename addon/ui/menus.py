# SPDX-License-Identifier: GPL-3.0-or-later
"""Add > BumpKit in the Shader Editor: BumpKit's node groups for hand-built materials.

Each entry is ``bumpkit.add_node_group`` with a ``kind`` (the technique rows
with ``add_menu`` in ``addon/techniques.py``, the texture-space Normal Map
group and the texture-space lighting group): it gets the group from its builder (the row's ``node_builder``), which reuses a group of the same name and rebuilds
one whose revision is older than the builder's (``nodes.common.get_or_create``),
then adds a Group node for it at the cursor and selects it. The parallax family
and PPDM build one group per height image (shader groups have no image
sockets), so for those the operator asks for the height image; the BumpKit
panel's height image is the default. Below the builders, the menu lists the
BumpKit groups already in the file, to add another node of one of them.
"""

import bpy
from bpy.props import EnumProperty, StringProperty

from .. import techniques
from ..blender.nodes import cone, exact, normal_map, parallax, ppdm, texture_lighting
from ..core.constants import NAME_PREFIX
from ..core.errors import BumpKitError
from ..io import distance_maps
from ..spec import March, MaterialSpec

# (kind, label, needs a height image, description): one entry per technique row offered in the
# Add menu (the marching ones are built per height image), then the texture-space variant of the
# Normal Map group (a group of the NORMAL_MAP row, not a technique of its own).
KINDS = tuple((t.id, t.label, t.marches, t.description) for t in techniques.select(add_menu=True)) + (
    ("NORMAL_MAP_TEXTURE", "Normal Map (Texture Space)", False,
     "Decodes a normal map with BumpKit's texture-space (non-orthonormal) S and T attributes"),
    ("TEXTURE_LIGHTING", "Texture-Space Lighting", False,
     "Diffuse and specular of a normal map lit in texture coordinates (the lecture's M_vt or the exact inverse)"),
)
_KIND_ITEMS = tuple((k, label, desc) for k, label, _img, desc in KINDS) + (
    ("EXISTING", "Existing Group", "Another node of a BumpKit group already in this file"),)
_NEEDS_IMAGE = {k for k, _l, img, _d in KINDS if img}
GROUP_PREFIX = NAME_PREFIX


def build_group(kind, height_image=None):
    """The node group for ``kind`` (reused or upgraded by its builder). Raises BumpKitError.

    Marching groups get the builders' defaults (LINEAR height reads; 16 steps for the
    distance family), as a hand-built material starts from.
    """
    if kind in _NEEDS_IMAGE and height_image is None:
        raise BumpKitError(f"{kind} groups are built per height image: choose one")
    if kind in ("NORMAL_MAP", "NORMAL_MAP_TEXTURE"):
        return normal_map.ensure_normal_map_group(space="TEXTURE" if kind == "NORMAL_MAP_TEXTURE" else "TANGENT")
    if kind == "TEXTURE_LIGHTING":
        return texture_lighting.ensure_texture_lighting_group()
    if kind not in _NEEDS_IMAGE:
        raise BumpKitError(f"unknown node group kind {kind!r}")
    row = techniques.get(kind)
    steps = 16 if row.family == techniques.DISTANCE else 32
    spec = MaterialSpec(kind, height_image, march=March(steps=steps, sampling="LINEAR"))
    try:
        if row.family == techniques.PARALLAX:
            return parallax.ensure_parallax_group(spec)
        if row.needs_exact_cells:
            cells, layout = distance_maps.ensure_exact_cells(height_image)
            return exact.ensure_exact_group(spec, cells, layout)
        if row.needs_distance_map:
            atlas, layout = distance_maps.ensure_distance_atlas(height_image)
            return ppdm.ensure_ppdm_group(spec, atlas, layout)
        cone_map, layout = distance_maps.ensure_cone_map(height_image)
        return cone.ensure_cone_group(spec, cone_map, layout)
    except ValueError as exc:
        raise BumpKitError(str(exc)) from exc


def _target_tree(context, material_name):
    if material_name:
        mat = bpy.data.materials.get(material_name)
        if mat is None or mat.node_tree is None:
            raise BumpKitError(f"no node-based material named {material_name!r}")
        return mat.node_tree
    space = context.space_data
    tree = getattr(space, "edit_tree", None) if space is not None else None
    if tree is None or getattr(space, "tree_type", "") != "ShaderNodeTree":
        raise BumpKitError("open a shader node tree in the Shader Editor first")
    return tree


class BUMPKIT_OT_add_node_group(bpy.types.Operator):
    """Add a BumpKit node group (built once, then reused and upgraded by version)"""

    bl_idname = "bumpkit.add_node_group"
    bl_label = "Add BumpKit Node Group"
    bl_options = {"REGISTER", "UNDO"}

    kind: EnumProperty(name="Group", items=_KIND_ITEMS, default="POM")
    height_image: StringProperty(name="Height Image", description="Height map the group samples")
    group_name: StringProperty(name="Group Name", description="For an existing group: its name")
    material: StringProperty(name="Material", options={"SKIP_SAVE"},
                             description="Add to this material's tree instead of the editor's (scripts)")

    @classmethod
    def description(cls, context, properties):
        for k, _label, _img, desc in KINDS:
            if k == properties.kind:
                return desc + (" (asks for the height image)" if k in _NEEDS_IMAGE else "")
        return cls.__doc__

    def invoke(self, context, event):
        if self.kind in _NEEDS_IMAGE:
            settings = getattr(context.scene, "bumpkit", None)
            if not self.height_image and settings is not None and settings.height_image is not None:
                self.height_image = settings.height_image.name
            return context.window_manager.invoke_props_dialog(self)
        return self.execute(context)

    def draw(self, context):
        self.layout.prop_search(self, "height_image", bpy.data, "images")

    def execute(self, context):
        try:
            tree = _target_tree(context, self.material)
            if self.kind == "EXISTING":
                group = bpy.data.node_groups.get(self.group_name)
                if group is None or group.bl_idname != "ShaderNodeTree":
                    raise BumpKitError(f"no shader node group named {self.group_name!r}")
            else:
                image = None
                if self.kind in _NEEDS_IMAGE:
                    image = bpy.data.images.get(self.height_image)
                    if image is None:
                        raise BumpKitError(f"no image named {self.height_image!r}: choose the height image"
                                           if self.height_image else "choose the height image")
                    from ..blender.images import set_non_color
                    set_non_color(image)
                group = build_group(self.kind, image)
        except BumpKitError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        for node in tree.nodes:
            node.select = False
        node = tree.nodes.new("ShaderNodeGroup")
        node.node_tree = group
        node.select = True
        tree.nodes.active = node
        space = context.space_data
        if space is not None and getattr(space, "cursor_location", None) is not None and not self.material:
            node.location = space.cursor_location
        self.report({"INFO"}, f"added {group.name}")
        return {"FINISHED"}


def bumpkit_groups():
    """The BumpKit shader groups in this file that an artist uses directly (not the inner steps)."""
    out = []
    for g in bpy.data.node_groups:
        if g.bl_idname != "ShaderNodeTree" or not g.name.startswith(GROUP_PREFIX):
            continue
        technique = g.get("bumpkit_technique")
        if technique is not None or "Normal Map" in g.name or "PPDM" in g.name or g.name == texture_lighting.GROUP:
            out.append(g)
    return sorted(out, key=lambda g: g.name)


class NODE_MT_bumpkit_add(bpy.types.Menu):
    bl_idname = "NODE_MT_bumpkit_add"
    bl_label = "BumpKit"

    def draw(self, context):
        layout = self.layout
        layout.operator_context = "INVOKE_DEFAULT"
        for kind, label, _img, _desc in KINDS:
            layout.operator(BUMPKIT_OT_add_node_group.bl_idname, text=label).kind = kind
        groups = bumpkit_groups()
        if groups:
            layout.separator()
            layout.label(text="In This File")
            for g in groups:
                op = layout.operator(BUMPKIT_OT_add_node_group.bl_idname, text=g.name, icon="NODETREE")
                op.kind = "EXISTING"
                op.group_name = g.name


def draw_add_menu(self, context):
    space = context.space_data
    if space is None or getattr(space, "tree_type", "") != "ShaderNodeTree":
        return
    self.layout.separator()
    self.layout.menu(NODE_MT_bumpkit_add.bl_idname, icon="MOD_DISPLACE")


classes = (BUMPKIT_OT_add_node_group, NODE_MT_bumpkit_add)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.NODE_MT_add.append(draw_add_menu)


def unregister():
    bpy.types.NODE_MT_add.remove(draw_add_menu)
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
