# SPDX-License-Identifier: GPL-3.0-or-later
"""Sun-disc shadows, the light split and the live light drivers (addon/blender/lighting.py).

The DISC shadow of the node groups is checked pixel by pixel against
core/sunlight.sun_shadow at the reference's hits (itself checked against rays
shot into the disc in tests/core/test_sunlight.py); the materials' drivers
against the light they follow after it moves; the split weight against the
Lambertian split of core/sunlight.light_weight.
"""

import bpy
import numpy as np
import pytest

import parallax_harness as ph
import specs
from addon.blender import lighting, materials
from addon.blender.nodes import light_split
from addon.blender.nodes import parallax as px
from addon.core import raymarch, sunlight
from addon.spec import Lighting, March, MaterialSpec, NormalSource, Shadow

H, M = 0.15, 1.0
STEPS, MIN_STEPS = 16, 4


def _height():
    yy, xx = np.mgrid[0:32, 0:32] / 32.0
    h = 0.5 + 0.5 * np.sin(2 * np.pi * xx * 2) * np.cos(2 * np.pi * yy * 2)
    h[8:16, 8:16] = 0.0
    h[20:22, :] = 1.0  # a thin wall: a long shadow with a penumbra
    return h.astype(np.float32)


def _spec(img, mode="DISC", sun_angle=0.2, **kw):
    return MaterialSpec("POM", img, height_scale=H, midlevel=M,
                        march=March(steps=STEPS, min_steps=MIN_STEPS, sampling="LINEAR"),
                        shadow=Shadow(mode, steps=24, sun_angle=sun_angle, **kw))


def _material(group, inputs):
    return specs.group_material(group, {"Height Scale": H, "Midlevel": M, **inputs})


@pytest.mark.parametrize("sun_angle", [0.01, 0.25])
def test_disc_shadow_matches_reference(clean_blender, tmp_path, sun_angle):
    hgt = _height()
    sc = ph.build_plane_scene(elevation_deg=45.0, resolution=(48, 48))
    img, _ = ph.height_image(hgt, tmp_path)
    light = np.array([0.9, 0.2, 0.35])
    light /= np.linalg.norm(light)
    g = px.ensure_parallax_group(_spec(img, sun_angle=sun_angle).with_(normal=NormalSource(tangent_source="ATTRIBUTE")))
    assert "Sun Angle" in g.interface.items_tree
    mat, node = _material(g, {"Light Direction": tuple(light), "Shadow Steps": 24, "Sun Angle": sun_angle,
                              "Steps": STEPS, "Min Steps": MIN_STEPS})
    out = ph.render_emission(sc, mat, node.outputs["Shadow"], "CYCLES", tmp_path / "disc.exr")[..., 0]
    ref = ph.reference(sc, "POM", hgt, H, M, steps=STEPS, min_steps=MIN_STEPS)
    valid = ref.valid & np.isfinite(ref.depth)
    l_ts = raymarch.view_to_texture(light, sc.S, sc.T, sc.N)
    lit = sunlight.sun_shadow(hgt, H, M, ref.uv[valid], np.repeat(l_ts, valid.sum(), 0), sun_angle=sun_angle,
                              steps=24)
    diff = np.abs(out[valid] - lit)
    assert 0.1 < lit.mean() < 0.95
    penumbra = (lit > 0.05) & (lit < 0.95)
    if sun_angle > 0.1:
        assert penumbra.mean() > 0.05  # a wide sun: soft edges to check
    # Hits that land a texel apart (POM's chord at an occlusion edge) differ; the rest agree.
    assert np.median(diff) < 1e-3 and np.mean(diff > 0.05) < 0.04, (np.median(diff), np.mean(diff > 0.05))


def _sun_scene():
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    obj = bpy.context.active_object
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    bpy.context.scene.collection.objects.link(sun)
    sun.rotation_euler = (0.4, 0.3, 0.0)
    world = bpy.data.worlds.new("W")
    if world.node_tree is None:
        world.use_nodes = True
    bpy.context.scene.world = world
    return obj, sun, world


def test_material_follows_the_light_live(clean_blender, tmp_path):
    obj, sun, world = _sun_scene()
    img, _ = ph.height_image(_height(), tmp_path)
    spec = _spec(img, light=sun).with_(lighting=Lighting(occlusion="HEIGHT"))
    mat = materials.build_material(obj, spec)
    node = materials.parallax_node(mat)
    splits = [n for n in mat.node_tree.nodes if n.label == "BumpKit Light Split"]
    assert splits and set(mat["bumpkit_driven"].split(", ")) == {"Light Direction", "Sun Angle", "Sun Strength",
                                                                  "World Radiance"}
    bg = next(n for n in world.node_tree.nodes if n.bl_idname == "ShaderNodeBackground")
    for rot, angle, energy, grey, strength in (((0.4, 0.3, 0.0), 0.1, 2.0, 0.25, 1.0),
                                               ((1.1, -0.5, 0.7), 0.4, 5.0, 0.5, 0.5)):
        sun.rotation_euler = rot
        sun.data.angle = angle
        sun.data.energy = energy
        bg.inputs["Color"].default_value = (grey, grey, grey, 1.0)
        bg.inputs["Strength"].default_value = strength
        bpy.context.view_layer.update()
        z_axis = np.array(sun.matrix_world.col[2][:3])
        for n in [node] + splits:
            assert np.allclose(n.inputs["Light Direction"].default_value, z_axis, atol=1e-6)
        assert node.inputs["Sun Angle"].default_value == pytest.approx(angle, abs=1e-6)
        for s in splits:
            assert s.inputs["Sun Strength"].default_value == pytest.approx(energy, rel=1e-6)
            assert s.inputs["World Radiance"].default_value == pytest.approx(grey * strength, rel=1e-5)
    sun.hide_render = True
    bpy.context.view_layer.update()
    assert splits[0].inputs["Sun Strength"].default_value == 0.0


def test_point_light_direction_is_from_the_object(clean_blender, tmp_path):
    obj, _sun, _world = _sun_scene()
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", "POINT"))
    bpy.context.scene.collection.objects.link(lamp)
    lamp.location = (3.0, -1.0, 2.0)
    obj.location = (0.5, 0.5, 0.0)
    bpy.context.view_layer.update()
    img, _ = ph.height_image(_height(), tmp_path)
    mat = materials.build_material(obj, _spec(img, light=lamp))
    node = materials.parallax_node(mat)
    lamp.location = (-2.0, 1.0, 4.0)
    bpy.context.view_layer.update()
    assert np.allclose(node.inputs["Light Direction"].default_value, (-2.5, 0.5, 4.0), atol=1e-6)


def test_split_weight_renders_the_lambertian_split(clean_blender, tmp_path):
    """The split group, rendered as emission, against core/sunlight.light_weight on a grid of inputs."""
    sc = ph.build_plane_scene(elevation_deg=90.0, resolution=(8, 8))
    rng = np.random.default_rng(3)
    cases = [(rng.random(), rng.random(), rng.normal(size=3), rng.normal(size=3), 4 * rng.random(), rng.random(),
              rng.random() * (i % 2)) for i in range(6)]
    group = light_split.ensure_split_group()
    for shadow, occ, n, l, e, w, albedo in cases:
        mat = bpy.data.materials.new("split")
        nt = mat.node_tree
        nt.nodes.clear()
        node = nt.nodes.new("ShaderNodeGroup")
        node.node_tree = group
        for k, v in (("Shadow", shadow), ("Occlusion", occ), ("Normal", tuple(n)), ("Light Direction", tuple(l)),
                     ("Sun Strength", e), ("World Radiance", w), ("Albedo", albedo)):
            node.inputs[k].default_value = v
        out = ph.render_emission(sc, mat, node.outputs["Weight"], "CYCLES", tmp_path / "split.exr")
        out = out[..., 0][out[..., 3] > 0.999]
        assert out.size > 10
        cos_l = float(np.dot(n, l) / np.linalg.norm(n) / np.linalg.norm(l))
        # The plane faces +Z (object = world): the bounce's open ground sees the sun at l.z.
        want = float(sunlight.light_weight(shadow, occ, cos_l, e, w, albedo=albedo, cos_ground=l[2] / np.linalg.norm(l),
                                           cos_tilt=n[2] / np.linalg.norm(n), terminator=light_split.terminator_model()))
        assert np.allclose(out, want, rtol=2e-3, atol=2e-3), (out.mean(), want)


def test_occlusion_and_disc_refused_where_they_cannot_work(clean_blender, tmp_path):
    from addon.core.errors import BumpKitError

    img, _ = ph.height_image(_height(), tmp_path)
    with pytest.raises(BumpKitError, match="occlusion"):
        MaterialSpec("BUMP", img, lighting=Lighting(occlusion="HEIGHT")).check()
    with pytest.raises(BumpKitError, match="NODES"):
        MaterialSpec("POM", img, march=March(engine="OSL"), shadow=Shadow("DISC")).check()
    with pytest.raises(BumpKitError, match="occlusion image"):
        Lighting(occlusion="MAP").check()
    with pytest.raises(BumpKitError, match="sun angle"):
        Shadow("DISC", sun_angle=-0.1).check()


@pytest.mark.parametrize("roughness", [0.3, 0.7])
def test_reflection_visibility_matches_reference(clean_blender, tmp_path, roughness):
    """The Reflection output: the glossy lobe's sky share (the horizon along the azimuth of the eye
    mirrored about the shading normal, the lobe's spread from the Roughness input) against
    core/sunlight.reflection_share toward that direction."""
    hgt = _height()
    sc = ph.build_plane_scene(elevation_deg=35.0, resolution=(48, 48))
    img, _ = ph.height_image(hgt, tmp_path)
    spec = _spec(img).with_(normal=NormalSource(tangent_source="ATTRIBUTE"), lighting=Lighting(occlusion="HEIGHT"))
    g = px.ensure_parallax_group(spec)
    assert "Reflection" in g.interface.items_tree
    assert "Reflection" not in px.ensure_parallax_group(_spec(img).with_(
        normal=NormalSource(tangent_source="ATTRIBUTE"))).interface.items_tree
    mat, node = _material(g, {"Light Direction": (0.0, 0.0, 1.0), "Shadow Steps": 24, "Sun Angle": 0.2,
                              "Steps": STEPS, "Min Steps": MIN_STEPS, "Roughness": roughness})
    out = ph.render_emission(sc, mat, node.outputs["Reflection"], "CYCLES", tmp_path / "refl.exr")[..., 0]
    ref = ph.reference(sc, "POM", hgt, H, M, steps=STEPS, min_steps=MIN_STEPS)
    valid = ref.valid & np.isfinite(ref.depth)
    _uv0, view_ts, _hit, _cos = sc.rays()
    v = view_ts[valid]
    n_hat = np.asarray(sc.N, float) / np.linalg.norm(sc.N)
    eye = v[:, :1] * np.asarray(sc.S, float) + v[:, 1:2] * np.asarray(sc.T, float) + v[:, 2:] * n_hat
    eye /= np.linalg.norm(eye, axis=1, keepdims=True)
    n = raymarch.surface_normal(hgt, H, ref.uv[valid], sc.S, sc.T, sc.N)
    mirror = 2.0 * np.sum(n * eye, axis=1, keepdims=True) * n - eye
    r_ts = raymarch.view_to_texture(mirror, sc.S, sc.T, sc.N)
    seen = sunlight.reflection_share(hgt, H, M, ref.uv[valid], r_ts, roughness=roughness, steps=24)
    assert 0.2 < seen.mean() < 0.98 and np.mean(seen < 0.8) > 0.02   # some lobes meet the relief
    diff = np.abs(out[valid] - seen)
    assert np.median(diff) < 2e-3 and np.mean(diff > 0.05) < 0.05, (np.median(diff), np.mean(diff > 0.05))
