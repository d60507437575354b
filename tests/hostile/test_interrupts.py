# SPDX-License-Identifier: GPL-3.0-or-later
"""SIGINT / SIGTERM: real subprocesses and real signals. The run stops after
the current input, prints what was done, leaves no temporaries and no half
outputs, and exits 130 / 143 (never 0)."""

import os
import re
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from addon.cli import main
from addon.core.errors import Interrupted
from addon.io import imageio

from hostile_support import ROOT, noise, temporaries, write_height


def _inputs(folder, n, shape):
    folder.mkdir()
    return [write_height(folder / f"h{i:02d}.png", shape=shape, seed=i) for i in range(n)]


def _run_and_signal(argv, signum, after_line, timeout=120):
    """Start ``argv``, send ``signum`` once stderr shows ``after_line``; returns (rc, stdout, stderr)."""
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = []
    deadline = time.monotonic() + timeout
    for line in proc.stderr:
        seen.append(line)
        if re.search(after_line, line):
            proc.send_signal(signum)
            break
        assert time.monotonic() < deadline
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, "".join(seen) + err


@pytest.mark.parametrize("signum,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_bake_normal_batch_stops_cleanly(tmp_path, signum, code):
    srcs = _inputs(tmp_path / "in", 16, (320, 320))
    out_dir = tmp_path / "out"
    argv = [sys.executable, "-m", "addon", "bake-normal", *map(str, srcs), "--out-dir", str(out_dir), "--bits", "16"]
    rc, out, err = _run_and_signal(argv, signum, r"\[2/16\] ok")
    assert rc == code, (out, err)
    assert "Traceback" not in err
    m = re.search(r"interrupted: (\d+) of 16 done", out)
    assert m and f"bumpkit bake-normal: interrupted: {m.group(1)} of 16 done" in err
    done = int(m.group(1))
    assert 2 <= done < 16
    made = sorted(os.listdir(out_dir))
    assert len(made) == done and temporaries(out_dir) == []
    for name in made:  # every output there is whole
        assert imageio.read_image(out_dir / name).pixels.shape == (320, 320, 3)


def test_bake_distance_batch_stops_cleanly(tmp_path):
    srcs = _inputs(tmp_path / "in", 8, (96, 96))
    out_dir = tmp_path / "out"
    argv = [sys.executable, "-m", "addon", "bake-distance", *map(str, srcs), "--out-dir", str(out_dir),
            "--slices", "32"]
    rc, out, err = _run_and_signal(argv, signal.SIGTERM, r"\[1/8\] ok")
    assert rc == 143 and "Traceback" not in err, err
    done = int(re.search(r"interrupted: (\d+) of 8 done", out).group(1))
    images = sorted(n for n in os.listdir(out_dir) if n.endswith(".png"))
    sidecars = sorted(n for n in os.listdir(out_dir) if n.endswith(".json"))
    assert len(images) == len(sidecars) == done and temporaries(out_dir) == []


_SLOW_TANGENTS = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {root!r})
    from addon.blender import mesh
    from addon.cli import tangents
    where = sys.argv[1]
    def slow(*args, **kw):
        print("SLOW", flush=True, file=sys.stderr)
        time.sleep(30)
    if where == "compute":
        mesh.store_tangents = slow
    else:
        real = tangents.verify_blend
        def verify(*args):
            real(*args)
            slow()
        tangents.verify_blend = verify
    from addon.cli import main
    sys.exit(main(sys.argv[2:]))
""")


def _cube_blend(path):
    import bpy

    bpy.ops.mesh.primitive_cube_add()
    bpy.context.object.name = "Cube"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path


@pytest.mark.parametrize("where", ["compute", "save"])
def test_tangents_stops_cleanly(tmp_path, where):
    """Interrupted while computing, and after the save but before the rename:
    the original stays, no temporary is left, exit 143."""
    src = _cube_blend(tmp_path / "scene.blend")
    before = src.read_bytes()
    driver = tmp_path / "driver.py"
    driver.write_text(_SLOW_TANGENTS.format(root=ROOT))
    argv = [sys.executable, str(driver), where, "tangents", str(src), "--object", "Cube", "--in-place"]
    rc, out, err = _run_and_signal(argv, signal.SIGTERM, "SLOW")
    assert rc == 143, (out, err)
    assert "Traceback" not in err and "bumpkit tangents: interrupted: 0 of 1 done" in err
    assert src.read_bytes() == before and temporaries(tmp_path) == []


def test_interrupt_in_process_prints_summary_and_never_exits_0(tmp_path, monkeypatch, capsys):
    from addon.io import bake as bake_module

    srcs = [write_height(tmp_path / f"h{i}.png", seed=i) for i in range(3)]
    real = bake_module.bake_normal_file
    calls = []

    def bake(*args, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise Interrupted(signal.SIGTERM)
        return real(*args, **kw)

    monkeypatch.setattr(bake_module, "bake_normal_file", bake)
    code = main(["bake-normal", *map(str, srcs), "--out-dir", str(tmp_path / "o"), "-q"])
    captured = capsys.readouterr()
    assert code == 143
    assert "bake-normal: interrupted: 1 of 3 done, 0 failed" in captured.out
    assert "bumpkit bake-normal: interrupted: 1 of 3 done" in captured.err
    assert os.listdir(tmp_path / "o") == ["h0_normal.png"]
