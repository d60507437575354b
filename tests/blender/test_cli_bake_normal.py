# SPDX-License-Identifier: GPL-3.0-or-later
"""Command line ``bake-normal``: exit codes, batches, naming, refusals.

A few cases run ``python -m addon`` in a subprocess (the real entry point);
the rest call ``addon.cli.main`` in-process to keep the suite quick.
"""

import os
import subprocess
import sys

import numpy as np
import pytest

from addon.io import imageio
from addon.cli import main
from addon.core import heightmap as hm

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def ramp(bits=16, size=(20, 24)):
    """Height rising toward the top of the file (row 0), as integer codes."""
    top = 255 if bits == 8 else 65535
    rows = np.linspace(1.0, 0.0, size[0])[:, None] * np.ones((1, size[1]))
    return np.rint(rows * top).astype(np.uint8 if bits == 8 else np.uint16)


@pytest.fixture
def heights(tmp_path):
    a = tmp_path / "a.png"
    b = tmp_path / "b.tif"
    imageio.write_image(a, ramp(16), bits=16)
    imageio.write_image(b, np.random.default_rng(0).random((16, 16)).astype(np.float32), bits=32)
    return a, b


def run_subprocess(*args):
    env = dict(os.environ)
    return subprocess.run([sys.executable, "-m", "addon", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, env=env, timeout=120)


def test_subprocess_success_and_orientation(heights, tmp_path):
    a, _ = heights
    out = tmp_path / "n.png"
    proc = run_subprocess("bake-normal", a, "-o", out, "--strength", "30", "--bits", "16", "--wrap", "clamp")
    assert proc.returncode == 0, proc.stderr
    assert "[1/1]" in proc.stderr and "1 of 1 baked" in proc.stdout
    px = imageio.read_image(out).pixels
    assert px.dtype == np.uint16 and px.shape == (20, 24, 3)
    # The height rises toward the top of the file: G < 0.5 in OpenGL convention.
    assert (px[2:-2, 2:-2, 1] < 32768).all() and (px[2:-2, 2:-2, 0] == 32768).all()
    expect = hm.bake_normal_map(ramp(16) / np.float32(65535), strength=30, wrap="clamp", bits=16)
    assert np.array_equal(px, expect)


def test_subprocess_usage_error_is_2(heights, tmp_path):
    a, b = heights
    proc = run_subprocess("bake-normal", a, b, "-o", tmp_path / "x.png")
    assert proc.returncode == 2 and "exactly one input" in proc.stderr
    proc = run_subprocess("bake-normal", a)  # neither -o nor --out-dir
    assert proc.returncode == 2
    assert not (tmp_path / "x.png").exists()


def test_subprocess_batch_with_bad_input_is_1(heights, tmp_path):
    a, b = heights
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"\x89PNG garbage")
    out = tmp_path / "maps"
    proc = run_subprocess("bake-normal", a, bad, b, "--out-dir", out)
    assert proc.returncode == 1
    assert sorted(os.listdir(out)) == ["a_normal.png", "b_normal.png"]
    assert "2 of 3 baked, 1 failed" in proc.stdout and "bad.png" in proc.stdout
    assert "FAILED" in proc.stderr


def test_out_dir_naming_hybrid_and_format(heights, tmp_path):
    a, b = heights
    out = tmp_path / "o"
    assert main(["bake-normal", str(a), str(b), "--out-dir", str(out), "--hybrid", "alpha",
                 "--format", "tif", "--bits", "16", "-q"]) == 0
    assert sorted(os.listdir(out)) == ["a_hybrid.tif", "b_hybrid.tif"]
    px = imageio.read_image(out / "a_hybrid.tif", unassociated_alpha=True).pixels
    assert px.shape == (20, 24, 4)
    assert np.array_equal(px[..., 3], ramp(16))  # the height, unchanged, in alpha
    assert main(["bake-normal", str(a), "--out-dir", str(out), "--format", "exr", "-q"]) == 0
    data = imageio.read_image(out / "a_normal.exr")
    assert data.is_float and data.bits == 32 and data.pixels.min() < 0  # n as is


@pytest.mark.parametrize("ext,bits", [("png", 8), ("png", 16), ("tif", 16), ("tif", 32), ("exr", 32)])
def test_hybrid_alpha_zero_height_keeps_normal(tmp_path, ext, bits):
    # Alpha is data: where h = 0 the RGB normal must survive the file (unassociated).
    h = np.zeros((8, 8), np.uint16)
    h[:, 4:] = 65535
    src = tmp_path / "step.png"
    imageio.write_image(src, h, bits=16)
    out = tmp_path / f"step_hybrid.{ext}"
    assert main(["bake-normal", str(src), "-o", str(out), "--hybrid", "alpha", "--bits", str(bits),
                 "--strength", "2", "-q"]) == 0
    px = imageio.read_image(out, unassociated_alpha=True).pixels
    expect = hm.bake_normal_map(h / np.float32(65535), strength=2, hybrid="alpha", bits=bits)
    assert np.array_equal(px, expect)
    assert (px[:, 3, 3] == 0).all() and (px[:, 3, 0] < expect[0, 1, 0]).all()  # column 1 is flat: mid code


def test_blue_hybrid_and_options(heights, tmp_path):
    a, _ = heights
    out = tmp_path / "h.png"
    assert main(["bake-normal", str(a), "-o", str(out), "--hybrid", "blue", "--method", "scharr",
                 "--height-scale", "0.1", "--texel-size", "0.01", "--convention", "directx",
                 "--invert", "--wrap", "clamp", "-q"]) == 0
    px = imageio.read_image(out).pixels
    expect = hm.bake_normal_map(ramp(16) / np.float32(65535), strength=10.0, method="scharr",
                                hybrid="blue", convention="directx", invert=True, wrap="clamp", bits=8)
    assert np.array_equal(px, expect)


def test_channel_option(tmp_path):
    rgb = np.zeros((8, 8, 3), np.uint8)
    rgb[..., 1] = ramp(8, (8, 8))
    src = tmp_path / "rgb.png"
    imageio.write_image(src, rgb, bits=8)
    out_g = tmp_path / "g.png"
    assert main(["bake-normal", str(src), "-o", str(out_g), "--channel", "g", "--strength", "9", "-q"]) == 0
    expect = hm.bake_normal_map(rgb[..., 1] / np.float32(255), strength=9, bits=8)
    assert np.array_equal(imageio.read_image(out_g).pixels, expect)
    assert main(["bake-normal", str(src), "-o", str(tmp_path / "a.png"), "--channel", "A", "-q"]) == 1
    assert not (tmp_path / "a.png").exists()


def test_overwrite_and_refusal_leave_files_unchanged(heights, tmp_path):
    a, _ = heights
    out = tmp_path / "n.png"
    out.write_bytes(b"precious")
    assert main(["bake-normal", str(a), "-o", str(out), "-q"]) == 1
    assert out.read_bytes() == b"precious"
    assert main(["bake-normal", str(a), "-o", str(out), "--overwrite", "-q"]) == 0
    assert imageio.read_image(out).pixels.shape == (20, 24, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.tif", "n.png"]


@pytest.mark.parametrize("argv", [
    ["-o", "{t}/x.png", "--bits", "32"],           # PNG holds 8/16
    ["-o", "{t}/x.exr", "--bits", "8"],            # EXR holds 16 half / 32 float
    ["-o", "{t}/x.jpg"],                           # unsupported output format
    ["--out-dir", "{t}/d", "--format", "png", "--bits", "32"],
    ["-o", "{t}/x.png", "--strength", "2", "--height-scale", "1", "--texel-size", "1"],
    ["-o", "{t}/x.png", "--height-scale", "1"],
    ["-o", "{t}/x.png", "--texel-size", "0", "--height-scale", "1"],
    ["-o", "{t}/x.png", "--method", "prewitt"],
    ["-o", "{t}/x.png", "--format", "tif"],
    ["-o", "{t}/x.png", "--strength", "nan"],
])
def test_usage_errors_are_2_and_write_nothing(heights, tmp_path, argv):
    a, _ = heights
    before = sorted(os.listdir(tmp_path))
    assert main(["bake-normal", str(a)] + [x.format(t=tmp_path) for x in argv]) == 2
    assert sorted(os.listdir(tmp_path)) == before


def test_bits_per_format_accepted(heights, tmp_path):
    a, _ = heights
    for name, bits in [("x8.png", 8), ("x16.png", 16), ("x8.tif", 8), ("x16.tif", 16), ("x32.tif", 32),
                       ("xh.exr", 16), ("xf.exr", 32)]:
        assert main(["bake-normal", str(a), "-o", str(tmp_path / name), "--bits", str(bits), "-q"]) == 0, name
        data = imageio.read_image(tmp_path / name)
        assert data.bits == bits


def test_refusals_in_batch(heights, tmp_path):
    a, b = heights
    nan = tmp_path / "nan.exr"
    px = np.full((4, 4), 0.5, np.float32)
    px[0, :3] = np.nan
    imageio.write_image(nan, px, bits=32)
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    out = tmp_path / "o"
    out.mkdir()
    (out / "b_normal.png").write_bytes(b"keep")
    code = main(["bake-normal", str(a), str(nan), str(empty), str(tmp_path / "missing.png"),
                 str(tmp_path / "x.bmp"), str(b), "--out-dir", str(out), "-q"])
    assert code == 1
    assert sorted(os.listdir(out)) == ["a_normal.png", "b_normal.png"]
    assert (out / "b_normal.png").read_bytes() == b"keep"


def test_messages_name_file_and_problem(heights, tmp_path, capsys):
    nan = tmp_path / "nan.exr"
    px = np.full((4, 4), 0.5, np.float32)
    px[1, :2] = np.inf
    imageio.write_image(nan, px, bits=32)
    assert main(["bake-normal", str(nan), str(tmp_path / "gone.png"), "--out-dir", str(tmp_path / "o")]) == 1
    out = capsys.readouterr()
    assert "nan.exr: 2 texel(s) are not finite" in out.out
    assert "gone.png: no such file" in out.out
    assert "0 of 2 baked, 2 failed" in out.out


def test_same_output_twice_in_batch(tmp_path):
    d1, d2 = tmp_path / "d1", tmp_path / "d2"
    d1.mkdir()
    d2.mkdir()
    imageio.write_image(d1 / "h.png", ramp(8), bits=8)
    imageio.write_image(d2 / "h.png", ramp(8)[::-1].copy(), bits=8)
    out = tmp_path / "o"
    assert main(["bake-normal", str(d1 / "h.png"), str(d2 / "h.png"), "--out-dir", str(out),
                 "--overwrite", "-q"]) == 1
    # The first stays: the second did not silently replace it.
    expect = hm.bake_normal_map(ramp(8) / np.float32(255), bits=8)
    assert np.array_equal(imageio.read_image(out / "h_normal.png").pixels, expect)


def test_registered_blender_command(heights, tmp_path):
    # `blender -b -c bumpkit bake-normal ...` goes through the registered function.
    from addon.cli import blender as cli_blender

    assert cli_blender._handle is not None
    a, _ = heights
    out = tmp_path / "via_blender.png"
    assert cli_blender._run(["bake-normal", str(a), "-o", str(out), "-q"]) == 0
    assert out.exists()
    assert cli_blender._run(["bake-normal", str(a), "-o", str(out), "-q"]) == 1
