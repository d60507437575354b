# SPDX-License-Identifier: GPL-3.0-or-later
"""PPDM's exact finish and the steps that follow the texture, against the exact marcher."""

import numpy as np
import pytest

from addon.core import distance as dist
from addon.core import exact as ex
from addon.core import raymarch as rm
from addon.core import sphere_trace as st
from relief_maps import scanned, terraces, walls
from texture_rays import texture_rays

H, M = 0.08, 1.0


def grazing_rays(angle, tiling=1.0, n=40, azimuths=8):
    return texture_rays(angle, tiling, n, azimuths, phase=0.3)


def wrong_fraction(uv, truth, size):
    return np.mean(np.max(np.abs(uv - truth), axis=1) * size > 1.0)


@pytest.mark.parametrize("maker", [terraces, walls])
@pytest.mark.parametrize("slices,steps", [(16, 32), (32, 128)])
def test_ppdm_exact_finish_lands_on_the_surface_the_trace_stops_above(maker, slices, steps):
    size = 64
    h = maker(size, 21)
    uv0, v = grazing_rays(15)
    truth, _, _ = ex.exact(h, H, M, uv0, v)
    atlas, layout = dist.pack_atlas(dist.distance_volume(h, slices))
    published, _, _ = st.sphere_trace(atlas, layout, H, M, uv0, v, steps)
    finished, depth, _ = st.sphere_trace(atlas, layout, H, M, uv0, v, steps, height=h, finish_cells=10 ** 6)
    before, after = wrong_fraction(published, truth, size), wrong_fraction(finished, truth, size)
    assert before > 0.1, before  # the voxelised surface at grazing angles: far off
    assert after < 0.01, after
    # Every finished hit lies on the triangulated surface.
    np.testing.assert_allclose(ex.displace_grid(h).height(finished[:, 0], finished[:, 1]),
                               M - depth / H, atol=1e-9)


def test_ppdm_finish_with_a_cell_budget_stops_above_the_surface():
    h = walls(32, 3)
    uv0, v = grazing_rays(15)
    atlas, layout = dist.pack_atlas(dist.distance_volume(h, 16))
    grid = ex.displace_grid(h)
    for cells in (1, 4, 16):
        uv, depth, _ = st.sphere_trace(atlas, layout, H, M, uv0, v, 32, height=h, finish_cells=cells)
        # A ray that spends its budget ends on its path above (or on) the surface, never below it.
        assert np.all(-depth >= (grid.height(uv[:, 0], uv[:, 1]) - M) * H - 1e-12)


def test_finish_from_before_the_hit_equals_the_exact_hit():
    h = scanned(32, 4)
    uv0, v = grazing_rays(25)
    tau, _ = ex.intersect(ex.displace_grid(h), H, M, uv0, v)
    z_hit = (1 - M) * H - tau
    rng = np.random.default_rng(0)
    z_stop = z_hit + rng.uniform(0.0, 0.5, tau.shape) * H / 16  # a stop above the hit
    z = ex.finish(h, H, M, uv0, v, z_stop, H / 16)
    np.testing.assert_allclose(z, z_hit, atol=1e-12)


def test_finish_needs_the_height_map():
    h = walls(16, 1)
    atlas, layout = dist.pack_atlas(dist.distance_volume(h, 8))
    uv0, v = grazing_rays(45, n=4, azimuths=1)
    with pytest.raises(ValueError, match="height map"):
        st.sphere_trace(atlas, layout, H, M, uv0, v, 8, finish_cells=4)


# --- steps that follow the texture ---------------------------------------------------------------

def test_texel_steps_count_the_texels_crossed():
    v = np.array([[0.3, -0.4, 0.5]])
    # Crossed: max(|0.3|, |0.4|) / 0.5 * 0.08 * 100 texels = 6.4 -> 7 steps at one per texel.
    assert rm.texel_steps((100, 100), 0.08, v, 1.0, 1, 64)[0] == 7
    assert rm.texel_steps((100, 100), 0.08, v, 0.5, 1, 64)[0] == 13
    assert rm.texel_steps((100, 100), 0.08, v, 0.1, 1, 64)[0] == 64  # the user's maximum
    assert rm.texel_steps((100, 100), 0.08, v * [1, 1, 100], 1.0, 8, 64)[0] == 8  # the minimum
    with pytest.raises(ValueError, match="step_texels"):
        rm.texel_steps((8, 8), 0.1, v, 0.0, 1, 8)


def test_default_step_rule_is_unchanged():
    h = scanned(32, 9)
    uv0, v = grazing_rays(30, n=8, azimuths=4)
    for tech in ("RELIEF", "POM"):
        a = rm.march(tech, h, H, M, uv0, v)
        b = rm.march(tech, h, H, M, uv0, v, step_texels=None)
        np.testing.assert_array_equal(a[0], b[0])


@pytest.mark.parametrize("maker", [scanned, walls])
def test_steps_in_texels_keep_accuracy_under_tiling_where_fixed_steps_degrade(maker):
    h = maker(64, 5)

    def median_error(tiling, **kw):
        uv0, v = grazing_rays(25, tiling, n=16, azimuths=8)
        truth, _, _ = rm.relief(h, H, M, uv0, v, steps=4096, refine_steps=30, step_texels=0.125)
        uv, _, _ = rm.pom(h, H, M, uv0, v, **kw)
        return np.median(np.max(np.abs(uv - truth), axis=1) * 64)

    fixed = [median_error(k, min_steps=8, max_steps=32) for k in (1, 2, 4)]
    texel = [median_error(k, min_steps=8, max_steps=512, step_texels=0.5) for k in (1, 2, 4)]
    assert fixed[2] > 5 * fixed[0] + 0.01, fixed
    assert max(texel) < 2 * min(texel) + 0.005 and max(texel) < 0.05, texel
