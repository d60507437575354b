# SPDX-License-Identifier: GPL-3.0-or-later
"""Exact bilinear sampling in shader nodes (addon/blender/nodes/sampling.py) against numpy.

Renders an emission of the sampled height on a plane seen at 20 degrees, with
UVs tiled, shifted and (for CLAMP) reaching outside [0, 1], so that
minification, wrapping and edge clamping all occur, and compares every
interior pixel with :func:`addon.core.texture.sample_bilinear` at the same UV.

* Eevee (1 TAA sample) lands on pixel centres, so its UVs are the analytic
  camera rays (tests/parallax_harness.py). Its film is half float (ulp 2^-11
  in [0.5, 1)), so values are read back split as (floor(16 v), fract(16 v)),
  good to ~1.5e-5. A float image's ``use_half_precision`` (Blender's default,
  also for a 32-bit EXR) makes Eevee's texture half float (2.4e-4); the tests
  switch it off except where that default is measured.
* Cycles (1 sample, 0.01 box filter) lands within ~0.05 px of the centres, so
  every Cycles render carries the unmapped UV in G and B (32-bit float) and the
  reference is taken at that UV.

The image is 24 x 20 texels (not square, so a swap of W and H fails) of
random heights (the largest possible sensitivity to a wrong sample point).
"""

import os

import bpy
import numpy as np
import parallax_harness as ph
import pytest

from addon.core import texture
from addon.core.errors import ImageReadError, InvalidImageError
from addon.io.imageio import read_image, write_image
from addon.blender.images import load_image
from addon.blender.nodes import sampling
from addon.blender.nodes.common import TreeBuilder, group_sockets

W, H = 24, 20
ELEVATION = 20.0
REPEAT_SHIFT = (-0.37, -0.21)  # added to the tiled UV (3 x 3 tiles): negative UVs and tile seams
CLAMP_SCALE, CLAMP_SHIFT = 1.4 / 3.0, (-0.2, -0.2)  # UV in [-0.2, 1.2]
EXACT_BOUND = 2e-3


def _heights(seed=7):
    return np.random.default_rng(seed).random((H, W)).astype(np.float32)


def _map(b, uv, scale, shift):
    """uv * scale + shift as nodes (z kept 0)."""
    return b.vmath("MULTIPLY_ADD", uv, (scale, scale, 0.0), (shift[0], shift[1], 0.0))


def _map_np(uv, scale, shift):
    return uv[..., 0] * scale + shift[0], uv[..., 1] * scale + shift[1]


def _interior(hit):
    """Pixels whose 8 neighbours are also on the plane (no partial coverage)."""
    pad = np.pad(hit, 1, constant_values=False)
    out = hit.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            out &= pad[1 + dy:1 + dy + hit.shape[0], 1 + dx:1 + dx + hit.shape[1]]
    return out


def _new_material(name):
    mat = bpy.data.materials.new(name)
    tree = mat.node_tree
    for node in list(tree.nodes):  # 5.0: a new material has a Principled BSDF and an Output
        tree.nodes.remove(node)
    return mat


def _scene():
    return ph.build_plane_scene(elevation_deg=ELEVATION, azimuth_deg=25.0, resolution=(48, 48),
                                uv_repeat=(3.0, 3.0))


def _errors(rendered, reference, valid):
    err = np.abs(rendered.astype(np.float64) - reference)[valid]
    return float(err.max()), float(np.median(err))


# --- building: no renders -------------------------------------------------------------------

def test_exact_nodes_and_group_interface(clean_blender, tmp_path):
    image, _ = ph.height_image(_heights(), tmp_path)
    mat = _new_material("probe")
    uv = mat.node_tree.nodes.new("ShaderNodeUVMap").outputs["UV"]
    out = sampling.sample_bilinear(mat.node_tree, image, uv, wrap="CLAMP", mode="EXACT")
    assert out.type == "VALUE"
    texs = [n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeTexImage"]
    assert len(texs) == 4
    assert {(t.interpolation, t.extension, t.image.name) for t in texs} == {("Closest", "EXTEND", image.name)}

    b = TreeBuilder(mat.node_tree)
    before = len(mat.node_tree.nodes)
    sampling.sample_bilinear(b, image, uv, mode="LINEAR")
    new = list(mat.node_tree.nodes)[before:]
    texs = [n for n in new if n.bl_idname == "ShaderNodeTexImage"]
    assert [(t.interpolation, t.extension) for t in texs] == [("Linear", "REPEAT")]

    g = sampling.ensure_bilinear_group(image)
    assert g.name == f"BumpKit Bilinear v1 [{image.name}]"
    assert group_sockets(g) == (["UV"], ["Height"])
    assert sampling.ensure_bilinear_group(image) is g  # reused, not rebuilt
    assert sampling.ensure_bilinear_group(image, wrap="repeat", channel=None) is g
    gc = sampling.ensure_bilinear_group(image, wrap="CLAMP", mode="LINEAR", channel="COLOR")
    assert gc.name == f"BumpKit Bilinear v1 clamp linear COLOR [{image.name}]"
    assert group_sockets(gc) == (["UV"], ["Color", "Alpha"])
    rgb, alpha = sampling.add_bilinear_node(mat.node_tree, image, uv, channel="COLOR")
    assert (rgb.name, alpha.name) == ("Color", "Alpha")
    assert sampling.mode_for_engine("CYCLES") == "LINEAR"
    assert sampling.mode_for_engine(ph.eevee_engine()) == "EXACT"


def test_bad_options_are_refused(clean_blender, tmp_path):
    image, _ = ph.height_image(_heights(), tmp_path)
    tree = _new_material("probe").node_tree
    for kwargs in ({"wrap": "MIRROR"}, {"mode": "CUBIC"}, {"channel": "X"}):
        with pytest.raises(ValueError):
            sampling.sample_bilinear(tree, image, (0.5, 0.5, 0.0), **kwargs)
    with pytest.raises(InvalidImageError):
        sampling.ensure_bilinear_group(None)
    missing = bpy.data.images.new("gone", 4, 4)
    missing.source = "FILE"
    missing.filepath = os.path.join(os.fspath(tmp_path), "does_not_exist.png")
    missing.reload()
    assert tuple(missing.size) == (0, 0)
    with pytest.raises(ImageReadError):
        sampling.sample_bilinear(tree, missing, (0.5, 0.5, 0.0))
    with pytest.raises(TypeError):
        sampling.sample_bilinear(object(), image, (0.5, 0.5, 0.0))
    udim = bpy.data.images.new("udim", 4, 4, tiled=True)
    with pytest.raises(InvalidImageError, match="UDIM"):
        sampling.ensure_bilinear_group(udim)


def test_long_image_name_keeps_groups_apart(clean_blender):
    a = bpy.data.images.new("h" * 240 + "a", 4, 4)
    b = bpy.data.images.new("h" * 240 + "b", 4, 4)
    ga = sampling.ensure_bilinear_group(a)
    gb = sampling.ensure_bilinear_group(b)
    assert ga is not gb
    assert ga["bumpkit_image"] == a.name and gb["bumpkit_image"] == b.name


# --- renders against numpy ----------------------------------------------------------------

SPLIT = 16.0


def _split(b, value):
    """(floor(16 v), fract(16 v)): read back through Eevee's half-float film to ~1.5e-5."""
    k = b.mul(value, SPLIT)
    whole = b.math("FLOOR", k)
    return whole, b.sub(k, whole)


def _unsplit(whole, frac):
    return (whole.astype(np.float64) + frac) / SPLIT


def _eevee_case(tmp_path, name, heights, half_precision, build):
    """Render R, G = split EXACT value, B = plain value of ``build(b, image, uv)``; returns px, uv0, valid."""
    image, _ = ph.height_image(heights, tmp_path, name=f"{name}.exr")
    image.use_half_precision = half_precision
    info = _scene()
    mat = _new_material(name)
    b = TreeBuilder(mat.node_tree)
    uv = b.node("ShaderNodeUVMap").outputs["UV"]
    exact, plain = build(b, image, uv)
    px = ph.render_emission(info, mat, b.combine(*_split(b, exact), plain), "EEVEE", tmp_path / f"{name}_r.exr")
    uv0, _, hit, _ = info.rays()
    valid = _interior(hit & (px[..., 3] > 0.999))
    assert valid.sum() > 300
    return px, uv0, valid


def test_eevee_exact_matches_numpy_and_linear_does_not(clean_blender, tmp_path):
    """EXACT (repeat, inline) is the numpy sample to 1e-4 in Eevee; LINEAR is far off (mipmaps)."""
    heights = _heights()

    def build(b, image, uv):
        uv_r = _map(b, uv, 1.0, REPEAT_SHIFT)
        return (sampling.sample_bilinear(b, image, uv_r, wrap="REPEAT", mode="EXACT"),
                sampling.sample_bilinear(b, image, uv_r, wrap="REPEAT", mode="LINEAR"))

    px, uv0, valid = _eevee_case(tmp_path, "repeat", heights, False, build)
    ref = texture.sample_bilinear(heights, *_map_np(uv0, 1.0, REPEAT_SHIFT), wrap="repeat")
    e_exact = _errors(_unsplit(px[..., 0], px[..., 1]), ref, valid)
    e_linear = _errors(px[..., 2], ref, valid)
    print(f"Eevee max/median |error|: EXACT {e_exact}, LINEAR {e_linear}")
    # Measured 3.4e-5 (float32 image, split read-back).
    assert e_exact[0] < 1e-4
    # Documents Blender's behaviour (measured max 0.60, median 0.11 here): Eevee's Linear is
    # mipmapped. If this fails, Eevee's Linear became exact and EXACT is no longer needed there.
    assert e_linear[0] > 10 * EXACT_BOUND


def test_eevee_exact_clamp_group(clean_blender, tmp_path):
    """The group variant with CLAMP (EXTEND), UVs reaching outside [0, 1]."""
    heights = _heights(8)

    def build(b, image, uv):
        h = sampling.add_bilinear_node(b, image, _map(b, uv, CLAMP_SCALE, CLAMP_SHIFT), wrap="CLAMP")
        return h, h

    px, uv0, valid = _eevee_case(tmp_path, "clamp", heights, False, build)
    ref = texture.sample_bilinear(heights, *_map_np(uv0, CLAMP_SCALE, CLAMP_SHIFT), wrap="clamp")
    e_split = _errors(_unsplit(px[..., 0], px[..., 1]), ref, valid)
    e_plain = _errors(px[..., 2], ref, valid)
    print(f"Eevee clamp max/median |error|: split {e_split}, plain film {e_plain}")
    assert e_split[0] < 1e-4
    assert e_plain[0] < EXACT_BOUND


def test_eevee_half_precision_image(clean_blender, tmp_path):
    """Blender's default for a float image (use_half_precision, also for 32-bit EXR) costs 2^-12."""
    heights = _heights(9)

    def build(b, image, uv):
        h = sampling.sample_bilinear(b, image, _map(b, uv, 1.0, REPEAT_SHIFT))
        return h, h

    px, uv0, valid = _eevee_case(tmp_path, "half", heights, True, build)
    ref = texture.sample_bilinear(heights, *_map_np(uv0, 1.0, REPEAT_SHIFT), wrap="repeat")
    e_split = _errors(_unsplit(px[..., 0], px[..., 1]), ref, valid)
    print(f"Eevee half-precision image max/median |error|: {e_split}")
    # Half float texels in [0, 1) are off by at most 2^-12 = 2.4e-4 (measured 2.4e-4).
    assert e_split[0] < 3e-4


def _cycles_render(info, image, tmp_path, name, build):
    """Render R = build(b, uv) and G, B = the unmapped UV; returns (value, uv (h, w, 2), coverage)."""
    mat = _new_material(name)
    b = TreeBuilder(mat.node_tree)
    uv = b.node("ShaderNodeUVMap").outputs["UV"]
    s, t, _ = b.separate(uv)
    rgb = b.combine(build(b, uv), s, t)
    px = ph.render_emission(info, mat, rgb, "CYCLES", tmp_path / f"{name}.exr")
    return px[..., 0], px[..., 1:3].astype(np.float64), px[..., 3]


def test_cycles_exact_and_linear_match_numpy(clean_blender, tmp_path):
    heights = _heights()
    image, _ = ph.height_image(heights, tmp_path)
    info = _scene()
    cases = {
        "exact": (lambda b, uv: sampling.sample_bilinear(b, image, _map(b, uv, 1.0, REPEAT_SHIFT)),
                  1.0, REPEAT_SHIFT, "repeat"),
        "linear": (lambda b, uv: sampling.sample_bilinear(b, image, _map(b, uv, 1.0, REPEAT_SHIFT), mode="LINEAR"),
                   1.0, REPEAT_SHIFT, "repeat"),
        "clamp": (lambda b, uv: sampling.add_bilinear_node(b, image, _map(b, uv, CLAMP_SCALE, CLAMP_SHIFT),
                                                           wrap="CLAMP"),
                  CLAMP_SCALE, CLAMP_SHIFT, "clamp"),
    }
    uv0, _, hit, _ = info.rays()
    results = {}
    for name, (build, scale, shift, wrap) in cases.items():
        value, uv, cover = _cycles_render(info, image, tmp_path, name, build)
        valid = _interior(hit & (cover > 0.999))
        assert valid.sum() > 300
        # The rendered UV is where Cycles sampled: within ~0.05 px of the analytic centre.
        assert np.abs(uv - uv0)[valid].max() < 0.01
        ref = texture.sample_bilinear(heights, *_map_np(uv, scale, shift), wrap=wrap)
        results[name] = _errors(value, ref, valid)
    print(f"Cycles max/median |error|: {results}")
    for name, (worst, _) in results.items():
        assert worst < EXACT_BOUND, name


def test_eevee_channels_and_colour(clean_blender, tmp_path):
    """An RGBA float image: COLOR (all three channels) and the single channels G and A."""
    rng = np.random.default_rng(11)
    rgba = rng.random((H, W, 4)).astype(np.float32)
    path = tmp_path / "rgba.exr"
    write_image(os.fspath(path), rgba, bits=32, overwrite=True)
    image = load_image(path, non_color=True, check_existing=False, alpha_mode="CHANNEL_PACKED")
    image.use_half_precision = False
    info = _scene()
    uv0, _, hit, _ = info.rays()

    mat = _new_material("colour")
    b = TreeBuilder(mat.node_tree)
    uv = _map(b, b.node("ShaderNodeUVMap").outputs["UV"], 1.0, REPEAT_SHIFT)
    rgb, _alpha = sampling.add_bilinear_node(b, image, uv, channel="COLOR")
    px = ph.render_emission(info, mat, rgb, "EEVEE", tmp_path / "colour.exr")
    valid = _interior(hit & (px[..., 3] > 0.999))
    ref = texture.sample_bilinear(rgba, *_map_np(uv0, 1.0, REPEAT_SHIFT), wrap="repeat")
    worst_rgb = max(_errors(px[..., c], ref[..., c], valid)[0] for c in range(3))

    mat = _new_material("channels")
    b = TreeBuilder(mat.node_tree)
    uv = _map(b, b.node("ShaderNodeUVMap").outputs["UV"], 1.0, REPEAT_SHIFT)
    g = sampling.sample_bilinear(b, image, uv, channel="G")
    a = sampling.sample_bilinear(b, image, uv, channel="A")
    lum = sampling.sample_bilinear(b, image, uv, channel="LUMINANCE")
    px = ph.render_emission(info, mat, b.combine(g, a, lum), "EEVEE", tmp_path / "channels.exr")
    lum_ref = ref[..., :3] @ np.array(sampling.REC709)
    e_g = _errors(px[..., 0], ref[..., 1], valid)[0]
    e_a = _errors(px[..., 1], ref[..., 3], valid)[0]
    e_l = _errors(px[..., 2], lum_ref, valid)[0]
    print(f"Eevee channel max |error|: RGB {worst_rgb}, G {e_g}, A {e_a}, luminance {e_l}")
    # Plain read-back through the half-float film (ulp 2^-11 below 1).
    assert max(worst_rgb, e_g, e_a, e_l) < 1e-3


# --- inside a shader repeat zone (how the parallax groups read heights) --------------------

LOOP_STEPS = 5
LOOP_DELTA = (0.043, -0.029)  # UV step per iteration (texels: ~1.0, ~0.6)


def _loop_mean(b, image, mode="EXACT", steps=LOOP_STEPS):
    """Mean of h(uv + k * delta), k < steps, summed in a repeat zone: one group node per read."""
    uv = _map(b, b.node("ShaderNodeUVMap").outputs["UV"], 1.0, REPEAT_SHIFT)
    rin, rout = b.repeat_zone((("Acc", "FLOAT"), ("UV", "VECTOR")), steps)
    rin.inputs["Acc"].default_value = 0.0
    b.link(uv, rin.inputs["UV"])
    h = sampling.add_bilinear_node(b, image, rin.outputs["UV"], mode=mode)
    b.link(b.add(rin.outputs["Acc"], h), rout.inputs["Acc"])
    b.link(b.vadd(rin.outputs["UV"], (LOOP_DELTA[0], LOOP_DELTA[1], 0.0)), rout.inputs["UV"])
    return b.div(rout.outputs["Acc"], float(steps))


def _loop_material(image, name):
    """Emission-ready: the loop mean, s and t of the unmapped UV."""
    mat = _new_material(name)
    b = TreeBuilder(mat.node_tree)
    mean = _loop_mean(b, image)
    s, t, _ = b.separate(b.node("ShaderNodeUVMap").outputs["UV"])
    return mat, b, mean, s, t


def _loop_reference(heights, uv, steps=LOOP_STEPS):
    s, t = _map_np(uv, 1.0, REPEAT_SHIFT)
    return np.mean([texture.sample_bilinear(heights, s + k * LOOP_DELTA[0], t + k * LOOP_DELTA[1])
                    for k in range(steps)], axis=0)


def _check_loop_errors(label, px_eevee, px_cycles, hit, heights, uv0, steps):
    """The loop mean in an Eevee render (split mean, s) and a Cycles one (mean, s, t) within 1e-4
    of :func:`_loop_reference` on the interior pixels each covers (max / median printed)."""
    valid = _interior(hit & (px_eevee[..., 3] > 0.999))
    e_eevee = _errors(_unsplit(px_eevee[..., 0], px_eevee[..., 1]), _loop_reference(heights, uv0, steps), valid)
    valid = _interior(hit & (px_cycles[..., 3] > 0.999))
    uv_cycles = px_cycles[..., 1:3].astype(np.float64)
    e_cycles = _errors(px_cycles[..., 0], _loop_reference(heights, uv_cycles, steps), valid)
    print(f"{label} max/median |error|: Eevee {e_eevee}, Cycles {e_cycles}")
    assert e_eevee[0] < 1e-4
    assert e_cycles[0] < 1e-4


@pytest.mark.skipif(not hasattr(bpy.types, "GeometryNodeRepeatInput"), reason="no repeat zones before 5.0")
def test_group_in_repeat_zone_both_engines(clean_blender, tmp_path):
    heights = _heights(12)
    image, _ = ph.height_image(heights, tmp_path)
    image.use_half_precision = False
    info = _scene()
    uv0, _, hit, _ = info.rays()

    mat, b, mean, s, t = _loop_material(image, "loop eevee")
    px_eevee = ph.render_emission(info, mat, b.combine(*_split(b, mean), s), "EEVEE", tmp_path / "loop_eevee.exr")
    mat, b, mean, s, t = _loop_material(image, "loop cycles")
    px_cycles = ph.render_emission(info, mat, b.combine(mean, s, t), "CYCLES", tmp_path / "loop_cycles.exr")
    _check_loop_errors("repeat zone", px_eevee, px_cycles, hit, heights, uv0, LOOP_STEPS)


def test_renamed_images_never_repoint_a_group(clean_blender):
    first = bpy.data.images.new("height", 4, 4)
    g1 = sampling.ensure_bilinear_group(first)
    first.name = "old height"
    second = bpy.data.images.new("height", 4, 4)  # takes the old name
    g2 = sampling.ensure_bilinear_group(second)
    assert g2 is not g1
    assert {n.image for n in g1.nodes if n.bl_idname == "ShaderNodeTexImage"} == {first}
    assert {n.image for n in g2.nodes if n.bl_idname == "ShaderNodeTexImage"} == {second}
    assert sampling.ensure_bilinear_group(second) is g2


def _render_as_is(info, engine, path):
    """Render the plane's material without touching its outputs; (h, w, 4) file order."""
    scene = info.scene
    ph.configure_engine(scene, engine)
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = os.fspath(path)
    bpy.ops.render.render(write_still=True)
    return read_image(os.fspath(path)).pixels.astype(np.float32)


@pytest.mark.skipif(not hasattr(bpy.types, "GeometryNodeRepeatInput"), reason="no repeat zones before 5.0")
def test_one_material_per_engine_outputs(clean_blender, tmp_path):
    """EXACT under an EEVEE-target output, LINEAR under a CYCLES-target one, 32 reads each.

    Cycles compiles only its own output's nodes: 32 EXACT reads in a repeat
    zone overflow Cycles' SVM stack (bpy 5.0.1: EXACT compiles up to 16 reads
    in such a loop, LINEAR up to 64), yet this material renders right in both.
    """
    steps = 32
    heights = _heights(13)
    image, _ = ph.height_image(heights, tmp_path)
    image.use_half_precision = False
    info = _scene()
    mat = _new_material("per engine")
    b = TreeBuilder(mat.node_tree)
    for target, mode in (("EEVEE", "EXACT"), ("CYCLES", "LINEAR")):
        mean = _loop_mean(b, image, mode=mode, steps=steps)
        s, t, _ = b.separate(b.node("ShaderNodeUVMap").outputs["UV"])
        rgb = b.combine(*_split(b, mean), s) if target == "EEVEE" else b.combine(mean, s, t)
        emit = b.node("ShaderNodeEmission")
        b.link(rgb, emit.inputs["Color"])
        out = b.node("ShaderNodeOutputMaterial", target=target)
        b.link(emit.outputs["Emission"], out.inputs["Surface"])
    ph.assign_material(info, mat)
    uv0, _, hit, _ = info.rays()

    _check_loop_errors(f"per-engine outputs, {steps} reads,", _render_as_is(info, "EEVEE", tmp_path / "eevee.exr"),
                       _render_as_is(info, "CYCLES", tmp_path / "cycles.exr"), hit, heights, uv0, steps)


def test_resized_image_rebuilds_its_group(clean_blender):
    image = bpy.data.images.new("height", 4, 4)
    g = sampling.ensure_bilinear_group(image)

    def scale_constants(group):
        return {tuple(n.inputs[1].default_value)[:2] for n in group.nodes
                if n.bl_idname == "ShaderNodeVectorMath" and n.operation == "MULTIPLY_ADD"}

    assert (4.0, 4.0) in scale_constants(g)
    image.scale(8, 6)
    assert sampling.ensure_bilinear_group(image) is g
    assert (8.0, 6.0) in scale_constants(g) and (4.0, 4.0) not in scale_constants(g)
