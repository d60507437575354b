# SPDX-License-Identifier: GPL-3.0-or-later
"""core/tangents.py against analytic dP/ds, dP/dt (plane, UV sphere, cylinder) and invariants."""

import numpy as np
import pytest

from addon.core.errors import MeshError
from addon.core.tangents import METHODS, compute_tangents, fan_triangles
from tangent_meshes import angle_deg, cylinder, mesh_args, plane, sphere_zone, tangent_space_reference

SHEAR = [[2.0, 0.5], [-0.3, 1.5]]
ROTATED = [[0.8, -0.6], [0.6, 0.8]]
MIRRORED = [[-1.0, 0.0], [0.0, 1.0]]
ROT_MIRROR = [[0.6, 0.8], [0.8, -0.6]]  # det = -1


@pytest.mark.parametrize("A", [SHEAR, ROTATED, MIRRORED, ROT_MIRROR, [[1 / 3, 0], [0, 0.5]]])
def test_lengyel_plane_is_exact_for_affine_uvs(A):
    m = plane(A)
    f = compute_tangents(**mesh_args(m), method="LENGYEL", space="TEXTURE")
    np.testing.assert_allclose(f.tangent, m["S"], atol=1e-12)
    np.testing.assert_allclose(f.bitangent, m["T"], atol=1e-12)
    assert np.all(f.sign == np.sign(np.linalg.det(A)))
    g = compute_tangents(**mesh_args(m), method="LENGYEL", space="TANGENT")
    t, b, sign = tangent_space_reference(m["S"], m["T"], m["normals"])
    np.testing.assert_allclose(g.tangent, t, atol=1e-12)
    np.testing.assert_allclose(g.bitangent, b, atol=1e-12)
    np.testing.assert_array_equal(g.sign, sign)


def test_texture_space_lengths_are_object_units_per_uv_unit():
    # A 3 x 2 plane carrying the whole [0, 1]^2 UV square: 3 units per s, 2 per t.
    m = plane([[1 / 3, 0.0], [0.0, 0.5]], size=(3.0, 2.0), offset=(0.0, 0.0))
    for method in ("LENGYEL", "APPROXIMATE"):
        f = compute_tangents(**mesh_args(m), method=method, space="TEXTURE")
        np.testing.assert_allclose(np.linalg.norm(f.tangent, axis=1), 3.0, rtol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(f.bitangent, axis=1), 2.0, rtol=1e-12)


def test_approximate_plane_errors():
    # Exact when the polygon sides run along s and t; a sheared or rotated UV
    # layout on non-square cells tilts it by a few degrees (measured 1.22 / 3.18).
    m = plane(MIRRORED)
    f = compute_tangents(**mesh_args(m), method="APPROXIMATE", space="TEXTURE")
    assert angle_deg(f.tangent, m["S"]).max() < 1e-9
    assert np.all(f.sign == -1)
    for A, bound in ((SHEAR, 2.0), (ROTATED, 4.0)):
        m = plane(A)
        f = compute_tangents(**mesh_args(m), method="APPROXIMATE", space="TEXTURE")
        err = angle_deg(f.tangent, m["S"])
        assert 0.1 < err.max() < bound
        assert np.all(f.sign == 1)


def test_cheat_frame_is_x_cross_n():
    m = sphere_zone(12, 6)
    n = m["normals"]
    f = compute_tangents(**mesh_args(m), method="CHEAT", space="TEXTURE")
    s = np.cross([1.0, 0.0, 0.0], n)
    s /= np.linalg.norm(s, axis=1)[:, None]
    away = np.linalg.norm(np.cross([1.0, 0.0, 0.0], n), axis=1) > 1e-3  # not the fallback corners
    assert 0 < away.sum() < away.size
    np.testing.assert_allclose(f.tangent[away], s[away], atol=1e-12)
    np.testing.assert_allclose(f.bitangent[away], np.cross(n, s)[away], atol=1e-12)
    # n parallel to x: the fallback axis, still a unit frame orthogonal to n
    x = np.tile([1.0, 0.0, 0.0], (4, 1))
    f = compute_tangents(np.eye(3) * [0, 1, 1], [0, 1, 2, 1], [4], np.zeros((4, 2)), x, method="CHEAT", space="TANGENT")
    np.testing.assert_allclose(np.linalg.norm(f.tangent, axis=1), 1.0)
    np.testing.assert_allclose(np.einsum("ij,ij->i", f.tangent, x), 0.0, atol=1e-12)


def _interior(m, nu, nv):
    """Corners whose vertex is neither on the s seam nor on the t border of the grid."""
    st = m["uvs"]
    ds, dt = 1.0 / nu, (st[:, 1].max() - st[:, 1].min()) / nv
    return (st[:, 0] > ds / 2) & (st[:, 0] < 1 - ds / 2) & (st[:, 1] > st[:, 1].min() + dt / 2) & (st[:, 1] < st[:, 1].max() - dt / 2)


# bounds: (mean, max interior, max overall) in degrees for t' against the analytic frame.
# The overall maximum is set by one-sided differences at the seam / border: half a cell
# angle (360 / 48 / 2 = 3.75 degrees on the sphere, 360 / 32 / 2 = 5.6 on the cylinder).
@pytest.mark.parametrize(
    "surface, nu, nv, bounds",
    [
        ("sphere", 48, 24, {"LENGYEL": (0.15, 0.2, 3.8), "APPROXIMATE": (0.1, 0.2, 3.8)}),
        ("cylinder", 32, 4, {"LENGYEL": (0.4, 1e-4, 5.7), "APPROXIMATE": (0.4, 1e-4, 5.7)}),
    ],
)
def test_curved_surfaces_against_analytic_frames(surface, nu, nv, bounds):
    m = sphere_zone(nu, nv) if surface == "sphere" else cylinder(nu, nv)
    t_ref, b_ref, sign_ref = tangent_space_reference(m["S"], m["T"], m["normals"])
    inner = _interior(m, nu, nv)
    for method, (mean_b, inner_b, max_b) in bounds.items():
        g = compute_tangents(**mesh_args(m), method=method, space="TANGENT")
        err = angle_deg(g.tangent, t_ref)
        assert err.mean() < mean_b, (method, err.mean())
        assert err[inner].max() < inner_b, (method, err[inner].max())
        assert err.max() < max_b, (method, err.max())
        np.testing.assert_array_equal(g.sign, sign_ref)
        # the texture-space vectors: direction as t' inside, and length within 3 %
        f = compute_tangents(**mesh_args(m), method=method, space="TEXTURE")
        ratio = np.linalg.norm(f.tangent, axis=1) / np.linalg.norm(m["S"], axis=1)
        assert np.all(np.abs(ratio[inner] - 1) < 0.03), (method, ratio[inner].min(), ratio[inner].max())
        assert angle_deg(f.bitangent, m["T"])[inner].max() < 0.5
    # CHEAT ignores the UVs: far from dP/ds here (it is the fallback, not a frame of the UVs)
    g = compute_tangents(**mesh_args(m), method="CHEAT", space="TANGENT")
    assert angle_deg(g.tangent, t_ref).mean() > 45


def test_fan_triangles():
    tri = fan_triangles([3, 5, 4])
    np.testing.assert_array_equal(tri, [[0, 1, 2], [3, 4, 5], [3, 5, 6], [3, 6, 7], [8, 9, 10], [8, 10, 11]])


def _ngon_mesh(points2d, A, extra_quad=True):
    pts = np.asarray(points2d, dtype=np.float64)
    pos = np.c_[pts, np.zeros(len(pts))]
    n = len(pts)
    cv = list(range(n))
    sizes = [n]
    if extra_quad:  # a quad beside it sharing no corners
        base = len(pos)
        pos = np.vstack([pos, [[5, 0, 0], [6, 0, 0], [6, 1, 0], [5, 1, 0]]])
        cv += [base, base + 1, base + 2, base + 3]
        sizes.append(4)
    cv = np.asarray(cv)
    uv = pos[cv, :2] @ np.asarray(A).T
    return pos, cv, np.asarray(sizes), uv, np.tile([0.0, 0.0, 1.0], (cv.size, 1))


@pytest.mark.parametrize(
    "points",
    [
        [(np.cos(a), np.sin(a)) for a in np.linspace(0, 2 * np.pi, 7)[:-1]],  # hexagon
        [(0, 0), (4, 0), (4, 3), (2, 1), (0, 3)],  # concave pentagon (a fan from 0 folds)
        [(0, 0), (1, 0), (2, 0), (2, 1), (1, 1), (0, 1)],  # collinear corners: zero-area fan triangles
    ],
)
def test_ngons_planar_affine_exact(points):
    pos, cv, sizes, uv, nrm = _ngon_mesh(points, SHEAR)
    f = compute_tangents(pos, cv, sizes, uv, nrm, method="LENGYEL", space="TEXTURE")
    inv = np.linalg.inv(SHEAR)
    np.testing.assert_allclose(f.tangent, np.tile([inv[0, 0], inv[1, 0], 0], (cv.size, 1)), atol=1e-12)
    np.testing.assert_allclose(f.bitangent, np.tile([inv[0, 1], inv[1, 1], 0], (cv.size, 1)), atol=1e-12)
    g = compute_tangents(pos, cv, sizes, uv, nrm, method="APPROXIMATE", space="TANGENT")
    assert np.isfinite(g.tangent).all() and np.allclose(np.linalg.norm(g.tangent, axis=1), 1)


def test_degenerate_uvs_take_neighbour_frames():
    m = plane(ROTATED, n=(3, 3))
    uv = m["uvs"].copy()
    uv[16:20] = uv[16]  # polygon 4 (the middle one) collapsed to one UV point
    f = compute_tangents(**{**mesh_args(m), "uvs": uv}, method="LENGYEL", space="TEXTURE")
    assert np.isfinite(f.tangent).all() and np.isfinite(f.bitangent).all()
    # its corners share no UV with the neighbours any more, yet take their frames
    np.testing.assert_allclose(f.tangent, m["S"], atol=1e-12)
    np.testing.assert_allclose(f.bitangent, m["T"], atol=1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_all_uvs_degenerate_falls_back_to_cheat(method):
    m = sphere_zone(8, 4)
    args = {**mesh_args(m), "uvs": np.zeros_like(m["uvs"])}
    g = compute_tangents(**args, method=method, space="TANGENT")
    c = compute_tangents(**args, method="CHEAT", space="TANGENT")
    np.testing.assert_allclose(g.tangent, c.tangent, atol=1e-12)
    f = compute_tangents(**args, method=method, space="TEXTURE")
    assert np.isfinite(f.tangent).all() and (np.linalg.norm(f.tangent, axis=1) > 0.5).all()


@pytest.mark.parametrize("method", METHODS)
def test_tangent_space_is_orthonormal_on_a_noisy_mesh(method):
    rng = np.random.default_rng(3)
    m = sphere_zone(16, 8)
    pos = m["positions"] + rng.normal(scale=0.05, size=m["positions"].shape)
    uv = m["uvs"] + rng.normal(scale=0.01, size=m["uvs"].shape)
    nrm = m["normals"] + rng.normal(scale=0.2, size=m["normals"].shape)
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    uv[:8] = uv[0]  # a few degenerate UV polygons too
    g = compute_tangents(pos, m["corner_verts"], m["poly_sizes"], uv, nrm, method=method, space="TANGENT")
    for v in (g.tangent, g.bitangent):
        assert np.isfinite(v).all()
        np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(np.einsum("ij,ij->i", v, nrm), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", g.tangent, g.bitangent), 0.0, atol=1e-12)
    np.testing.assert_allclose(g.bitangent, g.sign[:, None] * np.cross(nrm, g.tangent), atol=1e-12)
    assert set(np.unique(g.sign)) <= {-1.0, 1.0}


def test_mirror_seam_with_continuous_uvs_keeps_halves_apart():
    # Plane x in [-1, 1], s = |x|: the UVs are continuous across x = 0, the
    # seam corners share position, UV and normal, only the handedness differs.
    from tangent_meshes import grid

    st, cv, sizes = grid(4, 2, s0=-1.0, s1=1.0)
    pos = np.c_[st, np.zeros(len(st))]
    uv = np.c_[np.abs(st[:, 0]), st[:, 1]][cv]
    nrm = np.tile([0.0, 0.0, 1.0], (cv.size, 1))
    f = compute_tangents(pos, cv, sizes, uv, nrm, method="LENGYEL", space="TEXTURE")
    left = np.repeat(np.arange(8) % 4 < 2, 4)  # polygons with x < 0
    np.testing.assert_allclose(f.tangent[left], np.tile([-1.0, 0, 0], (left.sum(), 1)), atol=1e-12)
    np.testing.assert_allclose(f.tangent[~left], np.tile([1.0, 0, 0], ((~left).sum(), 1)), atol=1e-12)
    assert np.all(f.sign[left] == -1) and np.all(f.sign[~left] == 1)
    a = compute_tangents(pos, cv, sizes, uv, nrm, method="APPROXIMATE", space="TANGENT")
    np.testing.assert_allclose(a.tangent[left], f.tangent[left], atol=1e-12)


def test_shared_corners_share_a_frame_and_seams_split():
    m = sphere_zone(12, 6)
    f = compute_tangents(**mesh_args(m), method="LENGYEL", space="TEXTURE")
    cv, uv = m["corner_verts"], m["uvs"]
    key = cv * 1000 + np.round(uv[:, 0] * 100).astype(int)  # vertex + side of the seam
    for k in np.unique(key):
        sel = key == k
        assert np.ptp(f.tangent[sel], axis=0).max() < 1e-12
    # the seam vertices: s = 0 and s = 1 corners at one position get one-sided frames
    at0 = (uv[:, 0] == 0) & (np.abs(uv[:, 1] - 0.5) < 0.01)
    at1 = (uv[:, 0] == 1) & (np.abs(uv[:, 1] - 0.5) < 0.01)
    assert at0.any() and at1.any()
    assert angle_deg(f.tangent[at0][:1], f.tangent[at1][:1])[0] > 10


def test_bad_input_raises_mesh_error():
    with pytest.raises(MeshError, match="no faces"):
        compute_tangents(np.zeros((0, 3)), [], [], np.zeros((0, 2)), np.zeros((0, 3)))
    with pytest.raises(MeshError, match="fewer than 3"):
        compute_tangents(np.eye(3), [0, 1], [2], np.zeros((2, 2)), np.zeros((2, 3)))
    with pytest.raises(MeshError, match="NaN"):
        compute_tangents(np.eye(3), [0, 1, 2], [3], np.full((3, 2), np.nan), np.ones((3, 3)))
    with pytest.raises(ValueError, match="method"):
        compute_tangents(np.eye(3), [0, 1, 2], [3], np.zeros((3, 2)), np.ones((3, 3)), method="MIKK")
