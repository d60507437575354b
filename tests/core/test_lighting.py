# SPDX-License-Identifier: GPL-3.0-or-later
"""core/lighting.py: the exact form equals object-space lighting, the lecture's rows only for orthonormal frames."""

import numpy as np
import pytest

from addon.core import lighting


def _random_frames(rng, n):
    S = rng.normal(size=(n, 3))
    T = rng.normal(size=(n, 3))
    N = np.cross(S, T) + 0.4 * rng.normal(size=(n, 3))
    return S, T, N / np.linalg.norm(N, axis=1, keepdims=True)


def _brute_object_normal(n_tex, S, T, N):
    """Normal of the surface P + z N with z = -n'_x/n'_z s - n'_y/n'_z t: cross of its tangents."""
    zs, zt = -n_tex[..., 0] / n_tex[..., 2], -n_tex[..., 1] / n_tex[..., 2]
    n = np.cross(S + zs[..., None] * N, T + zt[..., None] * N)
    n *= np.sign(np.sum(n * N, axis=-1))[..., None]
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def test_object_normal_is_the_height_field_normal():
    rng = np.random.default_rng(3)
    S, T, N = _random_frames(rng, 200)
    n_tex = np.c_[rng.normal(size=(200, 2)), rng.uniform(0.3, 1.0, 200)]
    got = lighting.texture_normal_to_object(n_tex, S, T, N)
    got *= np.sign(np.sum(got * N, axis=-1))[..., None]  # mirrored frames: the covector flips with det
    np.testing.assert_allclose(got, _brute_object_normal(n_tex, S, T, N), atol=1e-10)


def test_inverse_form_is_exact_for_any_frame():
    rng = np.random.default_rng(4)
    S, T, N = _random_frames(rng, 500)
    det = np.sum(S * np.cross(T, N), axis=1)
    S[det < 0] *= -1  # right-handed frames: the map's normal faces along N
    n_tex = np.c_[rng.normal(size=(500, 2)), rng.uniform(0.3, 1.0, 500)]
    L, V = rng.normal(size=(500, 3)), rng.normal(size=(500, 3))
    d, s = lighting.texture_space_lighting(n_tex, S, T, N, L, V, 20.0, form="INVERSE")
    n = _brute_object_normal(n_tex, S, T, N)
    Lh = L / np.linalg.norm(L, axis=1, keepdims=True)
    Hh = Lh + V / np.linalg.norm(V, axis=1, keepdims=True)
    Hh /= np.linalg.norm(Hh, axis=1, keepdims=True)
    np.testing.assert_allclose(d, np.maximum(np.sum(n * Lh, axis=1), 0), atol=1e-10)
    np.testing.assert_allclose(s, np.maximum(np.sum(n * Hh, axis=1), 0) ** 20, atol=1e-10)


def test_rows_form_exact_only_for_orthonormal_frames():
    rng = np.random.default_rng(5)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    S, T, N = q[:, 0], q[:, 1], q[:, 2]
    n_tex = np.c_[rng.normal(size=(100, 2)) * 0.5, np.ones(100)]
    L, V = rng.normal(size=(100, 3)), rng.normal(size=(100, 3))
    for a, b in zip(lighting.texture_space_lighting(n_tex, S, T, N, L, V, 12.0, form="ROWS"),
                    lighting.object_space_lighting(n_tex, S, T, N, L, V, 12.0)):
        np.testing.assert_allclose(a, b, atol=1e-12)
    assert lighting.rows_error((1, 0, 0), (0, 1, 0))[0] < 1e-12
    # stretched and sheared frames: the rows form is off by a visible amount
    assert lighting.rows_error((2, 0, 0), (0, 1, 0))[0] > 0.3
    shear = np.radians(20)
    assert lighting.rows_error((1, 0, 0), (np.sin(shear), np.cos(shear), 0))[0] > 0.1


def test_unknown_form():
    with pytest.raises(ValueError):
        lighting.texture_space_lighting((0, 0, 1), (1, 0, 0), (0, 1, 0), (0, 0, 1), (0, 0, 1), (0, 0, 1),
                                        form="COLUMNS")
