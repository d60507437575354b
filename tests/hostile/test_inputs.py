# SPDX-License-Identifier: GPL-3.0-or-later
"""Every input validated like the height map, before reading: missing,
truncated, empty, huge header, unsupported, non-finite, not a regular file
(FIFO, /dev/zero, a folder). Operators refuse what the command line refuses."""

import os

import bpy
import numpy as np
import pytest

from addon.cli import main
from addon.core.errors import BumpKitError
from addon.io import imageio
from addon.ops import jobs

import pngraw
from hostile_support import cli, no_traceback, write_height


def _hostile_images(folder):
    """name -> (path, words the refusal must contain)."""
    folder.mkdir()
    good = write_height(folder / "good.png")
    raw = good.read_bytes()
    cases = {}
    (folder / "trunc.png").write_bytes(raw[: len(raw) // 2])
    cases["truncated"] = (folder / "trunc.png", "truncated or corrupt")
    (folder / "empty.png").write_bytes(b"")
    cases["empty"] = (folder / "empty.png", "empty")
    pngraw.huge_header_png(folder / "huge.png")
    cases["huge header"] = (folder / "huge.png", "header claims")
    (folder / "pic.bmp").write_bytes(b"BM" + b"\0" * 64)
    cases["unsupported"] = (folder / "pic.bmp", "unsupported format")
    (folder / "junk.png").write_bytes(b"this is not an image at all" * 4)
    cases["not an image"] = (folder / "junk.png", "cannot open")
    nan = np.full((8, 8), 0.5, np.float32)
    nan[3, 4] = np.nan
    nan[1, 1] = np.inf
    imageio.write_image(folder / "nan.exr", nan, bits=32)
    cases["non-finite"] = (folder / "nan.exr", "not finite")
    os.mkfifo(folder / "fifo.png")
    cases["fifo"] = (folder / "fifo.png", "not a regular file")
    os.symlink("/dev/zero", folder / "zero.png")
    cases["/dev/zero"] = (folder / "zero.png", "not a regular file")
    (folder / "dir.png").mkdir()
    cases["folder"] = (folder / "dir.png", "is a folder")
    cases["missing"] = (folder / "missing.png", "no such file")
    return good, cases


@pytest.mark.parametrize("command", ["bake-normal", "bake-distance"])
def test_hostile_inputs_are_refused_and_the_batch_goes_on(tmp_path, command):
    good, cases = _hostile_images(tmp_path / "in")
    paths = [p for p, _ in cases.values()]
    proc = cli(command, *paths, good, "--out-dir", tmp_path / "out", timeout=60)
    err = no_traceback(proc)
    out = proc.stdout.decode()
    assert proc.returncode == 1, err
    assert f"1 of {len(paths) + 1} baked, {len(paths)} failed" in out
    for name, (path, words) in cases.items():
        line = [ln for ln in out.splitlines() if ln.startswith("  failed: ") and str(path) in ln]
        assert line and words in line[0], (name, out)
    assert sorted(os.listdir(tmp_path / "out"))[0].startswith("good_")


def test_inputs_are_refused_fast(tmp_path):
    """Refusals cost no reading: a huge header and a FIFO in well under the time of a read."""
    _good, cases = _hostile_images(tmp_path / "in")
    import time

    for name in ("huge header", "fifo", "/dev/zero", "empty"):
        t0 = time.perf_counter()
        with pytest.raises(BumpKitError, match=cases[name][1]):
            imageio.read_height(cases[name][0])
        assert time.perf_counter() - t0 < 2.0, name


@pytest.mark.parametrize("kind", ["missing", "empty", "fifo", "folder", "not a blend", "truncated"])
def test_tangents_refuses_hostile_blend_files(tmp_path, kind):
    path = tmp_path / "in.blend"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "folder":
        path.mkdir()
    elif kind == "not a blend":
        write_height(tmp_path / "x.png")
        path.write_bytes((tmp_path / "x.png").read_bytes())
    elif kind == "truncated":
        bpy.ops.mesh.primitive_cube_add()
        bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True, compress=False)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 3])
    proc = cli("tangents", path, "--object", "Cube", "-o", tmp_path / "out.blend", timeout=60)
    err = no_traceback(proc)
    assert proc.returncode == 1 and "bumpkit tangents: error:" in err, err
    assert not (tmp_path / "out.blend").exists()


def _float_height(name, values):
    h, w = values.shape
    image = bpy.data.images.new(name, w, h, float_buffer=True)
    rgba = np.ones((h, w, 4), np.float32)
    rgba[:, :, :3] = values[:, :, None]
    image.pixels.foreach_set(rgba.ravel())
    return image


@pytest.mark.parametrize("value", [float("inf"), float("nan"), -float("inf")])
def test_bake_operator_never_bakes_a_non_finite_strength(value, tmp_path):
    """Blender's float property clamps inf to the largest float (and the
    operator then bakes finite normals, as the command line does for that
    number); NaN is refused."""
    _float_height("H", np.linspace(0, 1, 64, dtype=np.float32).reshape(8, 8))
    result = bpy.ops.bumpkit.bake_normal_map(height_image="H", strength=value)
    if result == {"FINISHED"}:
        pixels = np.array(bpy.data.images["H_normal"].pixels[:])
        assert np.isfinite(pixels).all()
        src = write_height(tmp_path / "h.png")
        assert main(["bake-normal", str(src), "-o", str(tmp_path / "n.png"), "-q",
                     f"--strength={np.copysign(3.4028234663852886e38, value)!r}"]) == 0
    else:
        assert result == {"CANCELLED"} and "H_normal" not in bpy.data.images


@pytest.mark.parametrize("props", [
    dict(use_physical=True, height_scale=0.05, texel_size=0.0),
    dict(use_physical=True, height_scale=1e308, texel_size=1e-300),
])
def test_bake_operator_refuses_what_the_command_line_refuses(props, tmp_path):
    _float_height("H", np.linspace(0, 1, 64, dtype=np.float32).reshape(8, 8))
    out = tmp_path / "n.png"
    result = bpy.ops.bumpkit.bake_normal_map(height_image="H", filepath=str(out), **props)
    assert result == {"CANCELLED"} and "H_normal" not in bpy.data.images and not out.exists()
    # The command line says no to the same numbers.
    src = write_height(tmp_path / "h.png")
    argv = ["bake-normal", str(src), "-o", str(out), "-q"]
    if props.get("use_physical"):
        argv += [f"--height-scale={props['height_scale']!r}", f"--texel-size={props['texel_size']!r}"]
    assert main(argv) in (1, 2) and not out.exists()


def test_bake_job_refuses_infinite_strength():
    _float_height("H", np.linspace(0, 1, 64, dtype=np.float32).reshape(8, 8))
    with pytest.raises(BumpKitError, match="finite"):
        jobs.run_sync("bake_normal_map", bpy.context, image="H", method="central", strength=float("inf"))
    assert "H_normal" not in bpy.data.images


def test_operators_refuse_non_finite_heights(tmp_path):
    values = np.linspace(0, 1, 64, dtype=np.float32).reshape(8, 8)
    values[2, 3] = np.nan
    _float_height("N", values)
    assert bpy.ops.bumpkit.bake_normal_map(height_image="N") == {"CANCELLED"}
    # The distance operator reports refusals as errors (scripts see a RuntimeError).
    with pytest.raises(RuntimeError, match="not finite"):
        bpy.ops.bumpkit.bake_distance_map(image="N", slices=4)
    with pytest.raises(RuntimeError, match="not finite"):
        bpy.ops.bumpkit.bake_distance_map(image="N", kind="CONE")
    assert [im.name for im in bpy.data.images] == ["N"]
