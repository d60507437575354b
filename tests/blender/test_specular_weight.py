# SPDX-License-Identifier: GPL-3.0-or-later
"""The split's specular factor against Cycles' own Principled BSDF (core/specular.py).

A flat plane of black base colour (the specular alone) under a grey world and a sun, seen from
45 and 65 degrees off its normal. Scaling the Specular IOR Level by k dims a grazing lobe by much
less than k (the dielectric Fresnel of the smaller IOR still rises toward 1); the factor
``k ^ (1 / p)`` must dim it by k, and the split group's Specular output must give the lobe the
sun's light times the Shadow plus the world's times the Reflection visibility.
"""

import math

import numpy as np
import pytest

import flat_plane
from addon.blender import lighting
from addon.blender.nodes import light_split
from addon.core import specular

LEVEL = 0.5
ROUGHNESS = 0.5
F0 = 0.04 * 2.0 * LEVEL  # IOR 1.5 at level 0.5


def _spec_render(tmp_path, view_deg, level, sun_dir=None, sun=0.0, world=0.0, weight=None):
    sc, plane = flat_plane.scene(sun_dir, sun, world, view_deg=view_deg, size=20.0)
    mat, bsdf = flat_plane.principled(plane, albedo=0.0, ior=1.5, roughness=ROUGHNESS)
    bsdf.inputs["Specular IOR Level"].default_value = level
    if weight is not None:
        flat_plane.scale_input(mat, bsdf.inputs["Specular IOR Level"], weight(mat.node_tree).outputs["Specular"],
                               level)
    return flat_plane.render_mean(sc, tmp_path)


def test_level_factor_leaves_the_asked_share_of_the_lobe():
    """By the quadrature itself: the factor of core/specular.level_factor leaves k of the lobe's
    light (measured within 0.01 from k = 0.05 to 1, mu = 0.05 to 1), where the single power of the
    half F0 it replaced left 0.10 of a lobe seen at mu = 0.1 asked for 0.2."""
    for mu in (0.1, 0.25, 0.42, 0.7, 0.95):
        full = specular.ggx_albedo(mu, F0, ROUGHNESS)[0]
        for k in (0.1, 0.2, 0.5, 0.8):
            x = float(specular.level_factor(k, mu, ROUGHNESS, F0))
            assert specular.ggx_albedo(mu, x * F0, ROUGHNESS)[0] / full == pytest.approx(k, abs=0.015), (mu, k)
    p = specular.level_exponent(0.1, ROUGHNESS, F0)[0]
    former = specular.ggx_albedo(0.1, 0.2 ** (1.0 / p) * F0, ROUGHNESS)[0] / specular.ggx_albedo(0.1, F0, ROUGHNESS)[0]
    assert former < 0.14
    # Normal incidence: the reflectance is F0 itself, the exponent 1; grazing: far less.
    p0, _ = specular.exponent_fit(ROUGHNESS, F0)
    assert np.polyval(p0, 1.0) == pytest.approx(1.0, abs=0.05)
    assert np.polyval(p0, 0.3) < 0.45


@pytest.mark.parametrize("view, naive_excess", [(45.0, 0.04), (65.0, 0.12)])
def test_level_factor_dims_cycles_lobe_by_k(clean_blender, tmp_path, view, naive_excess):
    k = 0.3
    full = _spec_render(tmp_path, view, LEVEL, world=1.0)
    mu = math.cos(math.radians(view))
    dimmed = _spec_render(tmp_path, view, LEVEL * float(specular.level_factor(k, mu, ROUGHNESS, F0)), world=1.0)
    naive = _spec_render(tmp_path, view, LEVEL * k, world=1.0)
    assert dimmed / full == pytest.approx(k, abs=0.03)
    assert naive / full > k + naive_excess  # the level alone leaves a grazing lobe too bright


def test_level_factor_dims_a_grazing_lobe_in_cycles_as_asked(clean_blender, tmp_path):
    """Seen 80 degrees off the normal and asked for 0.15, Cycles' own lobe keeps 0.15; the single
    power of the half F0 that the factor replaced dimmed it far more."""
    view, k = 80.0, 0.15
    mu = math.cos(math.radians(view))
    full = _spec_render(tmp_path, view, LEVEL, world=1.0)
    dimmed = _spec_render(tmp_path, view, LEVEL * float(specular.level_factor(k, mu, ROUGHNESS, F0)), world=1.0)
    p = specular.level_exponent(mu, ROUGHNESS, F0)[0]
    former = _spec_render(tmp_path, view, LEVEL * k ** (1.0 / p), world=1.0)
    assert dimmed / full == pytest.approx(k, abs=0.03), dimmed / full
    assert former / full < k - 0.04, former / full


@pytest.mark.parametrize("shadow, reflection", [(0.2, 0.6), (0.9, 0.25)])
def test_split_specular_gives_the_shadowed_and_hidden_lobe(clean_blender, tmp_path, shadow, reflection):
    """Sun and world together: the weighted lobe is S (sun's light) + R (world's light), each
    rendered alone and unweighted as the reference."""
    view = 60.0
    sun_dir = (0.0, 0.6, 0.8)  # toward the sun: near the view's mirror direction, a highlight
    strength, world = 2.0, 0.5
    sun_alone = _spec_render(tmp_path, view, LEVEL, sun_dir=sun_dir, sun=strength)
    world_alone = _spec_render(tmp_path, view, LEVEL, world=world)

    def weight(nt):
        node = nt.nodes.new("ShaderNodeGroup")
        node.node_tree = light_split.ensure_split_group()
        view_p0, view_p1 = specular.exponent_fit(ROUGHNESS, F0)
        half_p0, half_p1 = specular.exponent_fit(0.0, F0)
        for name, c in zip(light_split.EXPONENT_SOCKETS + light_split.SLOPE_SOCKETS,
                           view_p0 + half_p0 + view_p1 + half_p1):
            node.inputs[name].default_value = c
        for key, value in (("Shadow", shadow), ("Reflection", reflection), ("Light Direction", sun_dir),
                           ("Sun Strength", strength), ("World Radiance", world), ("Roughness", ROUGHNESS),
                           ("F0", F0), ("Normal", (0.0, 0.0, 1.0))):
            node.inputs[key].default_value = value
        return node

    got = _spec_render(tmp_path, view, LEVEL, sun_dir=sun_dir, sun=strength, world=world, weight=weight)
    want = shadow * sun_alone + reflection * world_alone
    assert sun_alone > 0.2 * world_alone and world_alone > 0.2 * sun_alone  # both lights matter here
    assert got == pytest.approx(want, rel=0.06), (got, want, sun_alone, world_alone)
