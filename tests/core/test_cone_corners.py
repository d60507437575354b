# SPDX-License-Identifier: GPL-3.0-or-later
"""CONE's OSL reads: one Closest read of the min-corner image is ``sphere_trace.min_corners``,
and the early exit leaves the fixed-count cone steps where they were (to a stated tolerance)."""

import numpy as np
import pytest
from relief_maps import noise_steps

from addon.core import distance as dist
from addon.core import raymarch as rm
from addon.core.constants import CONE_EXIT
from addon.core.sphere_trace import closest_read, cone_step, min_corner_image, min_corner_uv, min_corners

#: Measured on these maps (20000 rays, 15 to 80 deg, 16 and 32 steps): the early exit moves the hit by
#: at most 3.8e-4 texel (99th percentile 1.4e-4): a stop within CONE_EXIT of the relief, then the
#: geometric convergence the skipped steps would have added.
EXIT_TEXELS_MAX = 1e-3
EXIT_TEXELS_P99 = 3e-4


def _walls(rows, cols):
    """Thin walls one texel wide, in both directions."""
    h = np.zeros((rows, cols))
    h[:, ::9] = 1.0
    h[::11, :] = 0.8
    return h


def _border_uvs(rows, cols, rng, k=4000):
    """Random UVs over three tiles, plus points on and a hair either side of the image borders
    and of texel centres (where a footprint's first texel changes)."""
    s = rng.uniform(-1.0, 2.0, k)
    t = rng.uniform(-1.0, 2.0, k)
    edges_s = np.concatenate([np.array([0.0, 1.0, 0.5 / cols, 1.0 - 0.5 / cols]),
                              (np.arange(cols) + 0.5) / cols])
    edges_t = np.concatenate([np.array([0.0, 1.0, 0.5 / rows, 1.0 - 0.5 / rows]),
                              (np.arange(rows) + 0.5) / rows])
    near_s = np.concatenate([edges_s + d for d in (-1e-7, 1e-7, -0.25 / cols, 0.25 / cols)])
    near_t = np.concatenate([edges_t + d for d in (-1e-7, 1e-7, -0.25 / rows, 0.25 / rows)])
    gs, gt = np.meshgrid(near_s, near_t)
    return np.concatenate([s, gs.ravel()]), np.concatenate([t, gt.ravel()])


@pytest.mark.parametrize("wrap", ["repeat", "clamp"])
@pytest.mark.parametrize("shape", [(7, 11), (16, 16), (1, 5)])
def test_one_closest_read_is_min_corners(wrap, shape):
    rng = np.random.default_rng(sum(shape))
    cones = rng.uniform(1.0, 32.0, shape)
    m, transform = min_corner_image(cones, wrap)
    rows, cols = shape
    assert m.dtype == np.float32 and m.shape == (shape if wrap == "repeat" else (rows + 1, cols + 1))
    s, t = _border_uvs(rows, cols, rng)
    got = closest_read(m, *min_corner_uv(s, t, transform), wrap=wrap)
    want = min_corners(cones, s, t, wrap)
    # Exact up to float32 storage; a point exactly on a texel centre may pick the footprint to either
    # side (both have the centre's texel, whose bilinear weight is 1 there), so those are excluded.
    x = s * cols - 0.5
    y = (1.0 - t) * rows - 0.5
    tie = (np.abs(x - np.round(x)) < 1e-6) | (np.abs(y - np.round(y)) < 1e-6)
    assert (~tie).sum() > 4000
    np.testing.assert_allclose(got[~tie], want[~tie].astype(np.float32), rtol=0, atol=0)


def test_the_clamp_image_covers_the_ring_beyond_the_edges():
    """A clamped footprint that starts before the image (or past its end) is the edge texels'."""
    cones = np.array([[1.0, 5.0, 9.0], [2.0, 6.0, 3.0]])
    m, _ = min_corner_image(cones, "clamp")
    assert m[0, 0] == 1.0 and m[0, 3] == 9.0 and m[2, 0] == 2.0 and m[2, 3] == 3.0
    assert m[1, 1] == 1.0 and m[1, 3] == 3.0  # min(9, 3) down the right edge
    r, _ = min_corner_image(cones, "repeat")
    assert r[1, 2] == 1.0  # wraps to column 0 and row 0: min(3, 2, 9, 1)
    with pytest.raises(ValueError, match="wrap"):
        min_corner_image(cones, "mirror")


@pytest.mark.parametrize("wrap", ["repeat", "clamp"])
@pytest.mark.parametrize("kind", ["noise", "walls"])
def test_early_exit_keeps_the_hit(wrap, kind):
    h = noise_steps(40, 48, 3, top_column=False) if kind == "noise" else _walls(48, 40)
    cones = dist.cone_ratios(h, 32, wrap=wrap)
    assert cones.min() >= 1.0  # the bound the exit's argument rests on (heights in [0, 1])
    rng = np.random.default_rng(5)
    k = 6000
    uv0 = rng.uniform(-0.2, 1.2, (k, 2))
    el = np.radians(rng.uniform(15.0, 80.0, k))
    az = rng.uniform(0.0, 2.0 * np.pi, k)
    e = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1)
    v = rm.view_to_texture(e, (2.0, 0, 0), (0, 2.0, 0), (0, 0, 1))
    for steps in (16, 32):
        full = cone_step(h, cones, 0.1, 1.0, uv0, v, steps=steps, wrap=wrap)[0]
        early = cone_step(h, cones, 0.1, 1.0, uv0, v, steps=steps, wrap=wrap, exit_tolerance=CONE_EXIT)[0]
        err = np.abs(full - early).max(axis=1) * max(h.shape)
        assert err.max() < EXIT_TEXELS_MAX and np.percentile(err, 99) < EXIT_TEXELS_P99, (steps, err.max())
    # The exit does something: with a loose tolerance the hits move (the test can fail).
    loose = cone_step(h, cones, 0.1, 1.0, uv0, v, steps=32, wrap=wrap, exit_tolerance=0.05)[0]
    assert np.abs(loose - full).max() * max(h.shape) > 10 * EXIT_TEXELS_MAX
