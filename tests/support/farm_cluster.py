# SPDX-License-Identifier: GPL-3.0-or-later
"""A real Dask cluster on 127.0.0.1 for the farm tests and benchmark.

``dask scheduler`` and ``dask worker`` run as separate processes (no nanny,
one thread each, so a worker's PID is the process that bakes); everything is
bounded in time and always torn down. Workers run in their own folder with
the repository on PYTHONPATH, so paths that were not made absolute break.
"""

import os
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
START_TIMEOUT = 90


def project_env(pythonpath=ROOT):
    """The environment with ``pythonpath`` (or nothing) as the project's place on PYTHONPATH;
    other entries of the caller's PYTHONPATH are kept."""
    env = dict(os.environ)
    keep = [p for p in env.pop("PYTHONPATH", "").split(os.pathsep)
            if p and os.path.abspath(p) != ROOT]
    path = ([pythonpath] if pythonpath else []) + keep
    if path:
        env["PYTHONPATH"] = os.pathsep.join(path)
    return env


class Cluster:
    """``with Cluster(workers=2) as c:``; ``c.address``, ``c.client``, ``c.workers`` (Popen)."""

    def __init__(self, workers=2):
        self.n = workers
        self.dir = tempfile.mkdtemp(prefix="bumpkit-farm-")
        self.file = os.path.join(self.dir, "scheduler.json")
        self.procs, self.workers, self.client = [], [], None
        self.logs = []

    def _spawn(self, argv, env=None, cwd=None):
        log = open(os.path.join(self.dir, f"log{len(self.procs)}.txt"), "w")
        self.logs.append(log)
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env=env or project_env(), cwd=cwd or self.dir)
        self.procs.append(proc)
        return proc

    def __enter__(self):
        try:
            self._spawn([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                         "--no-dashboard", "--scheduler-file", self.file])
            deadline = time.monotonic() + START_TIMEOUT
            while not os.path.exists(self.file):
                if time.monotonic() > deadline or self.procs[0].poll() is not None:
                    raise RuntimeError("dask scheduler did not start:\n" + self.log_text())
                time.sleep(0.1)
            time.sleep(0.2)  # the file is written in one go, but let it close
            import distributed

            self.client = distributed.Client(scheduler_file=self.file, timeout=START_TIMEOUT)
            for _ in range(self.n):
                self.add_worker()
            self.wait_for(self.n)
        except BaseException:
            self.close()
            raise
        return self

    @property
    def address(self):
        return self.client.scheduler.address

    def add_worker(self, python_argv=None, env=None):
        """Start one worker; ``python_argv`` replaces ``[sys.executable, "-m", "dask"]``."""
        argv = (python_argv or [sys.executable, "-m", "dask"]) + [
            "worker", "--scheduler-file", self.file, "--nthreads", "1", "--no-nanny", "--no-dashboard",
            "--host", "127.0.0.1", "--name", f"w{len(self.workers)}"]
        proc = self._spawn(argv, env=env, cwd=tempfile.mkdtemp(prefix="w", dir=self.dir))
        self.workers.append(proc)
        return proc

    def wait_for(self, n):
        self.client.wait_for_workers(n, timeout=START_TIMEOUT)

    def pids(self):
        """``{worker address: pid}``."""
        return self.client.run(os.getpid)

    def executing(self):
        """``{worker address: number of tasks executing now}``."""
        def executing(dask_worker):  # nested: sent by value, workers need not import this file
            return len(dask_worker.state.executing)

        return self.client.run(executing)

    def idle(self, timeout=60):
        """Wait until no worker is executing or holds queued work."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if not any(self.client.processing().values()) and not any(self.executing().values()):
                return
            time.sleep(0.1)
        raise RuntimeError("the cluster did not become idle")

    def worker_cpu_seconds(self):
        """User + system CPU seconds the live worker processes have used."""
        import psutil

        total = 0.0
        for proc in self.workers:
            if proc.poll() is None:
                times = psutil.Process(proc.pid).cpu_times()
                total += times.user + times.system
        return total

    def log_text(self):
        out = []
        for log in self.logs:
            log.flush()
            with open(log.name, encoding="utf-8", errors="replace") as fh:
                out.append(fh.read()[-3000:])
        return "\n---\n".join(out)

    def close(self):
        if self.client is not None:
            self.client.close(timeout=10)
            self.client = None
        for proc in reversed(self.procs):
            if proc.poll() is None:
                proc.terminate()
        for proc in reversed(self.procs):
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=15)
        for log in self.logs:
            log.close()
        shutil.rmtree(self.dir, ignore_errors=True)

    def __exit__(self, *exc):
        self.close()
