# SPDX-License-Identifier: GPL-3.0-or-later
"""OSError is a reported failure, never a traceback: unwritable targets,
folders that cannot be made, names too long, a folder in the way,
undecodable names; a closed stdout / stderr does not fail a good run."""

import os
import subprocess
import sys

import bpy
import pytest

from addon.cli import main

from hostile_support import ROOT, cli, no_traceback, temporaries, tiny_filesystem, write_height


@pytest.fixture
def two(tmp_path):
    return write_height(tmp_path / "a.png", seed=1), write_height(tmp_path / "b.png", seed=2)


@pytest.mark.parametrize("command", ["bake-normal", "bake-distance"])
def test_unwritable_target(tmp_path, two, command, capsys):
    with tiny_filesystem(64, read_only=True) as (folder, reason):
        if folder is None:
            folder = tmp_path / "ro"
            folder.mkdir(mode=0o500)
            if os.access(folder, os.W_OK):
                pytest.skip(reason)
        code = main([command, *map(str, two), "--out-dir", str(folder), "-q"])
        out = capsys.readouterr().out
        assert code == 1 and "0 of 2 baked, 2 failed" in out and "not writable" in out, out
        assert os.listdir(folder) == []


def test_output_folder_that_cannot_be_created(tmp_path, two, capsys):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    code = main(["bake-normal", *map(str, two), "--out-dir", str(blocker / "sub"), "-q"])
    captured = capsys.readouterr()
    assert code == 1 and "0 of 2 baked, 2 failed" in captured.out
    assert "cannot create the output folder" in captured.err and str(blocker / "sub") in captured.err


def test_name_too_long_fails_that_input_only(tmp_path, capsys):
    long_src = write_height(tmp_path / ("x" * 245 + ".png"))
    good = write_height(tmp_path / "good.png")
    code = main(["bake-normal", str(long_src), str(good), "--out-dir", str(tmp_path / "o"), "-q"])
    out = capsys.readouterr().out
    assert code == 1 and "1 of 2 baked, 1 failed" in out and "file name too long" in out
    assert os.listdir(tmp_path / "o") == ["good_normal.png"]


@pytest.mark.parametrize("overwrite", [False, True])
def test_output_path_that_is_a_folder(tmp_path, two, overwrite, capsys):
    target = tmp_path / "n.png"
    target.mkdir()
    argv = ["bake-normal", str(two[0]), "-o", str(target), "-q"] + (["--overwrite"] if overwrite else [])
    assert main(argv) == 1
    assert "is a folder" in capsys.readouterr().out and target.is_dir()
    argv = ["bake-distance", str(two[0]), "-o", str(target), "-q"] + (["--overwrite"] if overwrite else [])
    assert main(argv) == 1 and target.is_dir()


def test_undecodable_names_are_reported_not_raised(tmp_path):
    good = write_height(tmp_path / "good.png")
    bad = os.fsencode(str(tmp_path)) + b"/h\xff\xfe.png"
    with open(bad, "wb") as fh:
        fh.write(good.read_bytes())
    out_dir = os.fsencode(str(tmp_path)) + b"/out\xfe"
    proc = cli("bake-normal", bad, good, "--out-dir", out_dir)
    err = no_traceback(proc)
    out = proc.stdout.decode()
    assert proc.returncode == 1, err
    assert "0 of 2 baked, 2 failed" in out or "1 of 2 baked, 1 failed" in out
    assert "\\xff\\xfe" in out and "not valid UTF-8" in out
    proc = cli("tangents", bad[:-4] + b".blend", "--object", "Cube", "-o", tmp_path / "o.blend")
    assert proc.returncode == 1 and "not valid UTF-8" in no_traceback(proc)


def test_closed_pipe_does_not_fail_a_good_run(tmp_path):
    srcs = [write_height(tmp_path / f"h{i}.png", seed=i) for i in range(6)]
    argv = [sys.executable, "-m", "addon", "bake-normal", *map(str, srcs), "--out-dir", str(tmp_path / "o")]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # like `| head -0`: the reader is gone before the summary
    proc.stderr.close()
    assert proc.wait(timeout=120) == 0
    assert len(os.listdir(tmp_path / "o")) == 6 and temporaries(tmp_path / "o") == []


def test_closed_stdout_and_stderr(tmp_path):
    src = write_height(tmp_path / "h.png")
    cmd = (f"exec >&- 2>&-; {sys.executable} -m addon bake-normal {src} -o {tmp_path / 'n.png'}; "
           f"echo $? > {tmp_path / 'rc'}")
    subprocess.run(["bash", "-c", cmd], cwd=ROOT, timeout=120)
    assert (tmp_path / "rc").read_text().strip() == "0" and (tmp_path / "n.png").exists()
    # A failure stays a failure with closed streams too.
    cmd = cmd.replace(str(src), str(tmp_path / "missing.png"))
    subprocess.run(["bash", "-c", cmd], cwd=ROOT, timeout=120)
    assert (tmp_path / "rc").read_text().strip() == "1"


def test_tangents_unwritable_and_folder_targets(tmp_path):
    src = tmp_path / "s.blend"
    bpy.ops.mesh.primitive_cube_add()
    bpy.context.object.name = "Cube"
    bpy.ops.wm.save_as_mainfile(filepath=str(src), copy=True)
    (tmp_path / "dir.blend").mkdir()
    for target, words in ((tmp_path / "dir.blend", "is a folder"),
                          (tmp_path / "nowhere" / "o.blend", "does not exist"),
                          (tmp_path / ("y" * 260 + ".blend"), "too long")):
        proc = cli("tangents", src, "--object", "Cube", "-o", target, "--overwrite")
        err = no_traceback(proc)
        assert proc.returncode == 1 and words in err, err
    with tiny_filesystem(64, read_only=True) as (folder, reason):
        if folder is None:
            pytest.skip(reason)
        proc = cli("tangents", src, "--object", "Cube", "-o", os.path.join(folder, "o.blend"))
        assert proc.returncode == 1 and "not writable" in no_traceback(proc)


def test_operators_report_write_failures(tmp_path):
    image = bpy.data.images.new("H", 8, 8, float_buffer=True)
    (tmp_path / "dir.png").mkdir()
    result = bpy.ops.bumpkit.bake_normal_map(height_image=image.name, filepath=str(tmp_path / "dir.png"),
                                             overwrite=True)
    assert result == {"CANCELLED"}
    with pytest.raises(RuntimeError, match="is a folder"):
        bpy.ops.bumpkit.bake_distance_map(image="H", slices=2, filepath=str(tmp_path / "dir.png"), overwrite=True)
    with pytest.raises(RuntimeError, match="does not exist"):
        bpy.ops.bumpkit.bake_distance_map(image="H", slices=2, filepath=str(tmp_path / "no" / "d.png"))


@pytest.mark.parametrize("target", ["fifo", "device"])
def test_output_that_is_not_a_regular_file_is_never_replaced(tmp_path, two, target, capsys):
    if target == "fifo":
        path = tmp_path / "n.png"
        os.mkfifo(path)
    else:
        path = tmp_path / "full.png"
        os.symlink("/dev/full", path)
    assert main(["bake-normal", str(two[0]), "-o", str(path), "--overwrite", "-q"]) == 1
    assert "not a regular file" in capsys.readouterr().out
    assert not os.path.isfile(path) and temporaries(tmp_path) == []


def test_longest_allowed_name_still_works(tmp_path, two, capsys):
    """A 250-byte name fits; its longer temporary falls back to a hashed name."""
    out = tmp_path / ("z" * 246 + ".png")
    assert main(["bake-normal", str(two[0]), "-o", str(out), "-q"]) == 0
    assert out.exists() and temporaries(tmp_path) == []
    capsys.readouterr()
