# SPDX-License-Identifier: GPL-3.0-or-later
"""Parallax-family node groups against the numpy reference (addon/core/raymarch.py).

Renders the groups' outputs as emission to float EXR (tests/parallax_harness.py)
and compares them per pixel with the reference marched along the same camera
rays. Pixels off the rendered plane (alpha < 1; the reference plane is
unbounded) and on depth discontinuities are excluded and counted.

Bounds (measured with bpy 5.0.1 on this machine, then given headroom):
* Cycles, 1 sample: the same float32 arithmetic as the reference; median UV
  error ~2e-5, p99 ~2e-4; the max (4e-3 for POM at 20 degrees) comes from
  Cycles' ~0.05 px sample offset flipping a step decision next to a crossing.
  Bound: median 1e-4, p99 1e-3, max 0.01.
* Eevee writes its render in half floats (spacing 1/2048 near 1, so about
  5e-4 on the plain UV). With Linear height reads (sampling LINEAR) its
  texture filtering blurs the height where the shifted UV's derivatives are
  large: anisotropic filtering (a user preference, 2x by default, switched
  off here) across occlusion edges, mipmaps at grazing angles (p99 0.02 at
  20 degrees). LINEAR at 45 degrees: median 2.4e-4, p99 3.2e-3, max 9e-3;
  bound median 1e-3, p99 6e-3, max 0.03. EXACT reads (four Closest taps,
  unfiltered, immune to both) at 20 degrees: median 2.3e-4, p99 <= 8e-4,
  max 0.022 (PARALLAX, one pixel at an edge); bound p99 2e-3, max 0.03.
"""

import math
import os

import bpy
import numpy as np
import pytest

from specs import group_spec, spec
from addon.spec import NormalSource
import parallax_harness as ph
from addon.core import raymarch
from addon.blender.nodes import common, parallax as px

H, M = 0.15, 1.0
STEPS, MIN_STEPS, REFINE = 16, 4, 5
OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "out", "test_parallax_nodes")


def _height():
    yy, xx = np.mgrid[0:32, 0:32] / 32.0
    h = 0.5 + 0.5 * np.sin(2 * np.pi * xx * 2) * np.cos(2 * np.pi * yy * 2)
    h[8:16, 8:16] = 0.0  # a carved square: depth discontinuities
    return h.astype(np.float32)


def _material(group, inputs=None, uv_map=""):
    mat = bpy.data.materials.new("BumpKit test")
    nt = mat.node_tree
    nt.nodes.clear()
    uvn = nt.nodes.new("ShaderNodeUVMap")
    uvn.uv_map = uv_map
    node = nt.nodes.new("ShaderNodeGroup")
    node.node_tree = group
    nt.links.new(uvn.outputs["UV"], node.inputs["UV"])
    values = {"Height Scale": H, "Midlevel": M}
    values.update(inputs or {})
    for k, v in values.items():
        node.inputs[k].default_value = v
    return mat, node


def _render(sc, group, engine, tmp_path, tag, output="UV", inputs=None):
    mat, node = _material(group, inputs)
    if output != "Normal":
        return ph.render_emission(sc, mat, node.outputs[output], engine, tmp_path / f"{tag}.exr")
    # Eevee clamps negative emission to 0: render (n + 1) / 2 and decode.
    enc = mat.node_tree.nodes.new("ShaderNodeVectorMath")
    enc.operation = "MULTIPLY_ADD"
    enc.inputs[1].default_value = (0.5, 0.5, 0.5)
    enc.inputs[2].default_value = (0.5, 0.5, 0.5)
    mat.node_tree.links.new(node.outputs["Normal"], enc.inputs[0])
    out = ph.render_emission(sc, mat, enc.outputs["Vector"], engine, tmp_path / f"{tag}.exr")
    out[..., :3] = out[..., :3] * 2.0 - 1.0
    return out


def _compare(rendered, ref):
    ref.valid &= rendered[..., 3] > 0.999
    return ph.compare_uv(rendered, ref)


def _preview(name, rgb):
    os.makedirs(OUT, exist_ok=True)
    ph.save_preview(os.path.join(OUT, name + ".png"), rgb)


def _group(technique, img, **kw):
    kw.setdefault("tangent_source", "ATTRIBUTE")
    return px.ensure_parallax_group(group_spec(technique, img, steps=STEPS, min_steps=MIN_STEPS, refine_steps=REFINE, **kw))


# ---------------------------------------------------------------------------
def test_group_names_and_interface(clean_blender, tmp_path):
    img, _ = ph.height_image(_height(), tmp_path)
    expected_in = {
        "PARALLAX": ["UV", "Height Scale", "Midlevel", "UV Size"],
        "PARALLAX_LIMITED": ["UV", "Height Scale", "Midlevel", "UV Size"],
        "RELIEF": ["UV", "Height Scale", "Midlevel", "Steps", "Refine Steps", "UV Size"],
        "POM": ["UV", "Height Scale", "Midlevel", "Steps", "Min Steps", "UV Size"],
    }
    outs = ["UV", "Depth", "Normal", "Mask", "Shadow"]
    for tech in px.TECHNIQUES:
        g = px.ensure_parallax_group(group_spec(tech, img))
        assert g.name == f"BumpKit {tech} v{px.VERSION} [{img.name}]"
        ins, o = common.group_sockets(g)
        assert ins == expected_in[tech]
        assert o == outs
        assert g[common.REVISION_KEY] == px.REVISION
        # get_or_create returns the same group the second time
        assert px.ensure_parallax_group(group_spec(tech, img)) == g
        gs = px.ensure_parallax_group(group_spec(tech, img, shadow="SOFT", loop="UNROLLED", steps=4, refine_steps=2))
        ins, _ = common.group_sockets(gs)
        assert ins[-3:] == ["Shadow Steps", "Light Direction", "Shadow Softness"]
        assert "shadow-soft" in gs.name and gs.name.endswith(f"[{img.name}]")
    midlevel = g.interface.items_tree["Midlevel"]
    assert midlevel.default_value == pytest.approx(1.0)
    with pytest.raises(ValueError):
        px.ensure_parallax_group(group_spec("CONE", img))
    with pytest.raises(ValueError):
        # a hybrid map whose channel was never chosen (build_material chooses it from the image)
        px.ensure_parallax_group(group_spec("POM", img).with_(normal=NormalSource(hybrid_image=img)))


def test_repeat_zone_count_is_group_input(clean_blender, tmp_path):
    """Cycles needs the repeat count straight from an (unlinked) group input."""
    img, _ = ph.height_image(_height(), tmp_path)
    g = px.ensure_parallax_group(group_spec("RELIEF", img, loop="REPEAT"))
    zones = [n for n in g.nodes if n.bl_idname == "GeometryNodeRepeatInput"]
    assert len(zones) == 2
    for z in zones:
        link = z.inputs["Iterations"].links[0]
        assert link.from_node.bl_idname == "NodeGroupInput"
    gu = px.ensure_parallax_group(group_spec("RELIEF", img, loop="UNROLLED", steps=8, refine_steps=3))
    assert not [n for n in gu.nodes if n.bl_idname.startswith("GeometryNodeRepeat")]
    steps = [n for n in gu.nodes if n.bl_idname == "ShaderNodeGroup" and "Linear Step" in n.node_tree.name]
    assert len(steps) == 8 + 1  # sample 0 plus 8 steps
    assert px.count_nodes(gu) > px.count_nodes(g)


@pytest.mark.parametrize("elevation", [45.0, 20.0])
@pytest.mark.parametrize("technique", px.TECHNIQUES)
def test_cycles_matches_reference(clean_blender, tmp_path, technique, elevation):
    hgt = _height()
    sc = ph.build_plane_scene(elevation_deg=elevation, resolution=(48, 48))
    img, _ = ph.height_image(hgt, tmp_path)
    out = _render(sc, _group(technique, img), "CYCLES", tmp_path, technique)
    ref = ph.reference(sc, technique, hgt, H, M, steps=STEPS, min_steps=MIN_STEPS, refine_steps=REFINE)
    st = _compare(out, ref)
    _preview(f"cycles_{technique}_{int(elevation)}", out)
    assert st["valid"] > 0.6 * np.count_nonzero(out[..., 3] > 0.999), st
    assert st["median"] < 1e-4, st
    assert st["p99"] < 1e-3, st
    assert st["max"] < 0.01, st
    # depth: the same hits give the same depth
    depth = _render(sc, _group(technique, img), "CYCLES", tmp_path, technique + "_d", output="Depth")[..., 0]
    d_err = np.abs(depth - ref.depth)[ref.valid]
    assert np.median(d_err) < 1e-4 * 10 and np.percentile(d_err, 99) < 0.01 * H, (np.median(d_err), d_err.max())


@pytest.mark.parametrize("elevation,sampling", [(45.0, "LINEAR"), (20.0, "EXACT")])
def test_eevee_matches_reference(clean_blender, tmp_path, no_aniso, elevation, sampling):
    hgt = _height()
    sc = ph.build_plane_scene(elevation_deg=elevation, resolution=(48, 48))
    img, _ = ph.height_image(hgt, tmp_path)
    for technique in px.TECHNIQUES:
        out = _render(sc, _group(technique, img, sampling=sampling), ph.eevee_engine(), tmp_path, technique)
        ref = ph.reference(sc, technique, hgt, H, M, steps=STEPS, min_steps=MIN_STEPS, refine_steps=REFINE)
        st = _compare(out, ref)
        _preview(f"eevee_{technique}_{int(elevation)}_{sampling}", out)
        print(technique, elevation, {k: v for k, v in st.items() if k != "error"})
        assert st["valid"] > 300, (technique, st)
        assert st["median"] < 1e-3, (technique, st)
        assert st["p99"] < (6e-3 if sampling == "LINEAR" else 2e-3), (technique, st)
        assert st["max"] < 0.03, (technique, st)


@pytest.mark.parametrize("technique", ["RELIEF", "POM"])
def test_unrolled_equals_repeat_zone(clean_blender, tmp_path, technique):
    hgt = _height()
    sc = ph.build_plane_scene(elevation_deg=20.0, resolution=(40, 40))
    img, _ = ph.height_image(hgt, tmp_path)
    a = _render(sc, _group(technique, img, loop="REPEAT"), "CYCLES", tmp_path, "rep")
    b = _render(sc, _group(technique, img, loop="UNROLLED"), "CYCLES", tmp_path, "unr")
    cov = (a[..., 3] > 0.999) & (b[..., 3] > 0.999)
    assert cov.sum() > 400
    assert np.max(np.abs(a[..., :2] - b[..., :2])[cov]) < 1e-5
    # The unrolled group clamps Steps to what it was built with; the repeat
    # zone follows the input: fewer steps give a different (coarser) answer.
    coarse = {"Steps": 2, "Refine Steps": 0} if technique == "RELIEF" else {"Steps": 4}
    c = _render(sc, _group(technique, img, loop="REPEAT"), "CYCLES", tmp_path, "rep4", inputs=coarse)
    assert np.max(np.abs(a[..., :2] - c[..., :2])[cov]) > 1e-3


def test_mikktspace_frame_and_transformed_object(clean_blender, tmp_path):
    """MikkTSpace tangent + signed bitangent (Normal Map trick) and UV Size equal the attributes;
    a rotated, non-uniformly scaled object still matches (the reference works in object space)."""
    from addon.blender import materials
    from mathutils import Matrix

    hgt = _height()
    mat_world = Matrix.Translation((0.3, -0.2, 0.1)) @ Matrix.Rotation(0.5, 4, "Z") @ Matrix.Rotation(0.3, 4, "X") \
        @ Matrix.Diagonal((1.5, 0.8, 1.2, 1.0))
    sc = ph.build_plane_scene(elevation_deg=40.0, resolution=(48, 48), uv_repeat=(2.0, 1.0),
                              obj_matrix=np.array(mat_world))
    img, _ = ph.height_image(hgt, tmp_path)
    size = materials.uv_size(sc.plane.data)
    assert size == pytest.approx((1.0, 2.0), rel=1e-6)  # 2 x 2 plane, UVs repeat 2 x 1
    ref = ph.reference(sc, "POM", hgt, H, M, steps=STEPS, min_steps=MIN_STEPS)
    g = _group("POM", img, tangent_source="MIKKTSPACE")
    out = _render(sc, g, "CYCLES", tmp_path, "mikk", inputs={"UV Size": (size[0], size[1], 0.0)})
    st = _compare(out, ref)
    assert st["valid"] > 400 and st["median"] < 1e-4 and st["max"] < 2e-3, st
    out_a = _render(sc, _group("POM", img), "CYCLES", tmp_path, "attr")
    st_a = _compare(out_a, ph.reference(sc, "POM", hgt, H, M, steps=STEPS, min_steps=MIN_STEPS))
    assert st_a["median"] < 1e-4 and st_a["max"] < 2e-3, st_a


def test_clamp_mask(clean_blender, tmp_path):
    hgt = _height()
    sc = ph.build_plane_scene(elevation_deg=20.0, resolution=(40, 40))
    img, _ = ph.height_image(hgt, tmp_path)
    g = _group("RELIEF", img, wrap="CLAMP")
    deep = {"Height Scale": 0.5}
    ref = ph.reference(sc, "RELIEF", hgt, 0.5, M, steps=STEPS, refine_steps=REFINE, wrap="clamp")
    mask = _render(sc, g, "CYCLES", tmp_path, "mask", output="Mask", inputs=deep)[..., 0]
    uv = _render(sc, g, "CYCLES", tmp_path, "uvc", inputs=deep)
    st = _compare(uv, ref)
    assert st["median"] < 1e-4, st
    valid = ref.valid
    assert np.count_nonzero(ref.mask[valid] < 0.5) > 5  # rays do leave the texture here
    assert np.mean(np.abs(mask[valid] - ref.mask[valid]) > 0.5) < 0.01


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_shading_normal_of_a_ramp(clean_blender, tmp_path, engine):
    """h = s (a ramp): the relief's normal is (-H |T|, 0, |S||T|) normalised (analytic).
    Eevee with EXACT height reads (its half-float output rounds to ~5e-4)."""
    w = 32
    ramp = np.tile((np.arange(w) + 0.5) / w, (w, 1)).astype(np.float32)
    sc = ph.build_plane_scene(elevation_deg=60.0, resolution=(32, 32))
    img, _ = ph.height_image(ramp, tmp_path)
    eng = "CYCLES" if engine == "CYCLES" else ph.eevee_engine()
    g = _group("POM", img, wrap="CLAMP", sampling="LINEAR" if engine == "CYCLES" else "EXACT")
    out = _render(sc, g, eng, tmp_path, "n", output="Normal")
    uv = _render(sc, g, eng, tmp_path, "nuv")
    inside = (out[..., 3] > 0.999) & np.all((uv[..., :2] > 2.0 / w) & (uv[..., :2] < 1 - 2.0 / w), axis=-1)
    assert inside.sum() > 100
    n = np.array([-H * 2.0, 0.0, 4.0])
    n /= np.linalg.norm(n)
    assert np.max(np.abs(out[..., :3][inside] - n)) < (1e-4 if engine == "CYCLES" else 2e-3)


@pytest.mark.parametrize("mode", ["HARD", "SOFT"])
def test_shadow_matches_reference(clean_blender, tmp_path, mode):
    hgt = _height()
    sc = ph.build_plane_scene(elevation_deg=45.0, resolution=(48, 48))
    img, _ = ph.height_image(hgt, tmp_path)
    light = np.array([0.9, 0.2, 0.15])
    light /= np.linalg.norm(light)
    g = _group("POM", img, shadow=mode)
    inputs = {"Light Direction": tuple(light), "Shadow Steps": 12, "Shadow Softness": 0.2}
    out = _render(sc, g, "CYCLES", tmp_path, "shadow", output="Shadow", inputs=inputs)[..., 0]
    ref = ph.reference(sc, "POM", hgt, H, M, steps=STEPS, min_steps=MIN_STEPS)
    valid = ref.valid & np.isfinite(ref.depth)
    # plane: object = world, S = (2, 0, 0), T = (0, 2, 0)
    l_ts = raymarch.view_to_texture(light, sc.S, sc.T, sc.N)
    lit = raymarch.shadow(hgt, H, M, ref.uv[valid], ref.depth[valid], np.repeat(l_ts, valid.sum(), 0), steps=12,
                          mode=mode, softness=0.2)
    diff = np.abs(out[valid] - lit)
    assert 0.1 < lit.mean() < 0.95  # the scene has both lit and shadowed pixels
    if mode == "HARD":
        assert np.mean(diff > 0.5) < 0.02, np.mean(diff > 0.5)
    else:
        assert np.median(diff) < 1e-3 and np.mean(diff > 0.05) < 0.03, (np.median(diff), np.mean(diff > 0.05))
    _preview(f"shadow_{mode}", np.repeat(out[..., None], 3, axis=2))


def _terraces(width=32, top=0.7, floor=0.1, period=16, groove=5):
    """Flat-topped blocks (h = top) between grooves (h = floor), tiling: (W, W) file order."""
    i = np.arange(width)
    g = (i % period) < groove
    return np.where(g[:, None] | g[None, :], floor, top).astype(np.float32)


@pytest.mark.parametrize("technique,engine", [(t, "CYCLES") for t in px.TECHNIQUES]
                         + [("PARALLAX", "EEVEE"), ("RELIEF", "EEVEE")])
def test_flat_tops_lit(clean_blender, tmp_path, technique, engine, no_aniso):
    """Render of the Shadow output on flat-topped blocks: every pixel whose
    hit lies on a top is lit (the light march starts on the surface at the hit
    UV), the grooves' floors behind the walls are dark, and the rest agrees with
    raymarch.shadow from the reference hits."""
    hgt = _terraces()
    sc = ph.build_plane_scene(elevation_deg=40.0, resolution=(40, 40))
    img, _ = ph.height_image(hgt, tmp_path)
    light = np.array([-0.6, 0.5, 0.45])
    light /= np.linalg.norm(light)
    # Eevee's Linear reads are filtered (mipmaps, see the module docstring): EXACT there.
    g = _group(technique, img, shadow="HARD", sampling="LINEAR" if engine == "CYCLES" else "EXACT")
    names = {item.name for item in g.interface.items_tree if getattr(item, "in_out", "") == "INPUT"}
    inputs = {k: v for k, v in {"Light Direction": tuple(light), "Shadow Steps": 24, "Steps": 32,
                                "Refine Steps": 6}.items() if k in names}
    eng = "CYCLES" if engine == "CYCLES" else ph.eevee_engine()
    out = _render(sc, g, eng, tmp_path, f"tops_{technique}", output="Shadow", inputs=inputs)
    ref = ph.reference(sc, technique, hgt, H, M, steps=32, min_steps=MIN_STEPS, refine_steps=6)
    valid = ref.valid & (out[..., 3] > 0.999)
    l_ts = raymarch.view_to_texture(light, sc.S, sc.T, sc.N)
    lit = raymarch.shadow(hgt, H, M, ref.uv[valid], ref.depth[valid], np.repeat(l_ts, valid.sum(), 0), steps=24)
    r = out[..., 0][valid]
    # On a top: all bilinear taps within 1.5 texels of the reference hit are top texels.
    on_top = ph.on_flat_tops(hgt, ref.uv[valid])
    _preview(f"flat_tops_{technique}_{engine}", np.repeat(out[..., :1], 3, axis=2))
    assert on_top.sum() > 100 and (~on_top).sum() > 50
    assert np.all(lit[on_top] == 1.0)
    assert np.all(r[on_top] > 0.999), np.mean(r[on_top] <= 0.999)
    assert np.mean(r[~on_top] < 0.5) > 0.1  # the march does shadow the floors behind the walls
    assert np.mean(np.abs(r - lit) > 0.5) < 0.03, np.mean(np.abs(r - lit) > 0.5)


def test_shadow_light_is_world_space_on_a_rotated_plane(clean_blender, tmp_path):
    """Light Direction is world space toward the light: on a plane turned 70 degrees
    about z the group brings it into object space (a group that used it as
    object space would shadow the other side of every groove)."""
    hgt = _terraces()
    rot = np.eye(4)
    c, s_ = math.cos(math.radians(70.0)), math.sin(math.radians(70.0))
    rot[:2, :2] = [[c, -s_], [s_, c]]
    sc = ph.build_plane_scene(elevation_deg=40.0, resolution=(40, 40), obj_matrix=rot)
    img, _ = ph.height_image(hgt, tmp_path)
    light = np.array([-0.6, 0.5, 0.45])
    light /= np.linalg.norm(light)
    g = _group("RELIEF", img, shadow="HARD")
    inputs = {"Light Direction": tuple(light), "Shadow Steps": 24, "Steps": 32, "Refine Steps": 6}
    out = _render(sc, g, "CYCLES", tmp_path, "rotated", output="Shadow", inputs=inputs)
    ref = ph.reference(sc, "RELIEF", hgt, H, M, steps=32, refine_steps=6)
    valid = ref.valid & (out[..., 3] > 0.999)
    r = out[..., 0][valid]
    results = {}
    for name, l_obj in (("object", rot[:3, :3].T @ light), ("world-as-object", light)):
        l_ts = raymarch.view_to_texture(l_obj, sc.S, sc.T, sc.N)
        lit = raymarch.shadow(hgt, H, M, ref.uv[valid], ref.depth[valid], np.repeat(l_ts, valid.sum(), 0),
                              steps=24)
        results[name] = np.mean(np.abs(r - lit) > 0.5)
    assert results["object"] < 0.03 and results["world-as-object"] > 0.05, results


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_sphere_and_cylinder_render_cleanly(clean_blender, tmp_path, engine, no_aniso):
    """POM and RELIEF on curved surfaces (MikkTSpace frames): finite UVs on every
    covered pixel, no holes (UV 0), few silhouette outliers; previews in out/."""
    from addon.blender import materials

    eng = "CYCLES" if engine == "CYCLES" else ph.eevee_engine()
    scene = bpy.context.scene
    yy, xx = np.mgrid[0:32, 0:32] / 32.0
    hgt = (0.5 + 0.5 * np.sin(2 * np.pi * xx * 4) * np.cos(2 * np.pi * yy * 2)).astype(np.float32)
    img, _ = ph.height_image(hgt, tmp_path)
    bpy.ops.mesh.primitive_uv_sphere_add(segments=24, ring_count=12, radius=1.0, location=(-1.1, 0, 0))
    sph = bpy.context.active_object
    bpy.ops.object.shade_smooth()
    bpy.ops.mesh.primitive_cylinder_add(vertices=24, radius=0.8, depth=1.8, location=(1.1, 0, 0))
    cyl = bpy.context.active_object
    bpy.ops.object.shade_smooth()
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    cam.location = (0, -7, 2.0)
    cam.rotation_euler = (math.radians(75), 0, 0)
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = 64, 40
    scene.render.film_transparent = True
    ph.configure_engine(scene, eng)
    results = {}
    for tech in ("POM", "RELIEF"):
        mats = [materials.build_material(o, spec(tech, img, height_scale=0.1, steps=12, min_steps=4, refine_steps=4))
                for o in (sph, cyl)]
        # UV output as emission: every covered pixel finite and inside the shifted range
        for mat in mats:
            nt = mat.node_tree
            for out in [n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputMaterial"]:
                # One technique node per engine output: each output shows its own node's UV.
                node = materials.parallax_node(mat, "EEVEE" if out.target == "EEVEE" else "CYCLES")
                emit = nt.nodes.new("ShaderNodeEmission")
                nt.links.new(node.outputs["UV"], emit.inputs["Color"])
                nt.links.new(emit.outputs["Emission"], out.inputs["Surface"])
        scene.render.image_settings.file_format = "OPEN_EXR"
        scene.render.image_settings.color_depth = "32"
        scene.render.filepath = os.fspath(tmp_path / f"{tech}.exr")
        bpy.ops.render.render(write_still=True)
        from addon.io.imageio import read_image

        px_ = read_image(scene.render.filepath).pixels
        cov = px_[..., 3] > 0.999
        assert cov.sum() > 300
        uvs = px_[..., :2][cov]
        assert np.all(np.isfinite(uvs))
        # Silhouette pixels graze the surface (V.z clamped to MIN_VZ, as the
        # reference): their shift is huge, but they must stay few.
        far = np.any((uvs < -0.5) | (uvs > 1.5), axis=-1)
        assert np.mean(far) < 0.03, np.mean(far)
        # a UV of exactly (0, 0) inside the object would be a hole
        assert np.mean(np.all(np.abs(uvs) < 1e-6, axis=-1)) < 0.01
        results[tech] = px_
        _preview(f"curved_{tech}_{engine}", px_[..., :3])
        for o in (sph, cyl):
            o.data.materials.clear()
    near = np.all(np.abs(results["POM"][..., :2] - 0.5) < 1.0, axis=-1) & cov
    assert np.median(np.abs(results["POM"][..., :2] - results["RELIEF"][..., :2])[near]) < 0.01


@pytest.mark.parametrize("technique,steps", [("RELIEF", 256), ("POM", 128)])
def test_cycles_compiles_many_steps(clean_blender, tmp_path, technique, steps):
    """Many steps still compile in Cycles (SVM) and match the reference. A first
    version overflowed Cycles' SVM stack at POM 48 / RELIEF 96 steps (every
    step's sample chain was compiled up front; see parallax.LINEAR_STATE)."""
    hgt = _height()
    sc = ph.build_plane_scene(elevation_deg=30.0, resolution=(24, 24))
    img, _ = ph.height_image(hgt, tmp_path)
    g = _group(technique, img, shadow="SOFT")
    inputs = {"Steps": steps, "Shadow Steps": 64, "Light Direction": (0.6, 0.2, 0.3)}
    out = _render(sc, g, "CYCLES", tmp_path, "many", inputs=inputs)
    ref = ph.reference(sc, technique, hgt, H, M, steps=steps, min_steps=MIN_STEPS, refine_steps=REFINE)
    st = _compare(out, ref)
    assert st["valid"] > 100 and st["median"] < 1e-4 and st["p99"] < 1e-3, st
    lit = _render(sc, g, "CYCLES", tmp_path, "many_shadow", output="Shadow", inputs=inputs)[..., 0]
    valid = ref.valid
    l_ts = raymarch.view_to_texture(np.array([0.6, 0.2, 0.3]), sc.S, sc.T, sc.N)
    expect = raymarch.shadow(hgt, H, M, ref.uv[valid], ref.depth[valid], np.repeat(l_ts, valid.sum(), 0),
                             steps=64, mode="SOFT", softness=0.1)
    assert np.median(np.abs(lit[valid] - expect)) < 1e-3


@pytest.mark.parametrize("source", ["NORMAL_MAP", "HYBRID_BLUE", "HYBRID_ALPHA"])
def test_shading_normal_from_maps(clean_blender, tmp_path, source):
    """A normal / hybrid map baked from the ramp with k = H / texel_size gives the
    same world normal as the analytic relief (conventions: that k matches Displace)."""
    from addon.core import heightmap
    from addon.blender.images import array_to_image

    w = 32
    ramp = np.tile((np.arange(w) + 0.5) / w, (w, 1)).astype(np.float32)
    sc = ph.build_plane_scene(elevation_deg=60.0, resolution=(32, 32))
    img, _ = ph.height_image(ramp, tmp_path)
    k = heightmap.strength_from_physical(H, 2.0 / w)
    n = heightmap.normals_from_height(ramp, strength=k, wrap="clamp")
    enc = (n + 1.0) * 0.5
    if source == "HYBRID_BLUE":
        enc[..., 2] = ramp
    elif source == "HYBRID_ALPHA":
        enc = np.concatenate([enc, ramp[..., None]], axis=2)
    nimg = array_to_image("map", enc.astype(np.float32), float_buffer=True,
                          alpha_mode="CHANNEL_PACKED" if source == "HYBRID_ALPHA" else None)
    g = _group("POM", img, wrap="CLAMP", normal_source=source, normal_image=nimg)
    out = _render(sc, g, "CYCLES", tmp_path, "n", output="Normal")
    uv = _render(sc, g, "CYCLES", tmp_path, "nuv")
    inside = (out[..., 3] > 0.999) & np.all((uv[..., :2] > 2.0 / w) & (uv[..., :2] < 1 - 2.0 / w), axis=-1)
    assert inside.sum() > 100
    expect = np.array([-H * 2.0, 0.0, 4.0])
    expect /= np.linalg.norm(expect)
    assert np.max(np.abs(out[..., :3][inside] - expect)) < 1e-4


@pytest.mark.parametrize("wrap", ["REPEAT", "CLAMP"])
def test_exact_sampling_matches_in_cycles(clean_blender, tmp_path, wrap):
    """The four-tap bilinear (sampling EXACT) is Blender's Linear read rebuilt from
    Closest reads: it matches the reference in Cycles, at the edges too."""
    hgt = _height()
    sc = ph.build_plane_scene(elevation_deg=20.0, resolution=(40, 40))
    img, _ = ph.height_image(hgt, tmp_path)
    g = _group("RELIEF", img, sampling="EXACT", wrap=wrap)
    assert "exact" in g.name
    out = _render(sc, g, "CYCLES", tmp_path, "exact", inputs={"Height Scale": 0.4})
    ref = ph.reference(sc, "RELIEF", hgt, 0.4, M, steps=STEPS, refine_steps=REFINE, wrap=wrap.lower())
    st = _compare(out, ref)
    assert st["valid"] > 150 and st["median"] < 1e-4 and st["p99"] < 1e-3, st


@pytest.mark.parametrize("elevation", [45.0, 20.0])
def test_pom_on_a_height_outside_the_unit_range_stays_on_its_ray(clean_blender, tmp_path, elevation):
    """A float image may hold heights below 0 and above 1. POM's search then ends past the slab's
    bottom with the ray still above the relief; the interpolation stays between the two samples
    (it went as far as 1e12 samples off in the nodes, anywhere in the numpy reference)."""
    hgt = (_height() * 2.5 - 1.0).astype(np.float32)  # -1 .. 1.5
    sc = ph.build_plane_scene(elevation_deg=elevation, resolution=(48, 48))
    img, _ = ph.height_image(hgt, tmp_path)
    out = _render(sc, _group("POM", img), "CYCLES", tmp_path, "pom_signed")
    ref = ph.reference(sc, "POM", hgt, H, M, steps=STEPS, min_steps=MIN_STEPS, refine_steps=REFINE)
    # Every reference hit on the ray inside the slab [-m H, (1 - m) H].
    assert np.all(ref.depth[ref.valid] >= -(1.0 - M) * H - 1e-6)
    assert np.all(ref.depth[ref.valid] <= M * H + 1e-6)
    st = _compare(out, ref)
    assert st["valid"] > 0.6 * np.count_nonzero(out[..., 3] > 0.999), st
    assert st["median"] < 1e-4, st
    assert st["p99"] < 1e-3, st
    assert st["max"] < 0.01, st
