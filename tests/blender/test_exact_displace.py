# SPDX-License-Identifier: GPL-3.0-or-later
"""The exact marcher (core/exact.py) against the comparison's Displace plane, hit for hit.

The plane is built as the comparison builds it (compare.scene.surface_mesh, one quad per texel
by compare.scene.texel_quads, materials.add_displace_copy), or simple-subdivided to a power of
two per side (compare.scene.subdivision_levels, the default elsewhere); its evaluated mesh
is read back to confirm the surface core/exact.py assumes (vertices = the
bilinear height at the vertex UV, the UV diagonal (s0, t0)-(s1, t1) in every
quad), and rays are cast at it with mathutils' BVH tree.
"""

import math

import bpy
import numpy as np
import pytest
from mathutils import Vector
from mathutils.bvhtree import BVHTree

import parallax_harness as ph
from relief_maps import noise, scanned, terraces, walls
from addon.compare import scene as compare_scene
from addon.blender import materials
from addon.core import exact as ex
from addon.core import raymarch as rm
from addon.core.texture import sample_bilinear

H, M = 0.08, 1.0


def displace_plane(height, folder, uv_scale, midlevel=M, per_texel=False):
    """The Displace plane simple-subdivided to a power of two per side, or (``per_texel``) cut
    into one quad per texel as the comparison's reference is (compare.scene.texel_quads)."""
    image, _ = ph.height_image(height, folder)
    mesh = compare_scene.surface_mesh("plane", uv_scale, "Exact Plane")
    obj = bpy.data.objects.new("Exact Plane", mesh)
    bpy.context.scene.collection.objects.link(obj)
    levels = compare_scene.subdivision_levels(mesh, max(image.size))
    quads = compare_scene.texel_quads(mesh, tuple(image.size)) if per_texel else None
    gt = materials.add_displace_copy(obj, image, height_scale=H, midlevel=midlevel, subdivisions=levels, quads=quads)
    bpy.context.view_layer.update()
    return gt, (quads if per_texel else levels)


def evaluated(obj):
    dg = bpy.context.evaluated_depsgraph_get()
    me = obj.evaluated_get(dg).to_mesh()
    n = len(me.vertices)
    co = np.empty(n * 3)
    me.vertices.foreach_get("co", co)
    nl = len(me.loops)
    uv = np.empty(nl * 2)
    me.uv_layers.active.data.foreach_get("uv", uv)
    lv = np.empty(nl, dtype=np.int64)
    me.loops.foreach_get("vertex_index", lv)
    me.calc_loop_triangles()
    tl = np.empty(len(me.loop_triangles) * 3, dtype=np.int64)
    me.loop_triangles.foreach_get("loops", tl)
    vuv = np.zeros((n, 2))
    vuv[lv] = uv.reshape(-1, 2)
    tri_uv = uv.reshape(-1, 2)[tl.reshape(-1, 3)]
    obj.evaluated_get(dg).to_mesh_clear()
    return co.reshape(-1, 3), vuv, tri_uv


def test_displace_plane_is_the_bilinear_height_at_vertices_split_on_the_uv_diagonal(tmp_path):
    h = scanned(24, 1)  # not a power of two: 32 cells over 24 texels
    gt, levels = displace_plane(h, tmp_path, 1.0)
    co, vuv, tri_uv = evaluated(gt)
    assert levels == 5 and len(co) == 33 * 33
    np.testing.assert_allclose(co[:, 2], (sample_bilinear(h, vuv[:, 0], vuv[:, 1], "repeat") - M) * H, atol=1e-7)
    lo, hi = tri_uv.min(axis=1), tri_uv.max(axis=1)

    def holds(p):
        return np.any(np.all(np.abs(tri_uv - p[:, None, :]) < 1e-6, axis=2), axis=1)

    assert np.all(holds(lo) & holds(hi))  # every triangle has the (s0, t0)-(s1, t1) diagonal
    grid = ex.displace_grid(h, (32, 32))
    np.testing.assert_allclose((grid.height(vuv[:, 0], vuv[:, 1]) - M) * H, co[:, 2], atol=1e-7)


@pytest.mark.parametrize("uv_scale", [1.0, 2.0, 1.5])
def test_the_comparison_plane_has_one_quad_per_texel_on_the_texel_corners(tmp_path, uv_scale):
    """Any map size (here 40 x 24, no power of two), whole-texel tiling: the surface the EXACT
    material's cell image holds (core/exact.displace_grid with one cell per texel)."""
    h = scanned(40, 2)[:24, :]
    gt, quads = displace_plane(h, tmp_path, uv_scale, per_texel=True)
    assert quads == (40 * uv_scale, 24 * uv_scale)
    co, vuv, tri_uv = evaluated(gt)
    assert len(co) == (quads[0] + 1) * (quads[1] + 1)
    assert len(tri_uv) == 2 * quads[0] * quads[1]
    lo, hi = tri_uv.min(axis=1), tri_uv.max(axis=1)

    def holds(p):
        return np.any(np.all(np.abs(tri_uv - p[:, None, :]) < 1e-6, axis=2), axis=1)

    assert np.all(holds(lo) & holds(hi))  # every triangle has the (s0, t0)-(s1, t1) diagonal
    # Vertices on the texel corners: s * 40 and t * 24 whole numbers.
    np.testing.assert_allclose(vuv * (40, 24), np.rint(vuv * (40, 24)), atol=1e-4)
    grid = ex.displace_grid(h)
    np.testing.assert_allclose((grid.height(vuv[:, 0], vuv[:, 1]) - M) * H, co[:, 2], atol=1e-7)
    # The power-of-two subdivision (2^L cells over 40 x uv_scale and 24 x uv_scale texels) is
    # another surface.
    levels = compare_scene.subdivision_levels(compare_scene.surface_mesh("plane", uv_scale, "p"), 40)
    cells = 2 ** levels / uv_scale
    far = np.abs((ex.displace_grid(h, (cells, cells)).height(vuv[:, 0], vuv[:, 1]) - M) * H - co[:, 2])
    assert np.max(far) > 100 * 1e-7


def cast(gt, uv0, E, uv_scale):
    dg = bpy.context.evaluated_depsgraph_get()
    tree = BVHTree.FromObject(gt, dg)
    p0 = np.c_[uv0 / uv_scale * 2.0 - 1.0, np.zeros(len(uv0))]
    out = np.full((len(uv0), 3), np.nan)
    for k in range(len(uv0)):  # mathutils casts one ray per call
        loc, _, _, _ = tree.ray_cast(Vector(p0[k] + E[k]), Vector(-E[k]))
        if loc is not None:
            out[k] = loc
    return out


@pytest.mark.parametrize("uv_scale", [1.0, 2.0])
@pytest.mark.parametrize("maker,size,midlevel,per_texel", [
    (scanned, 32, M, False), (terraces, 32, M, False), (walls, 24, M, False), (scanned, 32, 0.5, False),
    (noise, 128, M, False), (walls, 40, M, True), (noise, 128, M, True)])
def test_exact_marcher_hits_the_displace_plane_hit_for_hit(tmp_path, maker, size, uv_scale, midlevel, per_texel):
    """m = 0.5: half the relief stands above the polygon, rays enter it from above. White noise:
    Blender splits the quads that fold on the other diagonal (core/exact.Grid.flips), and the
    marcher given the plane's size splits them the same way."""
    h = maker(size, 7)
    if per_texel:
        # The comparison's plane of a map of no power-of-two size, rectangular: one quad per
        # texel, the EXACT material's own grid (one cell per texel).
        h = h[: size * 3 // 4]
        gt, quads = displace_plane(h, tmp_path, uv_scale, midlevel, per_texel=True)
        grid = ex.displace_grid(h)
        cells = (quads[0] / uv_scale, quads[1] / uv_scale)
    else:
        gt, levels = displace_plane(h, tmp_path, uv_scale, midlevel)
        cells = (2 ** levels / uv_scale,) * 2
        grid = ex.displace_grid(h, cells)
    texel_obj = 2.0 / (uv_scale * max(cells))  # object units per cell (the smaller side)
    rng = np.random.default_rng(3)
    report = []
    for angle in (70, 45, 25, 15):
        n = 600
        az = rng.uniform(0, 2 * math.pi, n)
        el = math.radians(angle)
        E = np.stack([math.cos(el) * np.cos(az), math.cos(el) * np.sin(az), np.full(n, math.sin(el))], 1)
        uv0 = rng.uniform(0.25, 0.75, (n, 2)) * uv_scale
        S, T = [2.0 / uv_scale, 0, 0], [0, 2.0 / uv_scale, 0]
        v = rm.view_to_texture(E, S, T, [0, 0, 1])
        uv, depth, _ = ex.exact(h, H, midlevel, uv0, v, grid=grid, uv_size=(S[0], T[1]))
        mine = np.c_[uv / uv_scale * 2.0 - 1.0, -depth]
        theirs = cast(gt, uv0, E, uv_scale)
        inside = np.all((uv > 0.01 * uv_scale) & (uv < 0.99 * uv_scale), axis=1)
        assert np.all(np.isfinite(theirs[inside]))
        err = np.linalg.norm(mine - theirs, axis=1)[inside] / texel_obj
        # White noise rises up to 5 cells per cell here: float32 vertices put 1e-6 object units on a
        # hit, a few 1e-4 cells along such slopes (measured; a wrong triangle is further off).
        tol = 1e-3 if maker is noise else 1e-4
        bad = np.mean(err > tol)
        if maker is noise and not per_texel:
            # Every quad on the UV diagonal is another surface on white noise: many hits differ
            # (on the 128 x 96 plane fewer quads fold, 0.7 to 1.7 % of the hits).
            plain_uv, plain_depth, _ = ex.exact(h, H, midlevel, uv0, v, grid=grid)
            plain = np.linalg.norm(np.c_[plain_uv / uv_scale * 2.0 - 1.0, -plain_depth] - theirs, axis=1)
            plain_bad = np.mean(plain[inside] / texel_obj > tol)
            print("UV diagonal alone: over tol %.4f" % plain_bad)
            assert plain_bad > max(0.01, 4 * bad), (plain_bad, bad)
        report.append((angle, float(np.median(err)), float(np.max(err)), bad))
        print(maker.__name__, uv_scale, angle, "median %.2e max %.2e over tol %.4f n=%d" % (report[-1][1], report[-1][2], bad, inside.sum()))
        # float32 vertices and BVH: 1e-5 of a cell; rays through an edge or a vertex may pick the
        # neighbour's triangle (same point) or graze past a silhouette edge.
        assert np.median(err) < (2e-5 if maker is noise else 5e-6), report
        assert bad <= 0.005, report
