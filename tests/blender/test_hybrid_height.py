# SPDX-License-Identifier: GPL-3.0-or-later
"""A hybrid map alone is the one texture: every marching technique reads its height from the
hybrid's alpha (ALPHA) or blue (BLUE), and the march equals the height-image path.

The reference is the same material built from a plain float height image holding the same
numbers; both are rendered (UV and Depth outputs, as emission) in Cycles and Eevee. The input is
made here: smooth value noise with a sharp step and a thin wall (scanned-like relief), and a
hybrid whose RGB holds an unrelated normal (the march must not read it).
"""

import bpy
import numpy as np
import pytest

import parallax_harness as ph
from specs import spec

from addon.blender import materials
from addon.blender.images import array_to_image, load_image
from addon.io.imageio import write_image
from addon.core.errors import BumpKitError
from addon.spec import MaterialSpec, NormalSource

W = 32


def _relief(seed=7):
    rng = np.random.default_rng(seed)
    coarse = rng.random((5, 5))
    x = np.linspace(0, 4, W)
    # value noise by separable linear interpolation of the coarse grid
    rows = np.array([np.interp(x, np.arange(5), coarse[j]) for j in range(5)])
    smooth = np.array([np.interp(x, np.arange(5), rows[:, i]) for i in range(W)]).T
    h = 0.2 + 0.5 * smooth
    h[:, 20:] += 0.25                         # a sharp step
    h[10:12, :] = 0.95                        # a thin wall
    return np.clip(h, 0.0, 1.0).astype(np.float32)


def _hybrid(h, channel, folder=None):
    """A hybrid image: RGB a tilted normal unrelated to h, the height in A or B. With ``folder``
    a float EXR file (unassociated alpha) loaded with alpha mode Channel Packed, else an image made
    in Blender (as the bake operator makes it)."""
    n = np.array([0.3, -0.2, 0.0])
    n[2] = np.sqrt(1 - n[0] ** 2 - n[1] ** 2)
    px = np.empty(h.shape + (4,), np.float32)
    px[..., :3] = (n + 1) / 2
    px[..., 3] = 1.0
    if channel == "ALPHA":
        px[..., 3] = h
    else:
        px[..., 2] = h
    mode = "CHANNEL_PACKED" if channel == "ALPHA" else None
    if folder is None:
        return array_to_image(f"hybrid {channel.lower()}", px, float_buffer=True, alpha_mode=mode)
    path = folder / f"hybrid {channel.lower()}.exr"
    write_image(str(path), px, bits=32, overwrite=True, unassociated_alpha=True)
    return load_image(str(path), alpha_mode=mode, check_existing=False)


def _outputs(sc, mat, engine, folder, tag):
    node = materials.parallax_node(mat)
    uv = ph.render_emission(sc, mat, node.outputs["UV"], engine, folder / f"{tag}_uv.exr", offset=1.0)
    depth = ph.render_emission(sc, mat, node.outputs["Depth"], engine, folder / f"{tag}_d.exr")
    return uv, depth


CASES = [("POM", "ALPHA", "file"), ("POM", "BLUE", "file"), ("RELIEF", "BLUE", "file"),
         ("PARALLAX_LIMITED", "ALPHA", "file"), ("PPDM", "ALPHA", "file"), ("CONE", "BLUE", "file"),
         ("POM", "ALPHA", "memory"), ("PARALLAX", "BLUE", "memory")]


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
@pytest.mark.parametrize("technique,channel,kind", CASES)
def test_hybrid_alone_equals_height_path(clean_blender, tmp_path, no_aniso, technique, channel, kind, engine):
    sc = ph.build_plane_scene(elevation_deg=40.0, resolution=(32, 32))
    h = _relief()
    himg, _ = ph.height_image(h, tmp_path)
    hyb = _hybrid(h, channel, tmp_path if kind == "file" else None)
    eng = "CYCLES" if engine == "CYCLES" else ph.eevee_engine()
    common = dict(height_scale=0.08, steps=24 if technique != "CONE" else 16)
    ref = materials.build_material(sc.plane, spec(technique, himg, **common))
    got = materials.build_material(sc.plane, spec(technique, None, hybrid_image=hyb, hybrid_mode=channel, **common))
    # the hybrid's own channel is read, and its distance / cone bake too
    assert got["bumpkit_technique"] == technique
    uv_ref, d_ref = _outputs(sc, ref, eng, tmp_path, "ref")
    uv_got, d_got = _outputs(sc, got, eng, tmp_path, "got")
    cover = (uv_ref[..., 3] > 0.999) & (uv_got[..., 3] > 0.999)
    assert cover.sum() > 300
    # the march really moved the UVs (a test that could not fail otherwise)
    assert np.max(d_ref[..., 0][cover]) > 0.02
    tol = 1e-5 if engine == "CYCLES" else 2e-3
    assert np.max(np.abs(uv_got[..., :2][cover] - uv_ref[..., :2][cover])) < tol
    assert np.max(np.abs(d_got[..., 0][cover] - d_ref[..., 0][cover])) < tol


def test_hybrid_channel_is_the_height_not_the_luminance(clean_blender, tmp_path):
    """The spec's height of a hybrid alone is its alpha / blue (not its luminance), and the luminance
    read of the same image gives a different march (Cycles)."""
    sc = ph.build_plane_scene(elevation_deg=40.0, resolution=(32, 32))
    h = _relief()
    hyb = _hybrid(h, "ALPHA", tmp_path)
    s = MaterialSpec("POM", None, height_scale=0.08, normal=NormalSource(hybrid_image=hyb, hybrid_channel="ALPHA"))
    assert s.check().height_source is hyb and s.height_channel == "A"
    assert MaterialSpec("POM", hyb, normal=NormalSource(hybrid_image=hyb, hybrid_channel="BLUE")).height_channel == "B"
    other = bpy.data.images.new("other", 4, 4)
    assert MaterialSpec("POM", other, normal=NormalSource(hybrid_image=hyb, hybrid_channel="BLUE")).height_channel is None
    with pytest.raises(BumpKitError, match="no height image"):
        MaterialSpec("POM", None).check()
    got = materials.build_material(sc.plane, s)
    lum = materials.build_material(sc.plane, spec("POM", hyb, height_scale=0.08))
    d_got = ph.render_emission(sc, got, materials.parallax_node(got).outputs["Depth"], "CYCLES", tmp_path / "a.exr")
    d_lum = ph.render_emission(sc, lum, materials.parallax_node(lum).outputs["Depth"], "CYCLES", tmp_path / "b.exr")
    cover = (d_got[..., 3] > 0.999) & (d_lum[..., 3] > 0.999)
    assert np.max(np.abs(d_got[..., 0][cover] - d_lum[..., 0][cover])) > 0.01


def test_displace_and_bump_from_a_hybrid_alone(clean_blender):
    """Techniques that read a plain image get the hybrid's channel as its own float image."""
    sc = ph.build_plane_scene(elevation_deg=40.0, resolution=(16, 16))
    h = _relief()
    hyb = _hybrid(h, "BLUE")
    mat = materials.build_material(sc.plane, spec("DISPLACE_MODIFIER", None, hybrid_image=hyb, hybrid_mode="BLUE"))
    copy = bpy.data.objects[mat["bumpkit_displace_object"]]
    img = copy.modifiers["BumpKit Displace"].texture.image
    assert img.name == "hybrid blue height B"
    from addon.blender.images import height_of_image
    np.testing.assert_allclose(height_of_image(img)[0], h, atol=1e-6)


def test_setup_material_operator_takes_a_hybrid_alone(clean_blender):
    sc = ph.build_plane_scene(elevation_deg=40.0, resolution=(16, 16))
    hyb = _hybrid(_relief(), "ALPHA")
    bpy.context.view_layer.objects.active = sc.plane
    assert bpy.ops.bumpkit.setup_material(technique="RELIEF", hybrid_image=hyb.name, hybrid_channel="AUTO") == {
        "FINISHED"}
    mat = sc.plane.active_material
    group = materials.parallax_node(mat).node_tree
    assert "hybrid_alpha=hybrid alpha" in group.name and "BumpKit Bilinear v1 A [hybrid alpha]" in bpy.data.node_groups
    assert bpy.ops.bumpkit.setup_material(technique="RELIEF") == {"CANCELLED"}


@pytest.mark.parametrize("channel", ["alpha", "blue"])
def test_compare_runs_from_a_hybrid_map(clean_blender, tmp_path, channel):
    """``compare HYBRID --hybrid alpha|blue``: the same renders as from the height map (emission)."""
    from addon import compare
    from addon.cli import main

    src = tmp_path / "h.png"
    write_image(str(src), _relief(), bits=16, overwrite=True)
    hyb = tmp_path / f"hyb_{channel}.tif"
    assert main(["bake-normal", str(src), "-o", str(hyb), "--hybrid", channel, "--bits", "16"]) == 0
    renders = {}
    for name, path, hybrid in (("height", src, None), ("hybrid", hyb, channel.upper())):
        opts = compare.CompareOptions(str(path), str(tmp_path / name), angles=(45,), techniques=("pom", "cone"),
                                      resolution=32, shading="EMISSION", hybrid=hybrid)
        compare.run_comparison(opts)
        renders[name] = {t: compare.read_rgba(str(tmp_path / name / compare.render_name("cycles", 45, t)))
                         for t in ("displace", "pom", "cone")}
    for t in ("displace", "pom", "cone"):
        # 8-bit renders: at most one code apart (the same heights, read from another file type)
        np.testing.assert_allclose(renders["hybrid"][t], renders["height"][t], atol=1.01 / 255, err_msg=t)
    assert "--hybrid " + channel in compare.command_line(opts)


def test_panel_builds_from_a_hybrid_alone(clean_blender):
    """Image Is: Alpha Hybrid passes the picked image as the hybrid, no height image, its channel."""
    import test_packaging as tp

    bpy.ops.mesh.primitive_plane_add()
    s = bpy.context.scene.bumpkit
    s.height_image = bpy.data.images.new("hyb", 8, 8)
    s.technique = "POM"
    for kind, channel in (("ALPHA", "ALPHA"), ("BLUE", "BLUE")):
        s.image_kind = kind
        log = tp._draw()
        assert ("prop", "image_kind") in log
        values = [e for e in log if e[0] == "operator" and e[1] == "bumpkit.setup_material"][0][4]
        assert values["hybrid_image"] == "hyb" and values["height_image"] == "" and values["hybrid_channel"] == channel
    s.image_kind = "HEIGHT"
    values = [e for e in tp._draw() if e[0] == "operator" and e[1] == "bumpkit.setup_material"][0][4]
    assert values["height_image"] == "hyb" and "hybrid_image" not in values


@pytest.mark.parametrize("channel", ["ALPHA", "BLUE"])
def test_hybrid_disc_shadow_reads_the_height_channel(clean_blender, tmp_path, channel):
    """The sun-disc march of a hybrid alone samples the hybrid's height channel, as the height
    path does (its samples read the luminance of the normal's colours before)."""
    sc = ph.build_plane_scene(elevation_deg=40.0, resolution=(32, 32))
    h = _relief()
    himg, _ = ph.height_image(h, tmp_path)
    hyb = _hybrid(h, channel, tmp_path)
    common = dict(height_scale=0.2, steps=24, shadow="DISC", light_direction=(0.9, 0.3, 0.12))
    ref = materials.build_material(sc.plane, spec("POM", himg, **common))
    got = materials.build_material(sc.plane, spec("POM", None, hybrid_image=hyb, hybrid_mode=channel, **common))
    shadows = []
    for mat, tag in ((ref, "ref"), (got, "got")):
        node = materials.parallax_node(mat)
        shadows.append(ph.render_emission(sc, mat, node.outputs["Shadow"], "CYCLES", tmp_path / f"{tag}_s.exr"))
    cover = (shadows[0][..., 3] > 0.999) & (shadows[1][..., 3] > 0.999)
    assert cover.sum() > 300 and 0.05 < shadows[0][..., 0][cover].mean() < 0.95
    assert np.max(np.abs(shadows[1][..., 0][cover] - shadows[0][..., 0][cover])) < 1e-4
