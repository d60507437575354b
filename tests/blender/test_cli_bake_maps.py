# SPDX-License-Identifier: GPL-3.0-or-later
"""Commands bake-height, bake-ao, bake-curvature: round trip, files, batches, refusals."""

import os
import subprocess
import sys

import numpy as np
import pytest

from addon.cli import main
from addon.core import ao, curvature, heightmap as hm
from addon.io import imageio

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from bake_relief import sharp_steps, smooth_noise

PHYS = ["--height-scale", "0.05", "--texel-size", "0.01"]


@pytest.fixture
def height_file(tmp_path):
    path = tmp_path / "relief.png"
    imageio.write_image(path, np.rint(smooth_noise(64, seed=9) * 65535).astype(np.uint16), bits=16)
    return path


def read(path):
    return imageio.read_image(path)


def test_bake_normal_then_bake_height_returns_the_height(height_file, tmp_path):
    normal = tmp_path / "n.png"
    back = tmp_path / "h.png"
    assert main(["bake-normal", str(height_file), "-o", str(normal), *PHYS, "--bits", "16", "-q"]) == 0
    proc = subprocess.run([sys.executable, "-m", "addon", "bake-height", str(normal), "-o", str(back), *PHYS],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "depth 0.0499" in proc.stderr or "depth 0.050" in proc.stderr
    assert "object units" in proc.stderr and "1 of 1 baked" in proc.stdout
    data = read(back)
    assert data.pixels.dtype == np.uint16 and data.pixels.shape == (64, 64, 1)
    assert abs(float(data.metadata["bumpkit:depth"]) - 0.05) < 0.001
    assert data.metadata["bumpkit:depth_units"] == "object units"
    h0 = read(height_file).pixels[..., 0] / 65535.0
    h1 = data.pixels[..., 0] / 65535.0 * float(data.metadata["bumpkit:height_scale"]) / 0.05
    d = (h1 - h1.mean()) - (h0 - h0.mean())
    assert np.sqrt(np.mean(d ** 2)) < 0.002


@pytest.mark.parametrize("method", hm.METHODS)
def test_clamp_directx_hybrid_round_trip(tmp_path, method):
    h = sharp_steps(48, seed=2).astype(np.float32)
    src = tmp_path / "hyb.tif"
    enc = hm.bake_normal_map(h, strength=4, method=method, wrap="clamp", convention="directx",
                             hybrid="alpha", bits=16)
    imageio.write_image(src, enc, bits=16, unassociated_alpha=True)
    out = tmp_path / "back.exr"
    assert main(["bake-height", str(src), "-o", str(out), "--strength", "4", "--method", method,
                 "--wrap", "clamp", "--convention", "directx", "--hybrid", "alpha", "-q"]) == 0
    px = read(out).pixels[..., 0]
    assert px.dtype == np.float32
    g = px * float(read(out).metadata["bumpkit:height_scale"]) / 4.0
    d = (g - g.mean()) - (h - h.mean())
    assert np.sqrt(np.mean(d ** 2)) < 0.01


def test_ao_and_curvature_files_equal_core(height_file, tmp_path):
    h = read(height_file).pixels[..., 0] / np.float32(65535.0)
    a_out, c_out = tmp_path / "a.exr", tmp_path / "c.png"
    assert main(["bake-ao", str(height_file), "-o", str(a_out), *PHYS, "--radius", "0.08",
                 "--directions", "8", "--bits", "32", "-q"]) == 0
    expect = ao.ambient_occlusion(h, 0.05, 0.01, radius=0.08, directions=8)
    assert np.abs(read(a_out).pixels[..., 0] - expect).max() < 1e-6
    meta = read(a_out).metadata
    assert float(meta["bumpkit:radius"]) == pytest.approx(0.08) and meta["bumpkit:weighting"] == "cosine"
    assert main(["bake-curvature", str(height_file), "-o", str(c_out), *PHYS, "--blur", "0,2",
                 "--bits", "16", "-q"]) == 0
    img, ranges = curvature.curvature_map(h, 0.05, 0.01, sigmas=(0.0, 2.0))
    assert np.abs(read(c_out).pixels[..., 0] / 65535.0 - img).max() < 1e-4
    assert read(c_out).metadata["bumpkit:curvature_range"] == ",".join(f"{k:.6g}" for k in ranges)


def test_batches_naming_and_failures(height_file, tmp_path, capsys):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png")
    out = tmp_path / "maps"
    rc = main(["bake-ao", str(height_file), str(bad), "--out-dir", str(out), *PHYS, "--format", "exr", "-q"])
    assert rc == 1
    summary = capsys.readouterr().out
    assert "1 of 2 baked, 1 failed" in summary and "bad.png" in summary
    assert os.listdir(out) == ["relief_ao.exr"]
    assert main(["bake-curvature", str(height_file), "--out-dir", str(out), *PHYS, "-q"]) == 0
    assert (out / "relief_curvature.png").exists()


def test_never_overwrites_without_asking(height_file, tmp_path):
    out = tmp_path / "a.png"
    out.write_bytes(b"keep")
    assert main(["bake-ao", str(height_file), "-o", str(out), *PHYS, "-q"]) == 1
    assert out.read_bytes() == b"keep"
    assert main(["bake-ao", str(height_file), "-o", str(out), *PHYS, "--overwrite", "-q"]) == 0
    assert read(out).pixels.dtype == np.uint8


@pytest.mark.parametrize("argv", [
    ["bake-ao", "X", "-o", "a.png", "--height-scale", "0.1"],                      # missing texel size
    ["bake-ao", "X", "-o", "a.png", *PHYS, "--directions", "3"],
    ["bake-ao", "X", "-o", "a.png", *PHYS, "--radius", "-1"],
    ["bake-ao", "X", "-o", "a.png", *PHYS, "--bits", "32"],                        # png cannot
    ["bake-height", "X", "-o", "a.png", "--strength", "2", "--height-scale", "1", "--texel-size", "1"],
    ["bake-height", "X", "-o", "a.png", "--strength", "0"],
    ["bake-height", "X", "Y", "-o", "a.png"],
    ["bake-curvature", "X", "-o", "a.png", *PHYS, "--range", "0"],
    ["bake-curvature", "X", "-o", "a.png", *PHYS, "--blur", "a,b"],
    ["bake-curvature", "X", "-o", "a.jpg", *PHYS],
])
def test_usage_errors_are_2(tmp_path, argv):
    argv = [str(tmp_path / a) if a in ("X", "Y", "a.png", "a.jpg") else a for a in argv]
    assert main(argv) == 2
    assert not (tmp_path / "a.png").exists()


@pytest.mark.parametrize("flag", ["--range", "--height-scale"])
def test_non_finite_values_name_their_flag(tmp_path, capsys, flag):
    argv = ["bake-curvature", str(tmp_path / "X"), "-o", str(tmp_path / "a.png"), *PHYS, flag, "nan"]
    assert main(argv) == 2
    assert f"{flag} must be a finite number" in capsys.readouterr().err


def test_output_replacing_its_input_is_refused(height_file):
    assert main(["bake-ao", str(height_file), "-o", str(height_file), *PHYS, "--overwrite", "-q"]) == 2  # refused before any work (docs/cli.md: a run that would eat its own input)
    assert read(height_file).pixels.dtype == np.uint16
