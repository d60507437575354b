# SPDX-License-Identifier: GPL-3.0-or-later
"""Writes that cannot fail silently: verify before rename, old file kept,
temporaries named and cleaned, the umask's permissions, a real full disk."""

import errno
import json
import os

import numpy as np
import pytest

from addon.cli import main
from addon.core.errors import OutputWriteError
from addon.io import atomic, distance_maps, imageio

from hostile_support import dead_pid, noise, temporaries, tiny_filesystem, write_height


def _truncating_encode(real):
    """A writer that says it succeeded but leaves half a file (OpenImageIO's PNG writer on a full disk)."""
    def encode(tmp, spec, data):
        ok, msg = real(tmp, spec, data)
        size = os.path.getsize(tmp)
        with open(tmp, "r+b") as fh:
            fh.truncate(size // 2)
        return ok, msg
    return encode


def _failing_encode(tmp, spec, data):
    with open(tmp, "wb") as fh:
        fh.write(b"\x89PNG")
    raise OSError(errno.ENOSPC, "No space left on device", tmp)


@pytest.mark.parametrize("ext,bits", [(".png", 8), (".png", 16), (".tif", 16), (".tif", 32), (".exr", 16), (".exr", 32)])
def test_verify_refuses_a_truncated_temporary(tmp_path, ext, bits):
    """The real verify step on a truncated file of every format: refused, named."""
    data, type_name = imageio.encoded("x" + ext, noise((40, 36)), bits)
    good = tmp_path / ("good" + ext)
    write, verify = imageio.image_writer(good, data, bits=bits)
    write(str(good))
    verify(str(good))  # the intact file passes
    raw = good.read_bytes()
    bad = tmp_path / ("bad" + ext)
    bad.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(OutputWriteError, match="bad|written"):
        imageio._verify(str(bad), str(bad), data, type_name, False)


def test_silent_short_write_is_refused_and_old_file_kept(tmp_path, monkeypatch, capsys):
    src = write_height(tmp_path / "h.png")
    out = tmp_path / "n.png"
    assert main(["bake-normal", str(src), "-o", str(out), "-q"]) == 0
    before = out.read_bytes()
    monkeypatch.setattr(imageio, "_encode", _truncating_encode(imageio._encode))
    code = main(["bake-normal", str(src), "-o", str(out), "--overwrite", "--strength", "5", "-q"])
    captured = capsys.readouterr()
    assert code == 1
    assert "0 of 1 baked, 1 failed" in captured.out and "disk full?" in captured.out
    assert out.read_bytes() == before  # the old file stays until a new one is verified
    assert temporaries(tmp_path) == []


def test_enospc_writer_is_a_reported_failure_and_batch_goes_on(tmp_path, monkeypatch, capsys):
    a = write_height(tmp_path / "a.png", seed=1)
    b = write_height(tmp_path / "b.png", seed=2)
    calls = []
    real = imageio._encode

    def encode(tmp, spec, data):
        calls.append(tmp)
        return _failing_encode(tmp, spec, data) if len(calls) == 1 else real(tmp, spec, data)

    monkeypatch.setattr(imageio, "_encode", encode)
    code = main(["bake-normal", str(a), str(b), "--out-dir", str(tmp_path / "out"), "-q"])
    out = capsys.readouterr().out
    assert code == 1
    assert "1 of 2 baked, 1 failed" in out and "no space left on the device" in out
    assert f"{tmp_path / 'out' / 'a_normal.png'}: no space left" in out  # the output named, not its temporary
    assert not (tmp_path / "out" / "a_normal.png").exists()
    assert imageio.read_image(tmp_path / "out" / "b_normal.png").pixels.shape == (24, 20, 3)
    assert temporaries(tmp_path / "out") == []


def test_distance_atlas_and_sidecar_appear_together(tmp_path, monkeypatch, capsys):
    src = write_height(tmp_path / "h.png")
    out = tmp_path / "d.png"
    monkeypatch.setattr(imageio, "_encode", _truncating_encode(imageio._encode))
    assert main(["bake-distance", str(src), "-o", str(out), "--slices", "4", "-q"]) == 1
    assert not out.exists() and not (tmp_path / "d.json").exists()
    assert temporaries(tmp_path) == []
    capsys.readouterr()


def test_text_verify_failure_leaves_nothing(tmp_path):
    target = tmp_path / "m.json"
    target.write_text("old\n")

    def wrong(tmp):
        raise OutputWriteError(f"{target}: does not read back")

    with pytest.raises(OutputWriteError):
        with atomic.outputs([target], overwrite=True, verify=[wrong]) as (tmp,):
            with open(tmp, "w") as fh:
                fh.write("new\n")
    assert target.read_text() == "old\n" and temporaries(tmp_path) == []
    atomic.write_text(target, "new\n", overwrite=True)
    assert target.read_text() == "new\n"


@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_outputs_get_the_umask_permissions(tmp_path, umask, mode):
    src = write_height(tmp_path / "h.png")
    old = os.umask(umask)
    try:
        assert main(["bake-normal", str(src), "-o", str(tmp_path / "n.png"), "-q"]) == 0
        assert main(["bake-distance", str(src), "-o", str(tmp_path / "d.exr"), "--slices", "2", "-q"]) == 0
    finally:
        os.umask(old)
    for name in ("n.png", "d.exr", "d.json"):
        assert os.stat(tmp_path / name).st_mode & 0o777 == mode, name


def test_stale_temporaries_of_dead_runs_are_removed(tmp_path):
    src = write_height(tmp_path / "h.png")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    dead = out_dir / f".h_normal.png.bumpkit-tmp-{dead_pid()}.png"
    alive = out_dir / f".h_normal.png.bumpkit-tmp-{os.getppid()}.png"
    blend = out_dir / f".s.blend.bumpkit-tmp-{dead_pid()}.blend@"
    other = out_dir / ".notes.txt"
    for path in (dead, alive, blend, other):
        path.write_bytes(b"partial")
    assert main(["bake-normal", str(src), "--out-dir", str(out_dir), "-q"]) == 0
    assert not dead.exists() and not blend.exists()
    assert alive.exists() and other.exists()  # a running process's temporary and foreign files stay


def test_output_replacing_appeared_file_is_refused(tmp_path, monkeypatch):
    """Without --overwrite a file that appears during the write is never replaced."""
    out = tmp_path / "n.png"
    real = imageio._encode

    def encode(tmp, spec, data):
        out.write_bytes(b"someone else's")
        return real(tmp, spec, data)

    monkeypatch.setattr(imageio, "_encode", encode)
    with pytest.raises(Exception, match="appeared while writing"):
        imageio.write_image(out, noise(), bits=8)
    assert out.read_bytes() == b"someone else's" and temporaries(tmp_path) == []


def test_real_full_disk(tmp_path, capsys):
    """A real 64 KiB file system: refused with exit 1, nothing partial, the old file kept."""
    src = write_height(tmp_path / "h.png", shape=(160, 160), seed=3)
    with tiny_filesystem(64) as (folder, reason):
        if folder is None:
            pytest.skip(reason)
        small = os.path.join(folder, "n.png")
        tiny = write_height(tmp_path / "tiny.png", shape=(4, 4))
        assert main(["bake-normal", str(tiny), "-o", small, "-q"]) == 0
        before = open(small, "rb").read()
        # 160 x 160 x 3 x 16 bit noise does not fit in what is left.
        code = main(["bake-normal", str(src), "-o", small, "--overwrite", "--bits", "16", "-q"])
        out = capsys.readouterr().out
        assert code == 1 and ("no space left" in out or "disk full" in out), out
        assert open(small, "rb").read() == before
        code = main(["bake-distance", str(src), "-o", os.path.join(folder, "d.png"), "--slices", "8", "-q"])
        out = capsys.readouterr().out
        assert code == 1 and ("no space left" in out or "disk full" in out), out
        assert sorted(os.listdir(folder)) == ["n.png"]


@pytest.mark.parametrize("ext,bits", [(".png", 8), (".png", 16), (".tif", 8), (".exr", 32)])
def test_associated_alpha_writes_pass_their_check_and_truncation_still_fails(tmp_path, ext, bits):
    """Colour with associated alpha does not round-trip exactly; the check is the decode."""
    rgba = np.random.default_rng(0).random((30, 20, 4)).astype(np.float32)
    path = tmp_path / ("c" + ext)
    imageio.write_image(path, rgba, bits=bits)
    data, type_name = imageio.encoded(str(path), rgba, bits)
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(OutputWriteError):
        imageio._verify(str(path), str(path), data, type_name, False)
