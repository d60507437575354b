# SPDX-License-Identifier: GPL-3.0-or-later
"""Inputs and runners shared by the hostile-input tests."""

import contextlib
import os
import subprocess
import sys
import tempfile

import numpy as np

from addon.io import imageio

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def noise(shape=(24, 20), seed=0):
    """Scanned-like relief: smoothed noise plus a sharp step, in [0, 1]."""
    rng = np.random.default_rng(seed)
    h = rng.random(shape)
    h = (h + np.roll(h, 1, 0) + np.roll(h, 1, 1) + np.roll(h, (1, 1), (0, 1))) / 4
    h[:, shape[1] // 2:] += 0.3
    return (h / h.max()).astype(np.float32)


def write_height(path, shape=(24, 20), seed=0, bits=16):
    imageio.write_image(path, noise(shape, seed), bits=bits)
    return path


def temporaries(folder):
    """BumpKit temporaries left in ``folder``."""
    return sorted(n for n in os.listdir(folder) if ".bumpkit-tmp-" in n)


def cli(*args, timeout=120, **kw):
    """``python -m addon ARGS`` in a subprocess (bytes arguments pass as they are)."""
    argv = [sys.executable, "-m", "addon", *[a if isinstance(a, bytes) else str(a) for a in args]]
    return subprocess.run(argv, cwd=ROOT, capture_output=True, timeout=timeout, **kw)


def no_traceback(proc):
    text = proc.stderr if isinstance(proc.stderr, str) else proc.stderr.decode("utf-8", "replace")
    assert "Traceback" not in text, text
    return text


def dead_pid():
    """The PID of a process that has exited."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


@contextlib.contextmanager
def tiny_filesystem(size_kib=64, read_only=False):
    """Mount a tmpfs of ``size_kib`` KiB (root only); yields its path or None
    (with the reason) where mounting is not possible here."""
    folder = tempfile.mkdtemp(prefix="bumpkit-fs-")
    options = f"size={size_kib}k" + (",ro" if read_only else "")
    if os.geteuid() != 0:
        os.rmdir(folder)
        yield None, "not root: cannot mount a tmpfs"
        return
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", folder], capture_output=True, text=True)
    if proc.returncode != 0:
        os.rmdir(folder)
        yield None, f"mount failed: {proc.stderr.strip()}"
        return
    try:
        yield folder, ""
    finally:
        subprocess.run(["umount", folder], check=False)
        os.rmdir(folder)
