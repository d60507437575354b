# SPDX-License-Identifier: GPL-3.0-or-later
"""SIGINT / SIGTERM during ``python -m addon compare`` (a real subprocess): the run stops after the
current render, says what was done, removes its partial files, and leaves the folder as it was."""

import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from addon.compare import report
from addon.io import imageio

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ARGS = ["--angles", "90,60,45,30", "--techniques", "flat,bump,parallax,pom,relief", "--resolution", "48",
        "--samples", "4", "--height-scale", "0.08"]


@pytest.fixture(scope="module")
def height(tmp_path_factory):
    rng = np.random.default_rng(5)
    h = np.kron(rng.random((8, 8)), np.ones((6, 6)))
    path = tmp_path_factory.mktemp("h") / "noise.png"
    imageio.write_image(path, h, bits=16, overwrite=True)
    return str(path)


def _command(height, out, *extra):
    return [sys.executable, "-m", "addon", "compare", height, "--out", str(out), *ARGS, *extra]


def _interrupt(cmd, signum, after="rendering cycles 60"):
    """Start ``cmd``, send ``signum`` once stderr announces ``after``; returns (exit code, stderr)."""
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if after in line:
            proc.send_signal(signum)
            break
    else:
        proc.wait(timeout=60)
        raise AssertionError("the run ended before the signal: " + "".join(lines))
    rest_out, rest_err = proc.communicate(timeout=120)
    return proc.returncode, "".join(lines) + rest_err, rest_out


def _final_names(out):
    return sorted(n for n in os.listdir(out) if not n.startswith(report.PARTIAL_PREFIX))


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupt_leaves_nothing_under_final_names(height, tmp_path, signum, code):
    out = tmp_path / "out"
    rc, err, stdout = _interrupt(_command(height, out), signum)
    assert "interrupted after" in err and "comparison scene was removed" in err, err
    assert "Segmentation" not in err
    # Nothing new: no render, sheet or metrics under a final name, no partial file left, and the
    # folder that the run made is gone too.
    assert not out.exists(), os.listdir(out)
    assert "contact sheet:" not in stdout
    assert rc == code, (rc, err[-2000:])


def test_interrupt_with_overwrite_keeps_the_previous_set(height, tmp_path):
    out = tmp_path / "out"
    done = subprocess.run(_command(height, out), cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    before = {n: (out / n).read_bytes() for n in _final_names(out)}
    assert "metrics.json" in before and len(before) == 4 * 7 + 4  # 4 angles x (2 references + 5 techniques) + sheets, metrics
    rc, err, _ = _interrupt(_command(height, out, "--overwrite", "--samples", "2"), signal.SIGINT,
                            after="rendering cycles 45")
    # No mixed set: every file is the previous run's, byte for byte, and no partial file stays.
    assert {n: (out / n).read_bytes() for n in sorted(os.listdir(out))} == before
    assert rc == 130, (rc, err[-2000:])
