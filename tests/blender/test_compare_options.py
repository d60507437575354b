# SPDX-License-Identifier: GPL-3.0-or-later
"""The comparison's options that separate causes: emission sampling, lighting, reference shadows and
shading, clamped edges, inside scores, input refusals, leftovers, and failures that fail."""

import json
import math
import os
import subprocess
import sys

import bpy
import numpy as np
import pytest

from addon import compare
from addon.cli import main as cli_main
from addon.compare import report, scene as cscene, scoring
from addon.core import metrics
from addon.core.errors import BumpKitError, ImageReadError, InvalidImageError
from addon.io import imageio

from specs import break_technique


def _write(path, h):
    imageio.write_image(path, np.asarray(h, dtype=np.float64), bits=16, overwrite=True)
    return str(path)


@pytest.fixture(scope="module")
def maps(tmp_path_factory):
    """Generated height maps: noise terraces, a wide pit, and bricks with a trench at the far edge."""
    d = tmp_path_factory.mktemp("maps")
    rng = np.random.default_rng(11)
    n = 48
    terraces = np.round(rng.random((6, 6)) * 3) / 3
    terraces = np.kron(terraces, np.ones((8, 8)))
    pit = np.ones((n, n))
    pit[12:36, 12:36] = 0.0
    yy, xx = np.mgrid[0:n, 0:n]
    bricks = np.where(((yy % 8) < 2) | (((xx + ((yy // 8) % 2) * 8) % 16) < 2), 0.0, 1.0)
    return {"terraces": _write(d / "terraces.png", terraces), "pit": _write(d / "pit.png", pit),
            "bricks": _write(d / "bricks.png", bricks)}


def _opts(height, out, **kw):
    base = dict(height_path=height, out_dir=str(out), engines=("cycles",), angles=(45,), techniques=("flat",),
                height_scale=0.1, midlevel=1.0, resolution=48, samples=4, cycles_displacement=False)
    base.update(kw)
    return compare.CompareOptions(**base)


def _rgba(out, tech, angle=45):
    return compare.read_rgba(os.path.join(out, compare.render_name("cycles", angle, tech)))


def _linear(srgb):
    srgb = np.asarray(srgb, dtype=np.float64)
    return np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)


# ---------------------------------------------------------------------------
# emission sampling
# ---------------------------------------------------------------------------

def test_emission_shading_is_not_sampled_as_a_light(maps, tmp_path):
    cs = compare.build_scene(_opts(maps["terraces"], tmp_path, techniques=("flat", "pom"), shading="EMISSION",
                                   cycles_displacement=True))
    mats = [m for obj in cs.objects.values() for m in obj.data.materials]
    assert len(mats) == 4
    assert all(m.cycles.emission_sampling == "NONE" for m in mats)
    lit = compare.build_scene(_opts(maps["terraces"], tmp_path, techniques=("flat",)))
    assert all(m.cycles.emission_sampling == "AUTO" for obj in lit.objects.values() for m in obj.data.materials)


# ---------------------------------------------------------------------------
# lighting
# ---------------------------------------------------------------------------

def test_lighting_switches_sun_and_world(maps, tmp_path):
    for lighting, sun_hidden, world in (("SUN", False, 0.0), ("WORLD", True, 1.0), ("BOTH", False, 1.0)):
        cs = compare.build_scene(_opts(maps["terraces"], tmp_path, lighting=lighting))
        bg = next(n for n in cs.world.node_tree.nodes if n.bl_idname == "ShaderNodeBackground")
        assert cs.sun.hide_render == sun_hidden and bg.inputs["Strength"].default_value == world, lighting
    with pytest.raises(BumpKitError):
        _opts(maps["terraces"], tmp_path, lighting="MOON").check()


def test_both_lights_are_the_sum_of_each(maps, tmp_path):
    """Light adds: the flat plane's linear radiance under sun + world is the sum of the two alone."""
    lin = {}
    for lighting in ("SUN", "WORLD", "BOTH"):
        out = tmp_path / lighting
        compare.run_comparison(_opts(maps["terraces"], out, lighting=lighting, samples=16))
        rgba = _rgba(out, "flat")
        lin[lighting] = _linear(rgba[:, :, :3]), rgba[:, :, 3] > 0.99
    inside = lin["SUN"][1] & lin["WORLD"][1] & lin["BOTH"][1]
    assert inside.sum() > 500
    total = lin["SUN"][0] + lin["WORLD"][0]
    err = np.abs(total - lin["BOTH"][0])[inside]
    assert err.mean() < 0.01, err.mean()
    # And each light alone contributes something visible.
    assert lin["SUN"][0][inside].mean() > 0.05 and lin["WORLD"][0][inside].mean() > 0.02


# ---------------------------------------------------------------------------
# reference shadows and shading
# ---------------------------------------------------------------------------

def test_reference_shadows_off_lights_the_pit_floor(maps, tmp_path):
    runs = {}
    for shadows in (True, False):
        out = tmp_path / str(shadows)
        compare.run_comparison(_opts(maps["pit"], out, height_scale=0.3, angles=(60,), lighting="SUN",
                                     reference_shadows=shadows, samples=4))
        runs[shadows] = _rgba(out, "displace", 60), _rgba(out, "flat", 60)
    on, off = runs[True][0], runs[False][0]
    brighter = (off[:, :, :3].mean(axis=2) - on[:, :, :3].mean(axis=2)) > 0.1
    # The sun (about 55 degrees high) shades a band of the 0.3-deep pit's floor: about 0.2 units wide.
    assert brighter.sum() > 20, brighter.sum()
    assert ((on[:, :, :3].mean(axis=2) - off[:, :, :3].mean(axis=2)) > 0.1).sum() == 0
    # Only the references change: the techniques' planes render the same.
    np.testing.assert_array_equal(runs[True][1], runs[False][1])
    cs = compare.build_scene(_opts(maps["pit"], tmp_path, techniques=("flat", "pom"), reference_shadows=False,
                                   cycles_displacement=True))
    assert {t: o.visible_shadow for t, o in cs.objects.items()} == {
        "displace": False, "cycles_displacement": False, "flat": True, "pom": True}


def test_reference_shading_flat_or_smooth(maps, tmp_path):
    scores = {}
    for shading in ("FLAT", "SMOOTH"):
        cs = compare.build_scene(_opts(maps["bricks"], tmp_path, reference_shading=shading,
                                       cycles_displacement=True))
        for ref in ("displace", "cycles_displacement"):
            smooth = np.empty(len(cs.objects[ref].data.polygons), bool)
            cs.objects[ref].data.polygons.foreach_get("use_smooth", smooth)
            assert smooth.all() == (shading == "SMOOTH") and smooth.any() == (shading == "SMOOTH"), (ref, shading)
        assert not any(p.use_smooth for p in cs.objects["flat"].data.polygons)
        bpy.data.scenes.remove(cs.scene)
        out = tmp_path / shading
        result = compare.run_comparison(_opts(maps["bricks"], out, reference_shading=shading, lighting="SUN",
                                              cycles_displacement=True, samples=4))
        scores[shading] = {r["technique"]: r for r in result.document["results"]}
    # Blender's two references agree when both shade the facets they are made of; smoothing the
    # normals makes them disagree (they interpolate different normals), see docs/comparison.md.
    flat = scores["FLAT"]["cycles_displacement"]["psnr"]
    smooth = scores["SMOOTH"]["cycles_displacement"]["psnr"]
    assert (flat == "inf" or flat > 60.0) and smooth < 50.0, (flat, smooth)


# ---------------------------------------------------------------------------
# clamped edges
# ---------------------------------------------------------------------------

def test_clamp_is_refused_where_the_texture_does_not_cover_the_plane_once(maps, tmp_path):
    for bad in (dict(uv_scale=2.0), dict(surface="sphere")):
        with pytest.raises(BumpKitError, match="clamp"):
            _opts(maps["bricks"], tmp_path, wrap="CLAMP", **bad).check()
    cs = compare.build_scene(_opts(maps["bricks"], tmp_path, wrap="CLAMP", cycles_displacement=True))
    assert cs.objects["displace"].modifiers["BumpKit Displace"].texture.extension == "EXTEND"
    tex = [n for n in cs.objects["cycles_displacement"].active_material.node_tree.nodes
           if n.bl_idname == "ShaderNodeTexImage" and n.image == cs.height_image]
    assert [t.extension for t in tex] == ["EXTEND"]


def _top_outline(alpha):
    cover = alpha > 0.5
    return np.where(cover.any(axis=0), np.argmax(cover, axis=0), -1)


@pytest.mark.parametrize("tech", ["pom", "cone"])
def test_clamp_silhouettes_follow_the_displaced_outline(maps, tmp_path, tech):
    """Bricks with mortar along the far edge: the Displace plane's far outline sinks into that trench.
    Clamped, the marched Mask cuts the plane there too; repeated, the far edge stays where the plane is."""
    err = {}
    for wrap in ("REPEAT", "CLAMP"):
        out = tmp_path / wrap
        compare.run_comparison(_opts(maps["bricks"], out, wrap=wrap, techniques=(tech,), angles=(20,),
                                     height_scale=0.25, resolution=64, samples=1, shading="EMISSION"))
        ref = _top_outline(_rgba(out, "displace", 20)[:, :, 3])
        got = _top_outline(_rgba(out, tech, 20)[:, :, 3])
        cols = (ref >= 0) & (got >= 0)
        err[wrap] = np.abs(ref - got)[cols].mean()
    assert err["CLAMP"] < 1.0 and err["CLAMP"] < 0.6 * err["REPEAT"], err


# ---------------------------------------------------------------------------
# inside scores
# ---------------------------------------------------------------------------

def _erode_brute(mask, r):
    h, w = mask.shape
    out = np.zeros_like(mask)
    for y in range(h):
        for x in range(w):
            y0, y1, x0, x1 = y - r, y + r + 1, x - r, x + r + 1
            out[y, x] = y0 >= 0 and x0 >= 0 and y1 <= h and x1 <= w and mask[y0:y1, x0:x1].all()
    return out


def test_inside_scores_in_metrics_json(maps, tmp_path):
    result = compare.run_comparison(_opts(maps["terraces"], tmp_path, techniques=("flat", "parallax"),
                                          angles=(45,)))
    with open(os.path.join(tmp_path, "metrics.json"), encoding="utf-8") as fh:
        rows = {r["technique"]: r for r in json.load(fh)["results"]}
    ref = _rgba(tmp_path, "displace")
    for tech in ("flat", "parallax"):
        test = _rgba(tmp_path, tech)
        inside = _erode_brute((test[:, :, 3] > 0.5) & (ref[:, :, 3] > 0.5), scoring.INSIDE_RADIUS)
        if not np.array_equal(inside, scoring.inside_mask(test, ref)):
            # erode() may treat the image border differently; the mask must still agree inside it.
            r = scoring.INSIDE_RADIUS
            assert np.array_equal(inside[r:-r, r:-r], scoring.inside_mask(test, ref)[r:-r, r:-r])
        a, b = metrics.over_black(test), metrics.over_black(ref)
        diff = (a - b)[scoring.inside_mask(test, ref)]
        expect = 20 * math.log10(1.0 / math.sqrt(np.mean(diff * diff)))
        assert rows[tech]["psnr_inside"] == pytest.approx(expect, abs=1e-9)
        assert rows[tech]["ssim_inside"] == pytest.approx(metrics.ssim(a, b, scoring.inside_mask(test, ref)))
        assert -1.0 <= rows[tech]["ssim_inside"] <= 1.0
    assert rows["displace"]["psnr_inside"] == "inf" and rows["displace"]["ssim_inside"] == pytest.approx(1.0)
    md = open(result.metrics_md, encoding="utf-8").read()
    assert "PSNR inside dB | SSIM inside" in md
    assert f"{rows['parallax']['ssim_inside']:.4f}" in md


# ---------------------------------------------------------------------------
# --color (and the height map) validated before anything renders
# ---------------------------------------------------------------------------

def _bad_images(d):
    good = d / "good.png"
    _write(good, np.full((16, 16), 0.5))
    data = good.read_bytes()
    (d / "truncated.png").write_bytes(data[: len(data) // 2])
    (d / "empty.png").write_bytes(b"")
    (d / "notes.jpg").write_bytes(b"\xff\xd8\xff\xe0 not really")
    nan = np.full((8, 8, 3), 0.5, np.float32)
    nan[2, 3, 1] = np.nan
    imageio.write_image(d / "nan.exr", nan, bits=32, overwrite=True)
    inf = np.full((8, 8), 0.5, np.float32)
    inf[0, 0] = np.inf
    imageio.write_image(d / "inf.exr", inf, bits=32, overwrite=True)
    (d / "folder.png").mkdir()
    return {"missing": (str(d / "missing.png"), "no such file"), "truncated": (str(d / "truncated.png"), ""),
            "empty": (str(d / "empty.png"), ""), "unsupported": (str(d / "notes.jpg"), "unsupported"),
            "nan": (str(d / "nan.exr"), "not finite"), "inf": (str(d / "inf.exr"), "not finite"),
            "folder": (str(d / "folder.png"), "not a regular file")}


@pytest.mark.parametrize("role", ["--color", "height"])
def test_unusable_images_are_refused_before_rendering(maps, tmp_path, capsys, role):
    cases = _bad_images(tmp_path)
    for case, (path, words) in cases.items():
        out = tmp_path / f"out_{case}"
        args = ["compare", maps["bricks"], "--out", str(out), "--color", path] if role == "--color" else \
            ["compare", path, "--out", str(out)]
        code = cli_main(args + ["--angles", "45", "--techniques", "flat", "--resolution", "16", "--samples", "1"])
        err = capsys.readouterr().err
        assert code == 1, (case, err)
        assert path in err and words in err, (case, err)
        assert ("colour image" if role == "--color" else "height map") in err, (case, err)
        assert "Traceback" not in err
        assert not out.exists() or os.listdir(out) == [], case
    with pytest.raises((ImageReadError, InvalidImageError)):
        compare.check_inputs(_opts(maps["bricks"], tmp_path / "x", color_path=cases["nan"][0]))


def test_color_help_tells_what_the_default_is():
    from addon.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices["compare"]
    help_text = next(a for a in sub._actions if a.dest == "color").help
    assert "Color Grid" not in help_text and "UV checker" in help_text
    # And the default really is that checker, not Blender's generated grid.
    opts = _opts(os.devnull, "/nonexistent")
    img = cscene.load_color(opts)
    from addon.core import sheets

    ref = sheets.uv_checker()
    px = np.empty(len(img.pixels), np.float32)
    img.pixels.foreach_get(px)
    px = px.reshape(ref.shape[0], ref.shape[1], 4)[::-1]  # Blender stores the bottom row first
    assert np.abs(px[:, :, :3] - ref).max() <= 0.5 / 255 + 1e-6


# ---------------------------------------------------------------------------
# leftovers of a killed run, and failures that fail
# ---------------------------------------------------------------------------

def _dead_pid():
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_leftovers_of_a_killed_run_are_removed(maps, tmp_path):
    tmp_path.mkdir(exist_ok=True)
    dead = tmp_path / f"{report.PARTIAL_PREFIX}{_dead_pid()}.cycles_45_flat.png"
    dead.write_bytes(b"half a png")
    alive = tmp_path / f"{report.PARTIAL_PREFIX}1.metrics.json"  # pid 1 runs: another comparison's file
    alive.write_bytes(b"{")
    messages = []
    compare.run_comparison(_opts(maps["terraces"], tmp_path, progress=messages.append))
    assert not dead.exists() and alive.exists()
    assert any("removed 1 partial file" in m for m in messages)
    names = sorted(os.listdir(tmp_path))
    assert names == sorted([alive.name, *compare.options.output_names(_opts(maps["terraces"], tmp_path))])


def test_a_technique_that_breaks_fails_the_run(maps, tmp_path, monkeypatch):
    break_technique(monkeypatch, "POM", RuntimeError("a bug in the POM builder"))
    before = {k: len(getattr(bpy.data, k)) for k in ("objects", "meshes", "materials", "scenes", "images")}
    with pytest.raises(RuntimeError, match="a bug in the POM builder"):
        compare.run_comparison(_opts(maps["terraces"], tmp_path, techniques=("flat", "pom")))
    assert {k: len(getattr(bpy.data, k)) for k in before} == before
    assert os.listdir(tmp_path) == []


def test_reference_shading_auto_follows_the_surface(maps, tmp_path):
    for surface, smooth in (("plane", False), ("cylinder", True)):
        cs = compare.build_scene(_opts(maps["bricks"], tmp_path, surface=surface))
        flags = np.empty(len(cs.objects["displace"].data.polygons), bool)
        cs.objects["displace"].data.polygons.foreach_get("use_smooth", flags)
        assert flags.all() == smooth and flags.any() == smooth, surface
        bpy.data.scenes.remove(cs.scene)


def test_new_options_round_trip_through_the_command_line(maps, tmp_path):
    import shlex

    from addon.cli import build_parser

    opts = _opts(maps["bricks"], tmp_path, lighting="SUN", reference_shadows=False, reference_shading="SMOOTH",
                 wrap="CLAMP", relief_light=False)
    args = build_parser().parse_args(shlex.split(compare.command_line(opts))[3:])
    assert (args.lighting, args.reference_shadows, args.reference_shading, args.wrap, args.relief_light) == (
        "sun", "off", "smooth", "clamp", "off")
    # The default leaves the flag out: earlier command lines stay as they were.
    assert "--relief-light" not in compare.command_line(_opts(maps["bricks"], tmp_path))
    code = cli_main(["compare", maps["bricks"], "--out", str(tmp_path / "bad"), "--wrap", "clamp",
                     "--uv-scale", "2"])
    assert code == 2 and not (tmp_path / "bad").exists()


def test_exact_search_round_trips_and_refuses_bad_values(maps, tmp_path, capsys):
    import shlex

    from addon.cli import build_parser

    parser = build_parser()
    for given, value in (("auto", -1), ("off", 0), ("OFF", 0), ("6", 6)):
        args = parser.parse_args(["compare", maps["bricks"], "--out", str(tmp_path / "x"), "--exact-search", given])
        assert args.exact_search == value
        line = compare.command_line(_opts(maps["bricks"], tmp_path, exact_search=value))
        assert parser.parse_args(shlex.split(line)[3:]).exact_search == value
        assert ("--exact-search" in line) == (value >= 0)
    for bad in ("0.5", "-2", "2000", "fast"):
        with pytest.raises(SystemExit) as info:
            parser.parse_args(["compare", maps["bricks"], "--out", str(tmp_path / "x"), "--exact-search", bad])
        assert info.value.code == 2
    assert "exact-search" in capsys.readouterr().err
    with pytest.raises(BumpKitError, match="exact search"):
        _opts(maps["bricks"], tmp_path, exact_search=-5).check()


def test_commit_renames_all_or_nothing(tmp_path):
    staging = report.Staging(str(tmp_path))
    for name in ("a.png", "metrics.json"):
        with open(staging.path(name), "w") as fh:
            fh.write("new " + name)
    (tmp_path / "metrics.json").write_text("someone else's")
    with pytest.raises(BumpKitError, match="appeared during the run"):
        staging.commit(overwrite=False)
    assert not (tmp_path / "a.png").exists() and (tmp_path / "metrics.json").read_text() == "someone else's"
    staging.commit(overwrite=True)
    assert sorted(os.listdir(tmp_path)) == ["a.png", "metrics.json"]
    assert (tmp_path / "metrics.json").read_text() == "new metrics.json"
    umask = os.umask(0)
    os.umask(umask)
    assert os.stat(tmp_path / "a.png").st_mode & 0o777 == 0o666 & ~umask
