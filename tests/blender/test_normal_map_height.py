# SPDX-License-Identifier: GPL-3.0-or-later
"""The Normal Map groups' Height output: a hybrid map's height for both layouts.

An alpha hybrid (written as a float EXR with unassociated alpha, loaded Channel Packed) keeps
the height in A, which reaches the group through its Alpha input; a blue hybrid keeps it in B
(Hybrid Blue = 1). The rendered Height must be the file's own numbers, texel for texel.
"""

import bpy
import numpy as np
import pytest

import test_normal_map_group as nm

from addon.blender.images import load_image
from addon.blender.nodes.normal_map import ensure_normal_map_group
from addon.io.imageio import write_image


def _plane():
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    return bpy.context.active_object


@pytest.mark.parametrize("engine", nm.ENGINES)
@pytest.mark.parametrize("layout", ["alpha", "blue"])
def test_height_output_of_hybrids(clean_blender, tmp_path, engine, layout):
    nm._scene(engine)
    n = nm.RES
    rng = np.random.default_rng(4)
    h = rng.random((n, n)).astype(np.float32)
    px = np.empty((n, n, 4), np.float32)
    px[..., :3] = (0.5, 0.5, 1.0)
    px[..., 3] = 1.0
    px[..., 3 if layout == "alpha" else 2] = h
    path = tmp_path / f"{layout}.exr"
    write_image(str(path), px, bits=32, overwrite=True, unassociated_alpha=True)
    img = load_image(str(path), alpha_mode="CHANNEL_PACKED" if layout == "alpha" else None, check_existing=False)
    img.use_half_precision = False

    def build(tree):
        tex = nm._image_node(tree, img)
        node = tree.nodes.new("ShaderNodeGroup")
        node.node_tree = ensure_normal_map_group("TANGENT")
        tree.links.new(tex.outputs["Color"], node.inputs["Color"])
        tree.links.new(tex.outputs["Alpha"], node.inputs["Alpha"])
        node.inputs["Hybrid Blue"].default_value = 1.0 if layout == "blue" else 0.0
        comb = tree.nodes.new("ShaderNodeCombineXYZ")
        for i in range(3):
            tree.links.new(node.outputs["Height"], comb.inputs[i])
        return comb.outputs[0], 1.0, 0.0

    obj = _plane()
    nm._assign(obj, nm._emission_material("h", build))
    out = nm._render(tmp_path / "out.exr")
    mask = nm._opaque(out)
    assert mask.sum() > 0.5 * n * n
    # the orthographic camera frames the 2 x 2 plane over 2.4 units: pixel centres -> texels
    # (the render's rows come bottom-up, as Blender stores pixels)
    ys, xs = np.nonzero(mask)
    u = ((xs + 0.5) / n - 0.5) * 2.4 / 2.0 + 0.5
    v = ((ys + 0.5) / n - 0.5) * 2.4 / 2.0 + 0.5
    inside = (u > 0.01) & (u < 0.99) & (v > 0.01) & (v < 0.99)
    # pixel centres within a tenth of a texel of a texel border could read either texel: left out
    for c in (u * n, v * n):
        inside &= np.abs(c - np.round(c)) > 0.1
    texel = h[(n - 1 - np.floor(v * n).astype(int))[inside], np.floor(u * n).astype(int)[inside]]
    got = out[ys[inside], xs[inside], 0]
    close = np.abs(got - texel) < (1e-5 if engine == "CYCLES" else 2e-3)
    assert inside.sum() > 300
    assert close.mean() > 0.99, (engine, layout, np.median(np.abs(got - texel)))
