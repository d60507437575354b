# SPDX-License-Identifier: GPL-3.0-or-later
""".blend files run no code; ``--in-place`` keeps the original's compression
and mode and follows a symbolic link; a saved .blend is verified before it
replaces anything."""

import os

import bpy
import pytest

from addon.cli import main
from addon.cli import tangents as tangents_cli

from hostile_support import temporaries

BAIT = """
import os
open({marker!r}, "w").write("ran")
"""


def _scene(path, marker=None, compress=False):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_plane_add()
    bpy.context.object.name = "Plane"
    if marker is not None:
        text = bpy.data.texts.new("bait.py")
        text.write(BAIT.format(marker=str(marker)))
        text.use_module = True  # runs when the file is loaded with scripts allowed
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True, compress=compress)
    return path


def test_bait_runs_when_scripts_are_allowed(tmp_path):
    """The bait works: with scripts allowed, opening the file runs it."""
    marker = tmp_path / "ran"
    src = _scene(tmp_path / "bait.blend", marker)
    bpy.context.preferences.filepaths.use_scripts_auto_execute = True
    bpy.ops.wm.open_mainfile(filepath=str(src), use_scripts=True)
    assert marker.exists()


@pytest.mark.parametrize("mode", ["-o", "--in-place"])
def test_tangents_runs_no_code_whatever_the_preferences(tmp_path, mode, capsys):
    marker = tmp_path / "ran"
    src = _scene(tmp_path / "bait.blend", marker)
    bpy.context.preferences.filepaths.use_scripts_auto_execute = True
    target = ["-o", str(tmp_path / "out.blend")] if mode == "-o" else ["--in-place"]
    assert main(["tangents", str(src), "--object", "Plane", *target]) == 0
    assert not marker.exists()
    capsys.readouterr()


def _attributes(path):
    bpy.ops.wm.open_mainfile(filepath=str(path), use_scripts=False)
    return set(bpy.data.objects["Plane"].data.attributes.keys())


@pytest.mark.parametrize("compress", [False, True])
def test_in_place_keeps_compression_and_mode(tmp_path, compress, capsys):
    src = _scene(tmp_path / "s.blend", compress=compress)
    os.chmod(src, 0o640)
    magic = src.read_bytes()[:4]
    assert main(["tangents", str(src), "--object", "Plane", "--in-place"]) == 0
    assert src.read_bytes()[:4] == magic and (magic == b"\x28\xb5\x2f\xfd") == compress
    assert os.stat(src).st_mode & 0o777 == 0o640
    assert "bumpkit_tangent" in _attributes(src) and temporaries(tmp_path) == []
    capsys.readouterr()


def test_in_place_follows_a_symlink(tmp_path, capsys):
    real = _scene(tmp_path / "real.blend")
    link = tmp_path / "link.blend"
    os.symlink(real, link)
    assert main(["tangents", str(link), "--object", "Plane", "--in-place"]) == 0
    assert os.path.islink(link) and os.readlink(link) == str(real)
    assert "bumpkit_tangent" in _attributes(real)
    capsys.readouterr()


def test_output_gets_umask_mode_and_overwrite_keeps_old_until_verified(tmp_path, monkeypatch, capsys):
    src = _scene(tmp_path / "s.blend")
    out = tmp_path / "o.blend"
    old = os.umask(0o027)
    try:
        assert main(["tangents", str(src), "--object", "Plane", "-o", str(out)]) == 0
    finally:
        os.umask(old)
    assert os.stat(out).st_mode & 0o777 == 0o640
    before = out.read_bytes()

    def truncate_then_verify(path, shown, name):
        with open(path, "r+b") as fh:
            fh.truncate(os.path.getsize(path) // 2)
        return real_verify(path, shown, name)

    real_verify = tangents_cli.verify_blend
    monkeypatch.setattr(tangents_cli, "verify_blend", truncate_then_verify)
    assert main(["tangents", str(src), "--object", "Plane", "-o", str(out), "--overwrite", "--method", "CHEAT"]) == 1
    err = capsys.readouterr().err
    assert "no end block" in err or "does not read back" in err, err
    assert out.read_bytes() == before and temporaries(tmp_path) == []
