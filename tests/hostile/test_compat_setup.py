# SPDX-License-Identifier: GPL-3.0-or-later
"""tools/compat.py when a venv cannot be made: the failure names the command, shows the
tail of its own output, says when the disk is nearly full, and leaves no half-made venv.

A CI run once failed here with only "returned non-zero exit status 1" to show for a full
disk; these tests make each of those parts fail on purpose.
"""

import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))
import compat  # noqa: E402

FAIL = [sys.executable, "-c", "import sys; print('first'); print('no space left on device', file=sys.stderr); sys.exit(3)"]


def test_a_failed_step_shows_its_own_output(monkeypatch):
    monkeypatch.setattr(compat, "NEEDED_BYTES", 0)
    with pytest.raises(compat.SetupError) as info:
        compat._step(FAIL)
    text = str(info.value)
    assert "exited 3" in text and "no space left on device" in text and "first" in text
    assert "GiB free" not in text  # plenty of room by this threshold: no disk remark


def test_a_nearly_full_disk_is_named(monkeypatch):
    monkeypatch.setattr(compat, "free_bytes", lambda path: 512 * 1024 ** 2)
    with pytest.raises(compat.SetupError) as info:
        compat._step(FAIL)
    assert "only 0.5 GiB free" in str(info.value)


def test_a_step_that_passes_raises_nothing():
    compat._step([sys.executable, "-c", "pass"])


def test_free_bytes_of_a_path_not_made_yet(tmp_path):
    assert compat.free_bytes(str(tmp_path / "not" / "yet")) == compat.free_bytes(str(tmp_path)) > 0


def test_a_failed_setup_removes_the_half_made_venv(monkeypatch, tmp_path):
    monkeypatch.setattr(compat, "COMPAT", str(tmp_path))
    monkeypatch.setattr(compat, "venv_python", lambda v: str(tmp_path / v / "bin" / "python"))
    calls = []

    def step(cmd):
        calls.append(cmd)
        if len(calls) == 1:
            os.makedirs(tmp_path / "4.2" / "bin")  # what `python -m venv` leaves behind
            return
        raise compat.SetupError("pip exited 1: no space left on device")

    monkeypatch.setattr(compat, "_step", step)
    with pytest.raises(compat.SetupError):
        compat.setup("4.2", log=lambda *a: None)
    assert not (tmp_path / "4.2").exists()
    assert len(calls) == 2


def test_main_reports_the_reason_and_fails(monkeypatch, capsys):
    def setup(version, log=print):
        raise compat.SetupError("pip install bpy==4.2.23 exited 1: (only 0.2 GiB free ...)")

    monkeypatch.setattr(compat, "setup", setup)
    assert compat.main(["--versions", "4.2"]) == 1
    out = capsys.readouterr().out
    assert "Blender 4.2: FAILED" in out and "only 0.2 GiB free" in out
