# SPDX-License-Identifier: GPL-3.0-or-later
"""Batch baking on a real Dask cluster: the same bytes as a local run, workers checked,
a killed worker loses nothing, an input error is reported once, an interrupted batch
resumes without redoing what is complete."""

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from addon import cli
from addon.cli import farm
from addon.io import imageio
from farm_cluster import ROOT, Cluster, project_env

RUN_TIMEOUT = 240


def make_inputs(folder, n, size=96, seed=0):
    """Height maps unlike the samples: noise, a sharp step, a thin wall, a smooth dome."""
    os.makedirs(folder, exist_ok=True)
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:size, 0:size] / size
    names = []
    for i in range(n):
        kind = i % 4
        if kind == 0:
            h = rng.random((size, size))
        elif kind == 1:
            h = np.where(x > 0.3 + 0.4 * rng.random(), 0.9, 0.1) + 0.02 * rng.random((size, size))
        elif kind == 2:
            h = np.zeros((size, size))
            h[:, size // 2 + i % 7] = 1.0
        else:
            h = np.clip(1.0 - 4.0 * ((x - 0.5) ** 2 + (y - 0.5) ** 2), 0.0, 1.0) * rng.random()
        name = f"h{i:03d}.png"
        imageio.write_image(os.path.join(folder, name), np.clip(h, 0, 1).astype(np.float32), bits=16)
        names.append(name)
    return names


def bumpkit(args, cwd, timeout=RUN_TIMEOUT):
    return subprocess.run([sys.executable, "-m", "addon"] + args, cwd=cwd, capture_output=True, text=True,
                          env=project_env(), timeout=timeout)


def same_files(a, b):
    names = sorted(os.listdir(a))
    assert names == sorted(os.listdir(b))
    for name in names:
        with open(os.path.join(a, name), "rb") as fa, open(os.path.join(b, name), "rb") as fb:
            assert fa.read() == fb.read(), name
    return names


@pytest.fixture(scope="module")
def cluster():
    with Cluster(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    """12 inputs plus one undecodable file, and their local bake (the reference)."""
    work = tmp_path_factory.mktemp("batch")
    names = make_inputs(str(work), 12)
    with open(work / "bad.png", "wb") as fh:
        fh.write(b"\x89PNG\r\n\x1a\n" + b"not an image" * 10)
    inputs = names + ["bad.png"]
    local = bumpkit(["bake-normal", *inputs, "--out-dir", "local", "--bits", "16", "--strength", "3"], work)
    assert local.returncode == 1, local.stderr
    return work, inputs, local


def test_every_baking_command_has_the_farm_options():
    parser = cli.build_parser()
    sub = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)][0]
    bakes = [name for name in sub.choices if name.startswith("bake-")]
    assert {"bake-normal", "bake-distance"} <= set(bakes)
    for name in bakes:
        opts = {o for a in sub.choices[name]._actions for o in a.option_strings}
        assert {"--scheduler", "--workers", "--resume"} <= opts, name


def test_cluster_bake_equals_local_bake_byte_for_byte(cluster, batch):
    work, inputs, local = batch
    run = bumpkit(["bake-normal", *inputs, "--out-dir", "farm", "--bits", "16", "--strength", "3",
                   "--scheduler", cluster.address], work)
    assert run.returncode == 1, run.stderr
    assert run.stdout == local.stdout  # the same summary, failure messages and paths
    assert same_files(work / "local", work / "farm") == [f"h{i:03d}_normal.png" for i in range(12)]
    # the input error is reported once: one progress line, one summary line, no retry
    assert run.stderr.count("FAILED: bad.png") == 1
    assert run.stdout.count("failed: bad.png") == 1 and "12 of 13 baked, 1 failed" in run.stdout
    assert "inputs/s" in run.stderr and "[13/13]" in run.stderr
    assert not any(name.startswith(".bumpkit-") for name in os.listdir(work / "farm"))


def test_distance_bake_on_cluster_equals_local(cluster, batch, tmp_path):
    work, inputs, _ = batch
    args = ["bake-distance", *inputs[:3], "--slices", "4", "--size", "32"]
    local = bumpkit(args + ["--out-dir", str(tmp_path / "local")], work)
    run = bumpkit(args + ["--out-dir", str(tmp_path / "farm"), "--scheduler", cluster.file], work)
    assert local.returncode == run.returncode == 0, run.stderr
    assert run.stdout == local.stdout
    names = same_files(tmp_path / "local", tmp_path / "farm")
    assert len(names) == 6 and sum(n.endswith(".json") for n in names) == 3


def test_workers_have_the_project_and_openimageio_but_no_blender(cluster, batch):
    work, inputs, _ = batch
    pairs = [(str(work / inputs[0]), str(work / "farm" / "x.png"))]
    reports = farm.probe_workers(cluster.client, pairs)
    assert len(reports) == 2
    for rep in reports.values():
        assert rep["version"] == tuple(__import__("addon").VERSION)
        assert rep["oiio"] and not rep["missing"] and not rep["readonly"]
        assert rep["bpy_loaded"] is False  # after baking on them: the bake never loads Blender
    assert farm.worker_problems(reports) == []


def test_worker_check_says_what_a_worker_lacks(tmp_path):
    make_inputs(str(tmp_path), 2)
    other = tmp_path / "other"
    shutil.copytree(os.path.join(ROOT, "addon"), other / "addon",
                    ignore=shutil.ignore_patterns("__pycache__"))
    init = other / "addon" / "__init__.py"
    init.write_text(re.sub(r"^VERSION = \(.*\)$", "VERSION = (9, 9, 9, 0)", init.read_text(), flags=re.M))
    # a worker that cannot find OpenImageIO: its bundled folder taken off sys.path first
    no_oiio = ("import sys; sys.path[:] = [p for p in sys.path if 'python/lib' not in p "
               "or 'site-packages/bpy' not in p]; from dask.__main__ import main; sys.argv[0] = 'dask'; main()")
    with Cluster(workers=1) as c:
        c.add_worker(env=project_env(pythonpath=None))
        c.add_worker(env=project_env(pythonpath=str(other)))
        c.add_worker(python_argv=[sys.executable, "-c", no_oiio])
        c.wait_for(4)
        run = bumpkit(["bake-normal", "h000.png", "h001.png", "--out-dir", "out",
                       "--scheduler", c.address], tmp_path)
        reports = farm.probe_workers(c.client, [(str(tmp_path / "h000.png"), "/nonexistent/dir/x.png")])
    assert run.returncode == 2, run.stderr
    assert "nothing was submitted" in run.stderr
    assert run.stderr.count("cannot import BumpKit (ModuleNotFoundError: No module named 'addon')") == 1
    assert run.stderr.count("runs BumpKit 9.9.9.0, this command") == 1
    assert run.stderr.count("has no OpenImageIO module") == 1
    assert os.listdir(tmp_path / "out") == []
    lacks = farm.worker_problems(reports)
    assert sum("does not see /nonexistent/dir" in line for line in lacks) == 4


def _wait_for_outputs(folder, n, proc, timeout=120):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if os.path.isdir(folder) and sum(not f.startswith(".") for f in os.listdir(folder)) >= n:
            return
        if proc.poll() is not None:
            raise AssertionError("the batch ended early: " + proc.stderr.read())
        time.sleep(0.05)
    raise AssertionError(f"fewer than {n} outputs in {folder} after {timeout} s")


def _start(args, cwd):
    return subprocess.Popen([sys.executable, "-m", "addon"] + args, cwd=cwd, env=project_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_a_worker_killed_mid_batch_loses_nothing(tmp_path):
    names = make_inputs(str(tmp_path), 24, size=384, seed=3)
    args = ["bake-normal", *names, "--bits", "16", "--method", "sobel"]
    ref = bumpkit(args + ["--out-dir", "ref"], tmp_path)
    assert ref.returncode == 0, ref.stderr
    with Cluster(workers=2) as c:
        pids = c.pids()
        proc = _start(args + ["--out-dir", "farm", "--scheduler", c.address], tmp_path)
        try:
            _wait_for_outputs(str(tmp_path / "farm"), 3, proc)
            deadline = time.monotonic() + 30
            busy = []
            while not busy and time.monotonic() < deadline:
                busy = [a for a, n in c.executing().items() if n]
            assert busy, "no worker was baking"
            os.kill(pids[busy[0]], signal.SIGKILL)  # mid-task: its bake is running now
            out, err = proc.communicate(timeout=RUN_TIMEOUT)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        assert len(c.client.nthreads()) == 1  # the scheduler saw it die
    assert proc.returncode == 0, err
    assert "24 of 24 baked, 0 failed" in out
    # nothing lost, nothing partial: every output there, byte for byte the local bake
    # Nothing partial stays behind either: the killed attempt's temporary is removed at the end.
    finals = os.listdir(tmp_path / "farm")
    assert sorted(finals) == sorted(os.listdir(tmp_path / "ref"))
    for f in finals:
        assert (tmp_path / "farm" / f).read_bytes() == (tmp_path / "ref" / f).read_bytes(), f


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupted_batch_resumes_without_redoing_complete_outputs(cluster, tmp_path, signum, code):
    names = make_inputs(str(tmp_path), 30, size=320, seed=5)
    args = ["bake-normal", *names, "--bits", "16", "--out-dir", "out"]
    ref = bumpkit(["bake-normal", *names, "--bits", "16", "--out-dir", "ref"], tmp_path)
    proc = _start(args + ["--scheduler", cluster.address], tmp_path)
    try:
        _wait_for_outputs(str(tmp_path / "out"), 4, proc)
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == code, err
    assert "interrupted after" in err and "--resume" in err and "of 30 baked" in out
    cluster.idle()  # cancelled tasks that were running finish their atomic write or not at all
    out_dir = tmp_path / "out"
    done = sorted(f for f in os.listdir(out_dir) if not f.startswith("."))
    assert 4 <= len(done) < 30  # cancelled: the rest was not baked
    assert all(farm.image_complete(str(out_dir / f)) for f in done)  # no partial under a final name
    # a damaged output (cut short by something else) is redone, complete ones are kept as they are
    damaged = out_dir / done[0]
    damaged.write_bytes(damaged.read_bytes()[:3000])
    assert not farm.image_complete(str(damaged))
    before = {f: (os.stat(out_dir / f).st_ino, os.stat(out_dir / f).st_mtime_ns) for f in done[1:]}
    again = bumpkit(args + ["--resume", "--scheduler", cluster.address], tmp_path)
    assert again.returncode == 0, again.stderr
    assert f"{30 - len(done) + 1} of 30 baked, 0 failed, {len(done) - 1} complete and kept" in again.stdout
    for f, stamp in before.items():
        assert (os.stat(out_dir / f).st_ino, os.stat(out_dir / f).st_mtime_ns) == stamp, f
    same = sorted(f for f in os.listdir(out_dir) if not f.startswith("."))
    assert same == sorted(os.listdir(tmp_path / "ref"))
    for f in same:
        assert (out_dir / f).read_bytes() == (tmp_path / "ref" / f).read_bytes(), f


def test_local_resume_and_completeness(tmp_path):
    names = make_inputs(str(tmp_path), 3)
    args = ["bake-distance", *names, "--slices", "4", "--size", "16", "--out-dir", "out"]
    assert bumpkit(args, tmp_path).returncode == 0
    out = tmp_path / "out"
    for f in sorted(os.listdir(out)):
        if f.endswith(".png"):
            assert farm.image_complete(str(out / f))
    (out / "h001_distance.json").unlink()  # an atlas without its sidecar is incomplete
    png = out / "h002_distance.png"
    png.write_bytes(png.read_bytes()[:-20])  # the end cut off: the header still reads
    assert not farm.image_complete(str(png))
    kept = os.stat(out / "h000_distance.png").st_mtime_ns
    run = bumpkit(args + ["--resume"], tmp_path)
    assert run.returncode == 0, run.stderr
    assert "2 of 3 baked, 0 failed, 1 complete and kept" in run.stdout
    assert os.stat(out / "h000_distance.png").st_mtime_ns == kept
    assert json.loads((out / "h001_distance.json").read_text())["slices"] == 4
    assert farm.image_complete(str(png))
    for bad in (b"", b"\x89PNG\r\n\x1a\n", b"garbage"):
        (tmp_path / "x.png").write_bytes(bad)
        assert not farm.image_complete(str(tmp_path / "x.png"))
    assert not farm.image_complete(str(tmp_path / "missing.png"))
    assert not farm.image_complete(str(tmp_path))


def test_an_output_of_an_earlier_attempt_is_kept_or_redone(tmp_path):
    """A worker that dies after its rename but before reporting: the retry finds the output."""
    from addon.cli.bake_normal import run as _run  # noqa: F401 - the command's module loads
    from addon.io.bake import bake_normal_file

    make_inputs(str(tmp_path), 1)
    src, dst = str(tmp_path / "h000.png"), str(tmp_path / "n.png")
    calls = []

    def bake(s, d, options):
        calls.append(options["overwrite"])
        return str(bake_normal_file(s, d, **options)["size"])

    options = dict(bits=16, overwrite=False)
    assert farm.bake_item(bake, None, src, dst, options, fresh=True) == ("ok", "(96, 96)")
    good = open(dst, "rb").read()
    assert farm.bake_item(bake, None, src, dst, options, fresh=True) == ("ok", "written by an earlier attempt")
    open(dst, "wb").write(good[:500])  # an attempt cut short by something else than BumpKit
    assert farm.bake_item(bake, None, src, dst, options, fresh=True) == ("ok", "(96, 96)")
    assert calls == [False, True] and open(dst, "rb").read() == good
    # not fresh (the output was there before the batch): refused as in a local run
    status, msg = farm.bake_item(bake, None, src, dst, options)
    assert status == "failed" and "refusing to overwrite" in msg and calls == [False, True, False]
    # input errors come back as values, bugs raise
    assert farm.bake_item(bake, None, str(tmp_path / "nope.png"), str(tmp_path / "m.png"), options)[0] == "failed"
    with pytest.raises(TypeError):
        farm.bake_item(lambda s, d, o: None + 1, None, src, str(tmp_path / "z.png"), options)


def test_impossible_farm_options_are_usage_errors(tmp_path):
    make_inputs(str(tmp_path), 1)
    for extra, msg in ((["--workers", "0"], "--workers must be at least 1"),
                       (["--resume", "--overwrite"], "give one"),
                       (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not allowed with")):
        run = bumpkit(["bake-normal", "h000.png", "--out-dir", "out", *extra], tmp_path)
        assert run.returncode == 2 and msg in run.stderr, (extra, run.stderr)
    assert not (tmp_path / "out").exists()


def test_local_cluster_of_workers(tmp_path):
    names = make_inputs(str(tmp_path), 4)
    local = bumpkit(["bake-normal", *names, "--out-dir", "a", "--hybrid", "alpha"], tmp_path)
    run = bumpkit(["bake-normal", *names, "--out-dir", "b", "--hybrid", "alpha", "--workers", "2"], tmp_path)
    assert local.returncode == run.returncode == 0, run.stderr
    assert "2 workers, 2 threads" in run.stderr
    assert run.stdout == local.stdout
    same_files(tmp_path / "a", tmp_path / "b")


def test_the_zip_never_holds_the_farm_dependencies():
    sys.path.insert(0, os.path.join(ROOT, "tools"))
    try:
        import build_zip
    finally:
        sys.path.pop(0)
    names = ["requirements-farm.txt", "requirements.txt", "dask/__init__.py", "distributed/client.py",
             "wheels/dask-2026.11.0-py3-none-any.whl", "addon/cli/farm.py", "addon/__init__.py"]
    assert build_zip.forbidden_entries(names) == names[:5]
    with open(os.path.join(ROOT, "blender_manifest.toml"), encoding="utf-8") as fh:
        assert '"requirements*.txt"' in fh.read()
    # the extension itself never imports dask: only --scheduler / --workers do
    proc = subprocess.run([sys.executable, "-c", "import sys, addon.cli, addon.cli.farm; "
                           "print(any(m.split('.')[0] in ('dask', 'distributed') for m in sys.modules))"],
                          cwd=ROOT, capture_output=True, text=True, env=project_env(), timeout=60)
    assert proc.stdout.strip() == "False", proc.stderr


def test_ctrl_c_at_the_terminal_stops_a_local_cluster_cleanly(tmp_path):
    """A terminal's Ctrl-C reaches the whole process group: the workers leave it to the command."""
    names = make_inputs(str(tmp_path), 40, size=320, seed=7)
    proc = subprocess.Popen([sys.executable, "-m", "addon", "bake-normal", *names, "--bits", "16",
                             "--out-dir", "out", "--workers", "2"], cwd=tmp_path, env=project_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        _wait_for_outputs(str(tmp_path / "out"), 3, proc)
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert "interrupted after" in err and "of 40 baked, 0 failed" in out
    done = [f for f in os.listdir(tmp_path / "out") if not f.startswith(".")]
    assert 3 <= len(done) < 40 and all(farm.image_complete(str(tmp_path / "out" / f)) for f in done)
