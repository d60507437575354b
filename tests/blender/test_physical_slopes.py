# SPDX-License-Identifier: GPL-3.0-or-later
"""A normal map baked for a physical height shades like the Displace modifier with it.

The mesh is a 3 x 1.5 plane whose UVs run over [0, 2] x [0, 0.5] (|S| = 1.5,
|T| = 3 object units per UV unit, neither square nor 1), rotated about z and
scaled non-uniformly in its plane, the map is 128 x 96
texels and baked with k = H / texel_size at a texel size that is not the
mesh's. The reference is Blender's own Displace modifier with strength H on a
dense copy of the plane, its smooth-shaded normals rendered as emission; the
normal-mapped plane goes through the tangent- and the texture-space Normal Map
groups with the Baked Size read from the baked image, in both engines.
"""

import bpy
import numpy as np
import pytest

from addon.blender import images
from addon.blender import mesh as mesh_glue
from addon.blender.nodes.normal_map import baked_size, ensure_normal_map_group
from addon.io import bake as io_bake

import test_normal_map_group as nm
from blender_scenes import render_bottom_up

SIZE = (3.0, 1.5)
UV_SCALE = (2.0, 0.5)
MAP = (128, 96)  # width, height in texels
H = 0.25
TEXEL = 0.004  # the baker's texel size: not this mesh's (0.0117 along s, 0.031 along t)
RES = (96, 48)
# Measured (bpy 5.0.1), degrees between the normals, both groups alike: Cycles median
# 0.026, 95th percentile 0.065; Eevee median 0.18, 95th percentile 0.41. Without the
# Baked Size: median 30.7 (tangent: k = H / 0.004 is far too steep for this mesh) and
# 15.2 (texture: slopes per UV unit taken as per texel-size unit).
MEDIAN_DEG = 0.5
P95_DEG = 1.5
UNFIXED_MIN_DEG = 1.5


def _height():
    w, h = MAP
    s = (np.arange(w) + 0.5) / w
    t = 1.0 - (np.arange(h) + 0.5) / h  # row 0 is the top, t = 1
    ss, tt = np.meshgrid(s, t)
    z = (0.5 + 0.22 * np.sin(2 * np.pi * ss) * np.cos(2 * np.pi * 2 * tt)
         + 0.18 * np.sin(2 * np.pi * (2 * ss + tt)))
    return z.astype(np.float32)


#: Object transform of both planes: the match must hold in world space too.
ROTATION_Z = 0.35
OBJECT_SCALE = (0.85, 1.25, 1.0)


def _plane(name, nx, ny):
    """The 3 x 1.5 grid plane with UVs (x / 3 + 1/2) * 2, (y / 1.5 + 1/2) * 0.5, rotated and scaled."""
    xs = np.linspace(-SIZE[0] / 2, SIZE[0] / 2, nx + 1)
    ys = np.linspace(-SIZE[1] / 2, SIZE[1] / 2, ny + 1)
    X, Y = np.meshgrid(xs, ys)
    pos = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    i = np.arange(nx)[None, :] + (nx + 1) * np.arange(ny)[:, None]
    quads = np.stack([i, i + 1, i + nx + 2, i + nx + 1], axis=-1).reshape(-1)
    uv = np.c_[(pos[quads, 0] / SIZE[0] + 0.5) * UV_SCALE[0], (pos[quads, 1] / SIZE[1] + 0.5) * UV_SCALE[1]]
    me = mesh_glue.new_mesh(name, pos, quads, np.full(nx * ny, 4), uvs=uv, smooth=True)
    obj = bpy.data.objects.new(name, me)
    obj.rotation_euler = (0.0, 0.0, ROTATION_Z)
    obj.scale = OBJECT_SCALE
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _scene(engine):
    scene = nm._scene(engine)
    scene.render.resolution_x, scene.render.resolution_y = RES
    scene.camera.data.ortho_scale = 3.0
    return scene


def _render(path):
    return render_bottom_up(path)


def _normal_material(name, normal_of):
    def build(tree):
        return normal_of(tree), 0.5, 0.5
    return nm._emission_material(name, build)


def _angles(a, b, margin=3):
    a = a[margin:-margin, margin:-margin]
    b = b[margin:-margin, margin:-margin]
    mask = (a[..., 3] > 0.999) & (b[..., 3] > 0.999)
    na = (a[mask][:, :3].astype(np.float64) - 0.5) / 0.5
    nb = (b[mask][:, :3].astype(np.float64) - 0.5) / 0.5
    na /= np.linalg.norm(na, axis=1, keepdims=True)
    nb /= np.linalg.norm(nb, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(na * nb, axis=1), -1, 1)))


def _bake_map():
    h = _height()
    rgba = np.concatenate([np.repeat(h[..., None], 3, axis=2), np.ones(h.shape + (1,), np.float32)], axis=2)
    height = images.array_to_image("height", rgba, float_buffer=True)
    result = bpy.ops.bumpkit.bake_normal_map(height_image=height.name, use_physical=True, height_scale=H,
                                             texel_size=TEXEL, bits="32", method="central")
    assert result == {"FINISHED"}
    return height, bpy.data.images["height_normal"]


def _displaced(height):
    obj = _plane("displaced", 2 * MAP[0] * 2, 2 * MAP[1] // 2)  # two vertices per texel each way
    tex = bpy.data.textures.new("height", "IMAGE")
    tex.image = height
    tex.extension = "REPEAT"
    tex.use_interpolation = True
    mod = obj.modifiers.new("displace", "DISPLACE")
    mod.texture = tex
    mod.texture_coords = "UV"
    mod.uv_layer = "UVMap"
    mod.direction = "NORMAL"
    mod.strength = H
    mod.mid_level = 0.5
    return obj


def test_metadata_records_the_physical_bake(clean_blender):
    _, normal = _bake_map()
    assert normal["bumpkit_height_scale"] == pytest.approx(H)
    assert normal["bumpkit_texel_size"] == pytest.approx(TEXEL)
    assert normal["bumpkit_strength"] == pytest.approx(H / TEXEL)
    assert normal["bumpkit_slope_unit"] == "texel"
    assert baked_size(normal) == pytest.approx((TEXEL * MAP[0], TEXEL * MAP[1], 0.0))
    obj = _plane("flat", 4, 2)
    mesh_glue.store_tangents(obj.data, "LENGYEL", "TANGENT")
    scale = np.empty(len(obj.data.loops) * 3, np.float32)
    obj.data.attributes[mesh_glue.UV_SCALE_ATTR].data.foreach_get("vector", scale)
    np.testing.assert_allclose(scale.reshape(-1, 3), np.tile([1.5, 3.0, 0.0], (len(obj.data.loops), 1)),
                               atol=1e-5)


def test_file_metadata_round_trip(clean_blender, tmp_path):
    from addon.io import imageio

    src = tmp_path / "h.exr"
    imageio.write_image(src, _height(), bits=32)
    out = tmp_path / "n.png"
    io_bake.bake_normal_file(src, out, height_scale=H, texel_size=TEXEL, bits=16)
    meta = imageio.read_image(out).metadata
    assert float(meta["bumpkit:height_scale"]) == pytest.approx(H)
    assert float(meta["bumpkit:texel_size"]) == pytest.approx(TEXEL)
    assert meta["bumpkit:slope_unit"] == "texel"
    found = io_bake.physical_from_metadata(meta, MAP, name=str(out))
    assert found[2] == pytest.approx((TEXEL * MAP[0], TEXEL * MAP[1]))
    # A map loaded from the file: its Baked Size comes from the header.
    loaded = bpy.data.images.load(str(out))
    assert baked_size(loaded) == pytest.approx((TEXEL * MAP[0], TEXEL * MAP[1], 0.0))
    plain = tmp_path / "p.png"
    io_bake.bake_normal_file(src, plain, strength=2.0)
    assert io_bake.physical_from_metadata(imageio.read_image(plain).metadata, MAP) is None
    assert baked_size(bpy.data.images.load(str(plain))) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("engine", nm.ENGINES)
def test_normal_map_groups_match_displace(clean_blender, tmp_path, engine):
    _scene(engine)
    height, normal = _bake_map()
    size = baked_size(normal)

    disp = _displaced(height)
    disp_mat = _normal_material("disp", lambda tree: tree.nodes.new("ShaderNodeNewGeometry").outputs["Normal"])
    nm._assign(disp, disp_mat)
    truth = _render(tmp_path / f"disp_{engine}.exr")
    disp.hide_render = True

    flat = _plane("flat", 4, 2)
    errors = {}
    for space in ("TANGENT", "TEXTURE"):
        mesh_glue.store_tangents(flat.data, "LENGYEL", space)
        for use_size in (True, False):
            def group(tree, space=space, use_size=use_size):
                node = tree.nodes.new("ShaderNodeGroup")
                node.node_tree = ensure_normal_map_group(space)
                tex = tree.nodes.new("ShaderNodeTexImage")
                tex.image = normal
                tex.interpolation = "Linear"
                tree.links.new(tex.outputs["Color"], node.inputs["Color"])
                node.inputs["Baked Size"].default_value = size if use_size else (0.0, 0.0, 0.0)
                return node.outputs["Normal"]
            nm._assign(flat, _normal_material(f"{space}{use_size}", group))
            got = _render(tmp_path / f"{space}_{use_size}_{engine}.exr")
            errors[space, use_size] = _angles(got, truth)
    for space in ("TANGENT", "TEXTURE"):
        fixed, unfixed = errors[space, True], errors[space, False]
        assert fixed.size > 0.8 * RES[0] * RES[1] * 0.8
        print(engine, space, "median", np.median(fixed), "p95", np.percentile(fixed, 95),
              "unfixed median", np.median(unfixed))
        assert np.median(fixed) < MEDIAN_DEG
        assert np.percentile(fixed, 95) < P95_DEG
        assert np.median(unfixed) > UNFIXED_MIN_DEG  # the check can tell a wrong slope scale


def _material_normal(mat):
    """Rewire ``mat`` (built by setup_material) to emit its BumpKit Normal Map group's normal as (n + 1) / 2."""
    tree = mat.node_tree
    node = next(n for n in tree.nodes if n.label == "BumpKit NORMAL_MAP")
    enc = tree.nodes.new("ShaderNodeVectorMath")
    enc.operation = "MULTIPLY_ADD"
    enc.inputs[1].default_value = (0.5, 0.5, 0.5)
    enc.inputs[2].default_value = (0.5, 0.5, 0.5)
    tree.links.new(node.outputs["Normal"], enc.inputs[0])
    emit = tree.nodes.new("ShaderNodeEmission")
    tree.links.new(enc.outputs["Vector"], emit.inputs["Color"])
    for out in [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"]:
        tree.nodes.remove(out)
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    return node


@pytest.mark.parametrize("engine", nm.ENGINES)
def test_setup_material_passes_the_recorded_bake_size(clean_blender, tmp_path, engine):
    """setup_material's NORMAL_MAP on BumpKit's stored frames reads the map's Baked Size: the
    physically baked map shades like the Displace modifier (tangent and texture space)."""
    _scene(engine)
    height, normal = _bake_map()
    disp = _displaced(height)
    nm._assign(disp, _normal_material("disp", lambda tree: tree.nodes.new("ShaderNodeNewGeometry").outputs["Normal"]))
    truth = _render(tmp_path / f"disp_{engine}.exr")
    disp.hide_render = True
    flat = _plane("flat", 4, 2)
    bpy.context.view_layer.objects.active = flat
    for space in ("TANGENT", "TEXTURE"):
        mesh_glue.store_tangents(flat.data, "LENGYEL", space)
        flat.data.materials.clear()
        assert bpy.ops.bumpkit.setup_material(technique="NORMAL_MAP", height_image=height.name,
                                              normal_image=normal.name, tangent_source="ATTRIBUTE",
                                              height_scale=H, midlevel=0.5) == {"FINISHED"}
        mat = flat.active_material
        assert mat["bumpkit_baked_size"] == pytest.approx((TEXEL * MAP[0], TEXEL * MAP[1], 0.0))
        node = _material_normal(mat)
        assert node.node_tree.name == ensure_normal_map_group(space).name
        err = _angles(_render(tmp_path / f"op_{space}_{engine}.exr"), truth)
        assert err.size > 0.8 * RES[0] * RES[1] * 0.8
        print(engine, space, "setup_material median", np.median(err), "p95", np.percentile(err, 95))
        assert np.median(err) < MEDIAN_DEG
        assert np.percentile(err, 95) < P95_DEG
    # without the stored frames the operator refuses and says what to do
    flat.data.attributes.remove(flat.data.attributes[mesh_glue.TANGENT_ATTR])
    assert bpy.ops.bumpkit.setup_material(technique="NORMAL_MAP", height_image=height.name,
                                          normal_image=normal.name, tangent_source="ATTRIBUTE") == {"CANCELLED"}
