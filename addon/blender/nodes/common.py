# SPDX-License-Identifier: GPL-3.0-or-later
"""What every node-group builder shares: socket arithmetic, get-or-create, names, normals.

``TreeBuilder`` wraps a node tree so that arithmetic reads like the formula it
implements: every operand is either an output socket or a constant, and each
operation returns the output socket of the node it made.

Versioning: a group carries ``group["bumpkit_revision"]``; ``get_or_create``
rebuilds a group whose revision is older than the builder's.
"""

import bpy

from ...core.constants import MAX_NAME_BYTES
from .. import compat

REVISION_KEY = "bumpkit_revision"
REPEAT_ZONES = compat.REPEAT_ZONES

_SOCKET_TYPES = {
    "FLOAT": "NodeSocketFloat",
    "VECTOR": "NodeSocketVector",
    "COLOR": "NodeSocketColor",
    "INT": "NodeSocketInt",
    "BOOLEAN": "NodeSocketBool",
    "SHADER": "NodeSocketShader",
}


def get_or_create(name, revision, build, tree_type="ShaderNodeTree"):
    """The node group ``name``, built by ``build(group)`` if missing or older.

    An older revision is cleared and rebuilt in place, so materials that use
    it pick up the new version.
    """
    group = bpy.data.node_groups.get(name)
    if group is not None and group.get(REVISION_KEY, -1) >= revision:
        return group
    if group is None:
        group = bpy.data.node_groups.new(name, tree_type)
    else:
        group.nodes.clear()
        group.interface.clear()
    build(group)
    group[REVISION_KEY] = revision
    return group


def add_socket(group, name, in_out, kind, default=None, min_value=None, max_value=None, description=""):
    """Add an interface socket (kind: FLOAT, VECTOR, COLOR, INT, BOOLEAN, SHADER)."""
    sock = group.interface.new_socket(name=name, in_out=in_out, socket_type=_SOCKET_TYPES[kind])
    if default is not None and hasattr(sock, "default_value"):
        sock.default_value = default
    if min_value is not None and hasattr(sock, "min_value"):
        sock.min_value = min_value
    if max_value is not None and hasattr(sock, "max_value"):
        sock.max_value = max_value
    if description:
        sock.description = description
    return sock


def group_sockets(group):
    """``(inputs, outputs)``: the interface socket names of a group, in order."""
    ins, outs = [], []
    for item in group.interface.items_tree:
        if item.item_type != "SOCKET":
            continue
        (ins if item.in_out == "INPUT" else outs).append(item.name)
    return ins, outs


class TreeBuilder:
    """Builds nodes into ``tree`` with constants or sockets as operands."""

    def __init__(self, tree):
        self.tree = tree
        self.nodes = tree.nodes
        self.links = tree.links
        self._column = 0
        self._row = 0

    # -- placement and wiring -------------------------------------------
    def node(self, bl_idname, label=None, **props):
        node = self.nodes.new(bl_idname)
        for key, value in props.items():
            setattr(node, key, value)
        if label:
            node.label = label
        node.location = (self._column * 200.0, -self._row * 180.0)
        self._row += 1
        if self._row >= 12:
            self._row = 0
            self._column += 1
        return node

    def next_column(self):
        self._column += 1
        self._row = 0

    def set_input(self, socket, value):
        """Link ``value`` into ``socket`` if it is a socket, else set the default."""
        if value is None:
            return
        if isinstance(value, bpy.types.NodeSocket):
            self.links.new(value, socket)
        else:
            if getattr(socket, "type", "") == "VECTOR" and isinstance(value, (int, float)):
                value = (value, value, value)
            socket.default_value = value

    def link(self, from_socket, to_socket):
        return self.links.new(from_socket, to_socket)

    def repeat_zone(self, items, iterations):
        """A shader repeat zone (Blender 5.0+) carrying ``items`` ((name, 'FLOAT' | 'VECTOR') pairs),
        run ``iterations`` times (a socket or a constant). Returns (repeat input, repeat output)."""
        rin = self.node("GeometryNodeRepeatInput")
        rout = self.node("GeometryNodeRepeatOutput")
        rin.pair_with_output(rout)
        rout.repeat_items.clear()
        for name, kind in items:
            rout.repeat_items.new(kind, name)
        self.set_input(rin.inputs["Iterations"], iterations)
        return rin, rout

    # -- arithmetic -----------------------------------------------------
    def math(self, operation, a, b=None, c=None, clamp=False):
        """Scalar Math node; returns its output socket."""
        n = self.node("ShaderNodeMath", operation=operation, use_clamp=clamp)
        for i, v in enumerate((a, b, c)):
            self.set_input(n.inputs[i], v)
        return n.outputs[0]

    def add(self, a, b):
        return self.math("ADD", a, b)

    def sub(self, a, b):
        return self.math("SUBTRACT", a, b)

    def mul(self, a, b):
        return self.math("MULTIPLY", a, b)

    def div(self, a, b):
        return self.math("DIVIDE", a, b)

    def madd(self, a, b, c):
        """a * b + c."""
        return self.math("MULTIPLY_ADD", a, b, c)

    def vmath(self, operation, a, b=None, c=None, scale=None):
        """Vector Math node; returns 'Value' for DOT_PRODUCT/LENGTH/DISTANCE, else 'Vector'."""
        n = self.node("ShaderNodeVectorMath", operation=operation)
        for i, v in enumerate((a, b, c)):
            self.set_input(n.inputs[i], v)
        if scale is not None:
            self.set_input(n.inputs["Scale"], scale)
        if operation in ("DOT_PRODUCT", "LENGTH", "DISTANCE"):
            return n.outputs["Value"]
        return n.outputs["Vector"]

    def vadd(self, a, b):
        return self.vmath("ADD", a, b)

    def vsub(self, a, b):
        return self.vmath("SUBTRACT", a, b)

    def vscale(self, v, s):
        return self.vmath("SCALE", v, scale=s)

    def dot(self, a, b):
        return self.vmath("DOT_PRODUCT", a, b)

    def cross(self, a, b):
        return self.vmath("CROSS_PRODUCT", a, b)

    def normalize(self, v):
        return self.vmath("NORMALIZE", v)

    def combine(self, x=0.0, y=0.0, z=0.0):
        n = self.node("ShaderNodeCombineXYZ")
        for i, v in enumerate((x, y, z)):
            self.set_input(n.inputs[i], v)
        return n.outputs[0]

    def separate(self, v):
        n = self.node("ShaderNodeSeparateXYZ")
        self.set_input(n.inputs[0], v)
        return n.outputs[0], n.outputs[1], n.outputs[2]

    def _mix(self, data_type, factor, a, b):
        # The Mix node's sockets per data type: FLOAT uses inputs 2, 3 / output 0,
        # VECTOR inputs 4, 5 / output 1.
        first, out = {"FLOAT": (2, 0), "VECTOR": (4, 1)}[data_type]
        n = self.node("ShaderNodeMix", data_type=data_type, clamp_factor=False)
        self.set_input(n.inputs["Factor"], factor)
        self.set_input(n.inputs[first], a)
        self.set_input(n.inputs[first + 1], b)
        return n.outputs[out]

    def mix_float(self, factor, a, b):
        """(1 - factor) * a + factor * b, as a Mix node (FLOAT)."""
        return self._mix("FLOAT", factor, a, b)

    def mix_vector(self, factor, a, b):
        """(1 - factor) * a + factor * b for vectors (scalar factor)."""
        return self._mix("VECTOR", factor, a, b)


def fit_name(name, limit=MAX_NAME_BYTES):
    """``name``, or for one longer than ``limit`` UTF-8 bytes a stable short form.

    The short form keeps the start (cut on a character boundary) and appends
    ``~`` and 8 hex digits of the full name's SHA-1, so distinct long names
    stay distinct and a get-or-create lookup finds the same group again.
    """
    raw = name.encode("utf-8")
    if len(raw) <= limit:
        return name
    import hashlib

    digest = hashlib.sha1(raw).hexdigest()[:8]
    head = raw[:limit - 9].decode("utf-8", "ignore")
    return f"{head}~{digest}"


# ---------------------------------------------------------------------------
# object <-> world for normals, the same in Cycles and Eevee
# ---------------------------------------------------------------------------
# The Vector Transform node of type NORMAL differs between the engines
# (measured, bpy 5.0.1): Cycles applies the inverse transpose, Eevee applies
# the matrix itself (object -> world: normalize(M n)), which is wrong on
# non-uniformly scaled objects. Type VECTOR gives M's columns in both, and the
# normal transforms are built from them by hand.
def object_columns(b):
    """The object matrix's columns c1, c2, c3 (object axes in world space)."""
    cols = []
    for axis in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)):
        xf = b.node("ShaderNodeVectorTransform", label="object -> world (vector)",
                    vector_type="VECTOR", convert_from="OBJECT", convert_to="WORLD")
        xf.inputs["Vector"].default_value = axis
        cols.append(xf.outputs["Vector"])
    return tuple(cols)


def object_to_world_normal(b, n_obj, cols=None):
    """``normalize(M^-T n_obj)``: M^-T = sign(det M) [c2 x c3, c3 x c1, c1 x c2] / |det M| (cofactors)."""
    c1, c2, c3 = cols or object_columns(b)
    r1, r2, r3 = b.cross(c2, c3), b.cross(c3, c1), b.cross(c1, c2)
    x, y, z = b.separate(n_obj)
    n = b.vadd(b.vadd(b.vscale(r1, x), b.vscale(r2, y)), b.vscale(r3, z))
    det_sign = b.math("SIGN", b.dot(c1, r1))
    return b.normalize(b.vscale(n, det_sign))


def world_to_object_normal(b, n_world, cols=None):
    """``normalize(M^T n_world)``: the object-space normal of a world-space one."""
    c1, c2, c3 = cols or object_columns(b)
    return b.normalize(b.combine(b.dot(c1, n_world), b.dot(c2, n_world), b.dot(c3, n_world)))
