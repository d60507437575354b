# SPDX-License-Identifier: GPL-3.0-or-later
"""The OSL EXACT shader (shaders/bumpkit_exact.osl), rendered in Cycles, against core/exact.py per pixel."""

import bpy
import numpy as np
import pytest

import parallax_harness as ph
from addon.blender import osl
from addon.spec import March, MaterialSpec, NormalSource
from addon.core import exact as ex
from addon.core.errors import BumpKitError
from relief_maps import noise, scanned, terraces, walls

RES = (48, 40)


def reference(scene, height, H, m, grid):
    uv0, view_ts, hit, _ = scene.rays()
    return ph.reference_from_hits(uv0, hit, lambda idx: ex.exact(
        height, H, m, uv0.reshape(-1, 2)[idx], view_ts.reshape(-1, 3)[idx], wrap=grid.wrap, grid=grid))


def render(scene, tmp_path, path, layout, H, m, name, socket="UV"):
    mat = bpy.data.materials.new(name)
    spec = MaterialSpec("EXACT", None, height_scale=H, midlevel=m, march=March(steps=128),
                        normal=NormalSource(tangent_source="ATTRIBUTE"))
    node = osl.add_exact_script_node(mat.node_tree, spec, pyramid=(path, layout), scene=scene.scene)
    return ph.render_emission(scene, mat, node.outputs[socket], "CYCLES", tmp_path / f"{name}_{socket}.exr",
                              shading_system=True)


@pytest.mark.parametrize("elev", [45.0, 20.0])
@pytest.mark.parametrize("maker,kind,wrap,tiling,m", [(scanned, "DISPLACE", "repeat", 1, 1.0),
                                                     (terraces, "TEXELS", "repeat", 1, 1.0),
                                                     (walls, "DISPLACE", "clamp", 1, 1.0),
                                                     (scanned, "DISPLACE", "repeat", 3, 0.5),
                                                     (noise, "DISPLACE", "repeat", 4, 1.0)])
def test_osl_exact_matches_the_reference(clean_blender, tmp_path, elev, maker, kind, wrap, tiling, m):
    height = maker(32, 2)
    H = 0.12
    scene = ph.build_plane_scene(elev, resolution=RES, uv_repeat=(tiling, tiling))
    path, layout = osl.pyramid_file(height, kind, wrap=wrap, folder=str(tmp_path))
    # The cells split as Blender splits them, the fold from the frame's lengths (the shader's own).
    plain = ex.make_grid(kind, height, None, wrap)
    grid = ex.blender_split(plain, H, (scene.S[0], scene.T[1]))
    ref = reference(scene, height, H, m, grid)
    out = render(scene, tmp_path, path, layout, H, m, f"exact_{kind}")
    stats = ph.compare_uv(out, ref)
    texel = 1.0 / 32
    err = stats["error"][ref.valid] / texel
    ph.save_preview(tmp_path / "exact_osl.png", np.repeat(np.clip(out[..., :1] % 1, 0, 1), 3, axis=2))
    print(kind, wrap, tiling, m, elev, "valid", stats["valid"], "of", stats["pixels"], "median %.2e texel" % np.median(err),
          "p99 %.2e" % np.percentile(err, 99), "over 0.01 texel:", int(np.sum(err > 0.01)))
    assert stats["valid"] > 0.6 * stats["pixels"], stats
    # float32 shader arithmetic and Cycles' ~0.05 px sample jitter, whose UV size grows with the
    # tiling (measured: median 6e-4 to 1.1e-3 texel at tiling 1, 2.7e-3 at tiling 3).
    assert np.median(err) < 2e-3 * tiling, np.median(err)
    # Pixels whose jittered sample crosses a silhouette edge hit another face: at most 2 %.
    assert np.mean(err > 0.05) < 0.02, np.mean(err > 0.05)
    if maker is noise:
        # White noise tiled 4 times folds 7.7 % of its cells: on the UV diagonal alone the hits differ.
        off = ph.compare_uv(out, reference(scene, height, H, m, plain))["error"][ref.valid] / texel
        assert np.mean(off > 0.05) > 2 * np.mean(err > 0.05) + 0.01, np.mean(off > 0.05)
    depth = render(scene, tmp_path, path, layout, H, m, f"exact_{kind}", socket="Depth")
    d_err = np.abs(depth[..., 0] - ref.depth)[ref.valid]
    assert np.median(d_err) < H * 1e-3


def test_osl_exact_pyramid_skips_empty_space(clean_blender, tmp_path):
    """Same hits with the pyramid as with the plain DDA (levels 0), in fewer texture reads."""
    height = scanned(64, 3)
    H, m = 0.12, 1.0
    scene = ph.build_plane_scene(15.0, resolution=(32, 24))
    path, layout = osl.pyramid_file(height, folder=str(tmp_path))
    plain_layout = dict(layout, levels=0)
    a = render(scene, tmp_path, path, layout, H, m, "pyr", socket="Reads")
    b = render(scene, tmp_path, path, plain_layout, H, m, "plain", socket="Reads")
    on = a[..., 3] > 0.5
    print("reads per pixel: pyramid %.1f, plain %.1f" % (np.mean(a[..., 0][on]), np.mean(b[..., 0][on])))
    assert np.mean(a[..., 0][on]) < 0.6 * np.mean(b[..., 0][on]), (np.mean(a[..., 0][on]), np.mean(b[..., 0][on]))
    ua = render(scene, tmp_path, path, layout, H, m, "pyr")
    ub = render(scene, tmp_path, path, plain_layout, H, m, "plain")
    diff = np.max(np.abs(ua[..., :2] - ub[..., :2]), axis=-1)[on] * 64
    assert np.mean(diff > 0.01) < 0.01


def test_missing_pyramid_file_is_refused(clean_blender, tmp_path):
    mat = bpy.data.materials.new("x")
    spec = MaterialSpec("EXACT", None)
    with pytest.raises(BumpKitError, match="no such pyramid file"):
        osl.add_exact_script_node(mat.node_tree, spec, pyramid=(tmp_path / "none.exr", {}))
    with pytest.raises(BumpKitError, match="technique EXACT"):
        osl.add_exact_script_node(mat.node_tree, MaterialSpec("POM", None), pyramid=(tmp_path / "none.exr", {}))
