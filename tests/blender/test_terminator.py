# SPDX-License-Identifier: GPL-3.0-or-later
"""Cycles' bump terminator term against Cycles itself, and the light split that divides it out.

A flat plane faces +Z under an orthographic camera; its diffuse closure gets a constant normal
tilted by ``d`` from the polygon's. Cycles fades the light on such a normal (core/sunlight.py's
docstring: GGX shadowing from Blender 4.5, a cubic before); the renders here are the reference
for :func:`core.sunlight.terminator_term` and :func:`core.sunlight.terminator_world_factor`, and
the split group's weight must turn the closure's light back into what a Lambertian surface of that
normal gets: ``rho (S E cos_l / pi + A W)``. The former denominator (no fade, ``(1 + cos d) / 2``
of the sky) is 10 % off at a tilt of 40 degrees, so each check can fail.
"""

import math

import numpy as np
import pytest

import flat_plane
from addon.blender import lighting
from addon.blender.nodes import light_split
from addon.core import sunlight

ALBEDO = 0.5


def _scene(sun_dir=None, sun_strength=0.0, world=0.0):
    return flat_plane.scene(sun_dir, sun_strength, world)


def _material(plane, normal, weight=None):
    """A Principled BSDF without specular (IOR 1), albedo ALBEDO (times ``weight``'s output)."""
    mat, bsdf = flat_plane.principled(plane, normal, ALBEDO)
    if weight is not None:
        flat_plane.scale_input(mat, bsdf.inputs["Base Color"], weight(mat.node_tree).outputs["Weight"], ALBEDO)
    return mat


def _render(scene, tmp_path):
    return flat_plane.render_mean(scene, tmp_path)


def _tilted(deg):
    r = math.radians(deg)
    return (math.sin(r), 0.0, math.cos(r))


@pytest.mark.parametrize("tilt", [20.0, 40.0, 60.0])
def test_world_through_a_tilted_normal(clean_blender, tmp_path, tilt):
    scene, plane = _scene(world=1.0)
    _material(plane, _tilted(tilt))
    got = _render(scene, tmp_path) / ALBEDO
    model = light_split.terminator_model()
    want = float(sunlight.terminator_world_factor(math.cos(math.radians(tilt)), model))
    assert got == pytest.approx(want, rel=0.01, abs=0.003), (model, got, want)
    # Not the sky view factor alone: the fade is what the split must divide out.
    assert abs(got - (1.0 + math.cos(math.radians(tilt))) / 2.0) > 0.02


@pytest.mark.parametrize("elevation", [10.0, 30.0, 60.0, 90.0, 120.0])
def test_sun_through_a_tilted_normal(clean_blender, tmp_path, elevation):
    """A tilt of 40 degrees toward +X, the sun in the XZ plane at ``elevation`` from +X."""
    e = math.radians(elevation)
    l = np.array([math.cos(e), 0.0, math.sin(e)])
    scene, plane = _scene(sun_dir=tuple(l), sun_strength=math.pi)
    n = np.array(_tilted(40.0))
    _material(plane, tuple(n))
    got = _render(scene, tmp_path) / ALBEDO
    fade = float(sunlight.terminator_term(l[2], float(n @ l), n[2], light_split.terminator_model()))
    assert got == pytest.approx(max(0.0, float(n @ l)) * fade, rel=0.01, abs=0.003)


def test_fade_is_one_without_tilt_and_zero_under_the_surface():
    for model in sunlight.TERMINATOR_MODELS:
        assert sunlight.terminator_term(0.3, 0.3, 1.0, model) == pytest.approx(1.0)
        assert sunlight.terminator_term(-0.1, 0.4, 0.8, model) == 0.0
        assert sunlight.terminator_term(0.2, -0.1, 0.8, model) == 0.0
        assert sunlight.terminator_world_factor(1.0, model) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="terminator"):
        sunlight.terminator_term(0.3, 0.3, 1.0, "PHONG")


def test_world_factor_against_a_monte_carlo_integral():
    """The table against an independent estimate: random directions over the upper hemisphere."""
    rng = np.random.default_rng(11)
    w = rng.normal(size=(400000, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    w[:, 2] = np.abs(w[:, 2])
    for model in ("GGX", "CUBIC"):
        for deg in (15.0, 45.0, 75.0):
            n = np.array(_tilted(deg))
            cn = w @ n
            g = sunlight.terminator_term(w[:, 2], cn, n[2], model)
            mc = 2.0 * np.mean(np.maximum(cn, 0.0) * g)  # uniform pdf 1 / (2 pi), over pi
            assert sunlight.terminator_world_factor(n[2], model) == pytest.approx(mc, abs=4e-3), (model, deg)


@pytest.mark.parametrize("tilt, elevation", [(40.0, 25.0), (55.0, 70.0)])
def test_split_weight_gives_lambertian_light_on_a_tilted_normal(clean_blender, tmp_path, tilt, elevation):
    """The split's Weight on the base colour: the closure then returns rho (S E cos_l / pi + A W)."""
    e = math.radians(elevation)
    l = np.array([math.cos(e), 0.3, math.sin(e)])
    l /= np.linalg.norm(l)
    strength, world, shadow, occ = 2.0, 0.4, 0.7, 0.8
    scene, plane = _scene(sun_dir=tuple(l), sun_strength=strength, world=world)
    n = np.array(_tilted(tilt))

    def weight(nt):
        node = nt.nodes.new("ShaderNodeGroup")
        node.node_tree = light_split.ensure_split_group()
        for k, v in (("Shadow", shadow), ("Occlusion", occ), ("Normal", tuple(n)), ("Light Direction", tuple(l)),
                     ("Sun Strength", strength), ("World Radiance", world)):
            node.inputs[k].default_value = v
        return node

    _material(plane, tuple(n), weight)
    got = _render(scene, tmp_path)
    want = ALBEDO * (shadow * strength * max(0.0, float(n @ l)) / math.pi + occ * world)
    assert got == pytest.approx(want, rel=0.015), (got, want)


def test_table_image_is_never_a_users_and_comes_back_when_removed(clean_blender):
    import bpy

    from addon.core.errors import BumpKitError

    model = light_split.terminator_model()
    mine = bpy.data.images.new(f"BumpKit Terminator World {model}", 4, 4)
    with pytest.raises(BumpKitError, match="not a BumpKit table"):
        light_split.ensure_split_group()
    assert lighting.BAKED_PROP not in mine
    mine.name = "mine"
    group = light_split.ensure_split_group()
    node = next(n for n in group.nodes if n.label == light_split.TERMINATOR_TABLE_LABEL)
    table = node.image
    assert table.size[0] == sunlight.WORLD_TABLE_SIZE and table.packed_file is not None
    bpy.data.images.remove(table)  # removed by hand: the next build makes it again
    group = light_split.ensure_split_group()
    node = next(n for n in group.nodes if n.label == light_split.TERMINATOR_TABLE_LABEL)
    assert node.image is not None and node.image.name == f"BumpKit Terminator World {model}"
