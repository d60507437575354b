# SPDX-License-Identifier: GPL-3.0-or-later
"""Steps that follow the texture (March.step_texels) in the RELIEF / POM node groups and OSL,
against core.raymarch with ``step_texels`` under UV tiling 1, 2 and 4."""

import bpy
import numpy as np
import pytest

import parallax_harness as ph
from relief_maps import scanned, terraces
from specs import spec
from addon.blender import osl
from addon.blender.nodes import parallax as px
from addon.core import raymarch
from addon.core.errors import BumpKitError
from addon.spec import March

H, SIZE, STEPS, TEXELS = 0.12, 32, 96, 0.5


def reference(sc, technique, height, steps, step_texels):
    uv0, v, hit, cos_t = sc.rays()
    uv = np.full(uv0.shape, np.nan)
    idx = hit.ravel()
    u, _, _ = raymarch.march(technique, height, H, 1.0, uv0.reshape(-1, 2)[idx], v.reshape(-1, 3)[idx],
                             steps=steps, min_steps=4, refine_steps=5, cos_theta=cos_t.ravel()[idx],
                             step_texels=step_texels)
    uv.reshape(-1, 2)[idx] = u
    valid = ~ph.discontinuity_mask(uv, uv0, hit) & hit
    return ph.Reference(uv, np.zeros(hit.shape), np.ones(hit.shape), uv0, hit, valid)


def march_spec(technique, img, step_texels, use_osl=False):
    return spec(technique, img, height_scale=H, tangent_source="ATTRIBUTE", use_osl=use_osl).with_(
        march=March(steps=STEPS, min_steps=4, refine_steps=5, sampling="LINEAR", step_texels=step_texels,
                    engine="OSL" if use_osl else "NODES"))


def render_group(sc, s, tmp_path, tag):
    mat = bpy.data.materials.new(tag)
    nt = mat.node_tree
    g = px.ensure_parallax_group(s)
    node = nt.nodes.new("ShaderNodeGroup")
    node.node_tree = g
    nt.links.new(nt.nodes.new("ShaderNodeUVMap").outputs["UV"], node.inputs["UV"])
    for k, v in (("Height Scale", H), ("Midlevel", 1.0)):
        node.inputs[k].default_value = v
    return ph.render_emission(sc, mat, node.outputs["UV"], "CYCLES", tmp_path / f"{tag}.exr"), g


def uv_error(out, ref, tiling):
    ref.valid &= out[..., 3] > 0.999
    return np.linalg.norm(out[..., :2] - ref.uv, axis=-1)[ref.valid] * SIZE


@pytest.mark.parametrize("tiling", [1, 2, 4])
@pytest.mark.parametrize("technique", ["RELIEF", "POM"])
def test_group_follows_the_texture_like_the_reference(clean_blender, tmp_path, technique, tiling):
    height = terraces(SIZE, 5)
    sc = ph.build_plane_scene(30.0, resolution=(40, 32), uv_repeat=(tiling, tiling))
    img, _ = ph.height_image(height.astype(np.float32), tmp_path)
    out, g = render_group(sc, march_spec(technique, img, TEXELS), tmp_path, "texels")
    assert "Step Texels" in g.interface.items_tree and "texels" in g.name
    ref = reference(sc, technique, height, STEPS, TEXELS)
    err = uv_error(out, ref, tiling)
    fixed = reference(sc, technique, height, 16, None)  # what 16 fixed steps give
    moved = np.linalg.norm(fixed.uv - ref.uv, axis=-1)[ref.valid] * SIZE
    print(technique, tiling, "median %.2e p99 %.2e texel; 16 fixed steps differ > 0.1 texel on %.1f %%"
          % (np.median(err), np.percentile(err, 99), 100 * np.mean(moved > 0.1)))
    assert ref.valid.sum() > 300
    # Cycles' sample jitter flips a step decision next to a crossing (as test_parallax_nodes).
    assert np.median(err) < 1.5e-3 * tiling and np.mean(err > 0.1) < 0.02, (np.median(err), np.mean(err > 0.1))
    if np.mean(moved > 0.1) > 0.05:  # where the counts matter, the render follows the texel count
        off = np.linalg.norm(out[..., :2] - fixed.uv, axis=-1)[ref.valid] * SIZE
        assert np.mean(off > 0.1) > 0.5 * np.mean(moved > 0.1)


def test_osl_follows_the_texture_like_the_reference(clean_blender, tmp_path):
    height = scanned(SIZE, 6)
    sc = ph.build_plane_scene(30.0, resolution=(40, 32), uv_repeat=(2, 2))
    img, path = ph.height_image(height.astype(np.float32), tmp_path)
    mat = bpy.data.materials.new("osl")
    node = osl.add_parallax_script_node(mat.node_tree, march_spec("POM", img, TEXELS, use_osl=True),
                                        height_file=path, scene=sc.scene)
    out = ph.render_emission(sc, mat, node.outputs["UV"], "CYCLES", tmp_path / "osl.exr", shading_system=True)
    err = uv_error(out, reference(sc, "POM", height, STEPS, TEXELS), 2)
    print("osl median %.2e p99 %.2e texel" % (np.median(err), np.percentile(err, 99)))
    assert np.median(err) < 2e-3 and np.mean(err > 0.1) < 0.02


def test_step_texels_refused_where_unused(clean_blender, tmp_path):
    img, _ = ph.height_image(scanned(8, 1).astype(np.float32), tmp_path)
    with pytest.raises(BumpKitError, match="follow the texture"):
        spec("PPDM", img).with_(march=March(step_texels=1.0)).check()
    with pytest.raises(BumpKitError, match="step texels"):
        spec("POM", img).with_(march=March(step_texels=-1.0)).check()
