# SPDX-License-Identifier: GPL-3.0-or-later
"""EXACT's light per hit triangle: the facet reads in Cycles against the reference's exact hits,
the material's baked images against core/facets.py, and a lit render against the Displace plane."""

import bpy
import numpy as np
import pytest

import parallax_harness as ph
import relief_maps
from specs import spec
import specs
from addon import compare
from addon.blender import lighting, materials
from addon.blender.images import array_to_image, image_to_array
from addon.blender.nodes import exact as exn
from addon.core import exact as ex
from addon.core import facets
from addon.core import raymarch as rm
from addon.io import distance_maps, imageio
from addon.spec import Lighting, MaterialSpec, March, Shadow

H, M = 0.12, 1.0
SIZE = 24
RES = (48, 40)


def _hits(scene, height, wrap, steps):
    """The reference's exact hit UVs (core/exact.intersect) and the valid pixels."""
    uv0, view_ts, hit, _ = scene.rays()
    uv = np.full(hit.shape + (2,), np.nan)
    grid = ex.blender_split(ex.displace_grid(height, None, wrap), H, (scene.S[0], scene.T[1]))
    tau, _ = ex.intersect(grid, H, M, uv0[hit], view_ts[hit], levels=0, max_cells=steps)
    uv[hit] = rm.ray_uv(uv0[hit], view_ts[hit], (1.0 - M) * H - tau)
    return grid, uv, hit & ~ph.discontinuity_mask(uv, uv0, hit)


def _expected(grid, values, uv):
    """``values`` (gather layout, (rows', cols', 2)) of the triangle holding each ``uv``."""
    x, y = grid.to_grid(uv[:, 0], uv[:, 1])
    i, j = np.floor(x).astype(int), np.floor(y).astype(int)
    rows, cols = grid.vertices.shape
    if grid.wrap == "repeat":
        a, b = i % cols, j % rows
    else:
        a, b = np.clip(i, -1, cols - 1) + 1, np.clip(j, -1, rows - 1) + 1
    second = ~grid.locate(uv[:, 0], uv[:, 1])[-1]
    return values[b, a, second.astype(int)]


@pytest.mark.parametrize("wrap,maker,tiling", [("REPEAT", relief_maps.terraces, 1), ("CLAMP", relief_maps.terraces, 1),
                                               ("REPEAT", relief_maps.noise, 4)])
def test_facet_reads_keep_the_hit_triangles_value(clean_blender, tmp_path, wrap, maker, tiling):
    """White noise tiled 4 times: 7 % of the cells fold and split on the other diagonal; the read
    keeps the value of the triangle of that split the ray hit (the group's Facet output)."""
    height = maker(SIZE, 5)
    scene = ph.build_plane_scene(40.0, resolution=RES, uv_repeat=(tiling, tiling))
    img, _ = ph.height_image(height, tmp_path)
    cells, layout = distance_maps.ensure_exact_cells(img, wrap=wrap.lower())
    steps = 64 * tiling
    g = exn.ensure_exact_group(spec("EXACT", img, steps=steps, wrap=wrap, tangent_source="ATTRIBUTE"), cells, layout)
    rows, cols = cells.size[1], cells.size[0]
    rng = np.random.default_rng(4)
    values = rng.uniform(0.1, 0.9, (rows, cols, 2)).astype(np.float32)
    colours = rng.uniform(0.1, 0.9, (2, rows, cols, 3)).astype(np.float32)
    one = array_to_image("facet values", np.concatenate([values, np.zeros((rows, cols, 1), np.float32)], -1),
                         float_buffer=True)
    pair = [array_to_image(f"facet colour {k}", colours[k], float_buffer=True) for k in range(2)]
    grid, uv, valid = _hits(scene, height, wrap.lower(), steps)
    if tiling > 1:
        assert ex.split_flips(grid, H, (scene.S[0], scene.T[1])).mean() > 0.04
    for images, check in (([one], lambda out: (out[..., 0], _expected(grid, values, uv[valid]))),
                          (pair, lambda out: (out[..., :3], np.stack(
                              [_expected(grid, np.moveaxis(colours[..., c], 0, -1), uv[valid]) for c in range(3)],
                              -1)))):
        mat, node = specs.group_material(g, {"Height Scale": H, "Midlevel": M}, "facet read")
        read = mat.node_tree.nodes.new("ShaderNodeGroup")
        read.node_tree = exn.ensure_facet_read_group(images, layout)
        mat.node_tree.links.new(node.outputs["UV"], read.inputs["UV"])
        mat.node_tree.links.new(node.outputs["Facet"], read.inputs["Facet"])
        out = ph.render_emission(scene, mat, read.outputs[0], "CYCLES", tmp_path / "facet.exr")
        ok = valid & (out[..., 3] > 0.999)
        got, want = check(out)
        got, want = got[ok], want[ok[valid]]
        assert ok.sum() > 300
        # Pixels whose sample falls on the other side of a triangle's edge read its neighbour's value.
        wrong = np.abs(got - want).reshape(len(got), -1).max(axis=1) > 1e-4
        assert wrong.mean() < 0.05, wrong.mean()


def _lit_spec(img, sun, technique="EXACT", hybrid=None):
    from addon.spec import NormalSource
    normal = NormalSource() if hybrid is None else NormalSource(hybrid_image=img, hybrid_channel=hybrid)
    return MaterialSpec(technique, img if hybrid is None else None, height_scale=0.1, midlevel=1.0, normal=normal,
                        march=March(steps=48, min_steps=4, sampling="LINEAR"),
                        shadow=Shadow("DISC", steps=16, light=sun), lighting=Lighting(occlusion="HEIGHT"))


def _sun():
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    bpy.context.scene.collection.objects.link(sun)
    sun.rotation_euler = (0.6, 0.2, 0.3)
    world = bpy.data.worlds.new("W")
    bpy.context.scene.world = world
    return sun


def _lit_walls(tmp_path):
    """A plane, a sun, a 32 px walls height image and the lit EXACT material built on them."""
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    plane = bpy.context.active_object
    sun = _sun()
    height = relief_maps.walls(32, 3).astype(np.float32)
    img, _ = ph.height_image(height, tmp_path)
    return plane, sun, height, img, materials.build_material(plane, _lit_spec(img, sun))


def test_exact_material_bakes_per_triangle_and_pom_per_texel(clean_blender, tmp_path):
    plane, sun, height, img, mat = _lit_walls(tmp_path)
    occ = bpy.data.images[mat["bumpkit_occlusion_image"]]
    assert "facet AO" in occ.name and occ[lighting.BAKED_PROP] == img.name
    grid = ex.displace_grid(height)
    want = facets.facet_occlusion(grid.vertices, 0.1, 2.0 / 32, lighting.occlusion_radius(0.1, 2.0 / 32), 16)
    np.testing.assert_allclose(image_to_array(occ)[..., :2], want, atol=1e-5)
    bounce = [bpy.data.images[n] for n in mat["bumpkit_bounce_images"].split(", ")]
    assert len(bounce) == 4 and all("facet bounce" in b.name for b in bounce)
    assert all(image_to_array(b)[..., :3].max() > 0.0 for b in bounce[2:])
    groups = [n.node_tree.name for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeGroup"]
    assert sum("Facet Read" in name for name in groups) == 3  # the occlusion and the two bounce parts
    pom = materials.build_material(plane, _lit_spec(img, sun, "POM"))
    assert "facet" not in pom["bumpkit_occlusion_image"] and len(pom["bumpkit_bounce_images"].split(", ")) == 2
    # Built again after POM's texel bakes of the same height and light: its own images, reused.
    count = len(bpy.data.images)
    again = materials.build_material(plane, _lit_spec(img, sun))
    assert [bpy.data.images[n] for n in again["bumpkit_bounce_images"].split(", ")] == bounce
    assert again["bumpkit_occlusion_image"] == occ.name and len(bpy.data.images) == count
    # A bake of the former revision (every cell on the UV diagonal) in a saved file is baked again.
    stale = image_to_array(occ).copy()
    stale[..., :2] = 0.25
    array_to_image(occ.name, stale, float_buffer=True, overwrite=True)
    for image in [occ] + bounce:
        image[lighting.REVISION_PROP] = 1
    third = materials.build_material(plane, _lit_spec(img, sun))
    rebaked = bpy.data.images[third["bumpkit_occlusion_image"]]
    assert rebaked[lighting.REVISION_PROP] == lighting.FACET_REVISION
    np.testing.assert_allclose(image_to_array(rebaked)[..., :2], want, atol=1e-5)
    assert all(bpy.data.images[n][lighting.REVISION_PROP] == lighting.FACET_REVISION
               for n in third["bumpkit_bounce_images"].split(", "))


def test_exact_bakes_per_triangle_up_to_its_own_size_limit(clean_blender, tmp_path, monkeypatch):
    """Maps up to FACET_BOUNCE_MAX_SIZE (1024: twice the texel bake's) bounce per triangle; a
    larger one takes the texel bake of its averaged copy."""
    assert lighting.FACET_BOUNCE_MAX_SIZE == 2 * lighting.BOUNCE_MAX_SIZE == 1024
    monkeypatch.setattr(lighting, "FACET_BOUNCE_MAX_SIZE", 16)
    monkeypatch.setattr(lighting, "BOUNCE_MAX_SIZE", 16)
    plane, sun, height, img, mat = _lit_walls(tmp_path)  # 32 px
    texel = mat["bumpkit_bounce_images"].split(", ")
    assert len(texel) == 2 and not any("facet" in n for n in texel)
    monkeypatch.setattr(lighting, "FACET_BOUNCE_MAX_SIZE", 32)
    again = materials.build_material(plane, _lit_spec(img, sun))
    facet = again["bumpkit_bounce_images"].split(", ")
    assert len(facet) == 4 and all("facet bounce" in n for n in facet)


def test_a_hybrid_maps_occlusion_reads_its_height_channel(clean_blender, tmp_path):
    """The occlusion of a hybrid map alone is that of its alpha height, not of its normal's colours."""
    from addon.core import ao
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    plane = bpy.context.active_object
    sun = _sun()
    height = relief_maps.terraces(32, 2).astype(np.float32)
    rgba = np.concatenate([np.random.default_rng(1).uniform(0.3, 0.7, (32, 32, 3)), height[..., None]], -1)
    img = array_to_image("hybrid alpha", rgba.astype(np.float32), float_buffer=True, alpha_mode="CHANNEL_PACKED")
    radius = lighting.occlusion_radius(0.1, 2.0 / 32)
    for technique in ("POM", "EXACT"):
        mat = materials.build_material(plane, _lit_spec(img, sun, technique, hybrid="ALPHA"))
        occ = image_to_array(bpy.data.images[mat["bumpkit_occlusion_image"]])
        if technique == "POM":
            want = ao.ambient_occlusion(height, 0.1, 2.0 / 32, radius, 16)
            np.testing.assert_allclose(occ[..., 0], want, atol=1e-5)
        else:
            want = facets.facet_occlusion(ex.displace_grid(height).vertices, 0.1, 2.0 / 32, radius)
            np.testing.assert_allclose(occ[..., :2], want, atol=1e-5)
        assert np.abs(occ[..., 0] - 1.0).max() > 0.05  # the terraces occlude; flat colours would not


def _both(path, out):
    options = compare.CompareOptions(height_path=path, out_dir=str(out), angles=(45,), techniques=("exact",),
                                     height_scale=0.08, resolution=64, samples=64, cycles_displacement=False)
    return [r["psnr_inside"] for r in compare.run_comparison(options).rows if r["technique"] == "exact"][0]


# Measured (walls, 128 x 128, seed 11, H = 0.08 on a 2 x 2 plane, 64 px, 64 samples, 45 degrees, sun and
# world): 42.5 dB per triangle, 38.8 per texel; the comparison at 160 px and 128 samples on 256 x 256
# walls gains 4.6 dB (34.1 -> 38.8).
def test_exact_lit_per_triangle_comes_closer_to_the_displace_plane(clean_blender, tmp_path, monkeypatch):
    path = str(tmp_path / "walls.png")
    imageio.write_image(path, np.round(relief_maps.walls(128, 11) * 65535).astype(np.uint16), bits=16,
                        overwrite=True)
    per_triangle = _both(path, tmp_path / "facets")
    monkeypatch.setattr(lighting, "per_triangle", lambda spec: False)
    per_texel = _both(path, tmp_path / "texels")
    print("EXACT lit, walls: per triangle %.2f dB, per texel %.2f dB" % (per_triangle, per_texel))
    assert per_triangle >= per_texel + 2.0


@pytest.mark.parametrize("maker,flipped", [(relief_maps.noise, True), (relief_maps.walls, False)])
def test_split_flips_are_blenders_own_tessellation(clean_blender, tmp_path, maker, flipped):
    """core/exact.split_flips against the loop triangles of the comparison's Displace plane, quad for
    quad (white noise: some quads fold; thin walls: none), and the comparison says so."""
    from addon.compare import options as compare_options
    from addon.compare import scene as compare_scene
    n = 64
    path = str(tmp_path / "map.png")
    height = np.round(maker(n, 5) * 65535) / 65535
    imageio.write_image(path, np.round(height * 65535).astype(np.uint16), bits=16, overwrite=True)
    opts = compare_options.CompareOptions(height_path=path, out_dir=str(tmp_path / "out"), angles=(45,),
                                          techniques=("exact",), height_scale=0.3, resolution=16, samples=1,
                                          cycles_displacement=False)
    cs = compare_scene.build_scene(opts)
    gt = cs.objects[compare_options.GROUND_TRUTH]
    with bpy.context.temp_override(scene=cs.scene, view_layer=cs.scene.view_layers[0]):
        mesh = gt.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
        uv = np.empty(2 * len(mesh.loops))
        mesh.uv_layers.active.data.foreach_get("uv", uv)
        starts = np.empty(len(mesh.polygons), np.int64)
        mesh.polygons.foreach_get("loop_start", starts)
        tris = mesh.loop_triangles
        loops = np.empty(3 * len(tris), np.int64)
        tris.foreach_get("loops", loops)
        poly = np.empty(len(tris), np.int64)
        tris.foreach_get("polygon_index", poly)
    uv = uv.reshape(-1, 2)
    rel = loops.reshape(-1, 3) - starts[poly][:, None]
    blender = np.zeros(len(starts), bool)
    blender[poly[~(np.any(rel == 0, axis=1) & np.any(rel == 2, axis=1))]] = True
    # Each quad's cell from its first corner, the (s0, t0) corner: grid vertex (i, j + 1).
    s0, t0 = uv[starts, 0], uv[starts, 1]
    i = np.round(s0 * n).astype(int)
    j = np.round((1.0 - t0) * n).astype(int) - 1
    grid = ex.displace_grid(height)
    rule = ex.split_flips(grid, 0.3, (2.0, 2.0))
    assert len(starts) == n * n
    np.testing.assert_array_equal(rule[j, i], blender)
    assert (blender.mean() > 0.02) == flipped
    assert compare_scene.other_diagonal_share(cs.scene, gt) == pytest.approx(blender.mean())
    assert bool(cs.notes) == flipped


def test_a_users_image_under_a_facet_bake_name_is_refused(clean_blender, tmp_path):
    """An image of the user's under the per-triangle occlusion's or bounce's name is never replaced:
    the build stops and names it."""
    plane, sun, height, img, mat = _lit_walls(tmp_path)
    names = [mat["bumpkit_occlusion_image"], mat["bumpkit_bounce_images"].split(", ")[1]]
    for name in names:
        for existing in list(bpy.data.images):
            if existing.get(lighting.BAKED_PROP) is not None:
                bpy.data.images.remove(existing)
        mine = bpy.data.images.new(name, 4, 4)
        mine.pixels[:] = [0.25] * 64
        with pytest.raises(Exception, match="not a BumpKit bake"):
            materials.build_material(plane, _lit_spec(img, sun))
        assert np.allclose(np.array(mine.pixels[:]), 0.25, atol=1.0 / 255) and lighting.BAKED_PROP not in mine
        bpy.data.images.remove(mine)


def test_the_build_operator_reports_the_bakes_progress(clean_blender, tmp_path, monkeypatch):
    """Build Material runs EXACT's bakes under core/parallel.reporting: Blender's cursor counter
    moves through every block of every bake pass (the occlusion, the bounce gathers)."""
    from addon.core import parallel
    from addon.ops import material as material_ops

    bpy.ops.mesh.primitive_plane_add(size=2.0)
    _sun()
    img, _ = ph.height_image(relief_maps.walls(32, 3).astype(np.float32), tmp_path)
    calls = []
    real = parallel.reporting

    def spy(callback):
        def counted(done, total):
            calls.append((done, total))
            callback(done, total)
        return real(counted)

    monkeypatch.setattr(material_ops.parallel, "reporting", spy)
    assert bpy.ops.bumpkit.setup_material(height_image=img.name, technique="EXACT", height_scale=0.1,
                                          shadow="DISC", occlusion="HEIGHT") == {"FINISHED"}
    ends = [c for c in calls if c[0] == c[1]]
    assert len(ends) >= 3, calls  # the occlusion and at least two bounce passes, each to its end
    assert parallel._listener is None
