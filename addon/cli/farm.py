# SPDX-License-Identifier: GPL-3.0-or-later
"""Batch baking on many processes or machines: ``--scheduler``, ``--workers``, ``--resume``.

Every command that runs its inputs through :func:`addon.cli.batch.run_batch`
gets these options from :func:`add_options`. With ``--scheduler ADDRESS`` the
inputs are baked on a Dask distributed cluster (``dask scheduler`` and
``dask worker``, or any deployment Dask supports); with ``--workers N`` on a
local cluster of N processes. The inputs, options, outputs, summary and exit
status are those of a local run. Workers need the project importable under the
same package name and an OpenImageIO module; they never need Blender. The
command checks every worker before it submits anything and says what one lacks.

Streaming: inputs are submitted in the order they are listed, at most a few per
worker thread at a time, and reported as they finish, so the client's memory
does not grow with the batch. Paths are made absolute on the client; every
worker must see them (shared storage mounted at the same path).

Faults: an input error is returned as a value (reported once, never retried);
a worker that dies mid-task makes the scheduler run that task elsewhere
(Dask's ``allowed-failures``); writes are atomic, so a killed task leaves no
partial file under an output name. Ctrl-C or SIGTERM cancels what is left,
prints the summary and exits 130 or 143. ``--resume`` keeps outputs that exist
and are complete (see :func:`image_complete`) and redoes the others.

``dask`` is an optional dependency (requirements-farm.txt); it is imported only
when ``--scheduler`` or ``--workers`` is given.
"""

import os
import signal
import sys
import threading
import time
import uuid

from ..core.errors import BumpKitError, Interrupted
from .signals import stop_on_signals

INSTALL_HINT = "install the optional farm dependencies: pip install -r requirements-farm.txt"
# Seconds to wait for a scheduler to answer and for its first worker to join.
CONNECT_TIMEOUT = 30
# Tasks in flight per worker thread: enough that no worker waits for the client.
IN_FLIGHT_PER_THREAD = 2


class FarmError(BumpKitError):
    """A cluster that cannot run the batch: nothing was submitted (exit status 2)."""


def add_options(parser):
    """Add ``--scheduler``, ``--workers`` and ``--resume`` to a baking command's parser."""
    group = parser.add_argument_group("many processes or machines (docs/farm.md)")
    where = group.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", default=None,
                       help="bake on the Dask cluster of this scheduler (tcp://host:8786, or the file "
                            "written by `dask scheduler --scheduler-file`); every worker must see the "
                            "input and output paths")
    where.add_argument("--workers", type=int, metavar="N", default=None,
                       help="bake on a local cluster of N worker processes")
    group.add_argument("--resume", action="store_true",
                       help="keep outputs that exist and are complete (header and every pixel decode); "
                            "bake the others, replacing incomplete ones")
    return group


def wanted(args):
    """Whether this module runs the batch; raises UsageError for impossible options."""
    from .batch import UsageError

    workers = getattr(args, "workers", None)
    if workers is not None and workers < 1:
        raise UsageError(f"--workers must be at least 1 (got {workers})")
    resume = getattr(args, "resume", False)
    if resume and getattr(args, "overwrite", False):
        raise UsageError("--resume keeps complete outputs and --overwrite replaces them: give one")
    return bool(getattr(args, "scheduler", None) or workers or resume)


# ---------------------------------------------------------------- one input, on any process

def image_complete(path):
    """True when ``path`` is a non-empty regular file whose header reads and whose every
    pixel decodes (OpenImageIO reports a truncated or corrupt file as an error)."""
    from ..io import imageio

    if not os.path.isfile(path) or os.path.getsize(path) == 0:
        return False
    try:
        imageio.read_image(path)
    except BumpKitError:
        return False
    return True


def bake_item(bake_one, complete, src, dst, options, resume=False, fresh=False):
    """Bake one input where this runs (client or worker); never raises for an input problem.

    ``fresh``: the output did not exist when the task was submitted, so one found
    now was written by an earlier attempt of this task (on a worker that died after
    its rename): kept when complete, replaced when not. ``resume``: an existing
    complete output is kept, an incomplete one replaced.

    Returns ``(status, text)``: ``("ok", result)``, ``("kept", why)`` or ``("failed", message)``.
    """
    opts = options
    if (resume or fresh) and os.path.lexists(dst):
        if (complete or image_complete)(dst):
            return ("kept", "complete, kept") if resume else ("ok", "written by an earlier attempt")
        opts = dict(options, overwrite=True)
    from .guards import bake_safely  # the local loop's own reporting, word for word

    result, message = bake_safely(bake_one, src, dst, opts)
    return ("ok", result) if message is None else ("failed", message)


# ---------------------------------------------------------------- the client side

class _Tally:
    """Counts, progress lines (stderr) and the summary (stdout), as the local loop prints them."""

    def __init__(self, command, total, progress, resume):
        self.command, self.total, self.progress, self.resume = command, total, progress, resume
        self.counts = {"ok": 0, "kept": 0, "failed": 0}
        self.failed = []  # (input, message): kept for the summary; successes are only counted
        self.t0 = time.monotonic()

    @property
    def done(self):
        return sum(self.counts.values())

    def record(self, src, dst, status, text):
        self.counts[status] += 1
        if status == "failed":
            self.failed.append((src, text))
        rate = self.done / max(time.monotonic() - self.t0, 1e-9)
        word = {"ok": "ok", "kept": "kept", "failed": "FAILED"}[status]
        self.progress(f"[{self.done}/{self.total}] {word}: {src} -> {dst}: {text} ({rate:.2f} inputs/s)")

    def summary(self):
        line = f"{self.command}: {self.counts['ok']} of {self.total} baked, {len(self.failed)} failed"
        if self.resume:
            line += f", {self.counts['kept']} complete and kept"
        print(line, flush=True)
        for _src, msg in self.failed:
            print(f"  failed: {msg}", flush=True)
        return 1 if self.failed else 0


def _duplicates(pairs):
    """``{index: message}`` for inputs whose output an earlier input already claims."""
    seen, dup = {}, {}
    for i, (src, dst) in enumerate(pairs):
        key = os.path.normcase(os.path.abspath(dst))
        if key in seen:
            dup[i] = f"{dst}: same output as input {seen[key]}; rename one of them"
        else:
            seen[key] = src
    return dup


def run(command, args, pairs, options, bake_one, complete=None, progress=print):
    """Run the batch locally with ``--resume``, or on a cluster; returns the exit status."""
    resume = bool(getattr(args, "resume", False))
    tally = _Tally(command, len(pairs), progress, resume)
    dup = _duplicates(pairs)
    try:
        with stop_on_signals():
            if getattr(args, "scheduler", None) or getattr(args, "workers", None):
                _run_on_cluster(args, pairs, options, bake_one, complete, dup, tally)
                # Every task has ended: what a killed attempt left beside an output goes.
                from ..io.atomic import remove_temporaries_of

                remove_temporaries_of(dst for _src, dst in pairs)
            else:
                for i, (src, dst) in enumerate(pairs):
                    if i in dup:
                        tally.record(src, dst, "failed", dup[i])
                        continue
                    tally.record(src, dst, *bake_item(bake_one, complete, src, dst, options, resume))
    except FarmError as exc:
        print(f"bumpkit {command}: error: {exc}", file=sys.stderr)
        return 2
    except Interrupted as exc:
        tally.summary()
        print(f"bumpkit {command}: interrupted after {tally.done} of {tally.total} inputs; "
              f"rerun with --resume to go on", file=sys.stderr)
        return exc.exit_code
    return tally.summary()


def _import_distributed():
    try:
        import distributed
    except ImportError as exc:
        raise FarmError(f"--scheduler and --workers need dask distributed ({exc}); {INSTALL_HINT}") from exc
    return distributed


def _connect(distributed, args):
    """``(client, cluster or None)`` for ``--scheduler`` or ``--workers``."""
    if args.workers:
        import logging

        # The worker processes ignore SIGINT (inherited across their exec): a Ctrl-C at the
        # terminal reaches the whole process group, and the command alone stops the batch,
        # then closes the cluster. The scheduler's HTTP endpoint stays on this host.
        previous = _ignore_sigint()
        try:
            cluster = distributed.LocalCluster(
                n_workers=args.workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=None, silence_logs=logging.ERROR,
                scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
        finally:
            _restore_sigint(previous)
        return distributed.Client(cluster), cluster
    address = args.scheduler
    try:
        if os.path.isfile(address):
            client = distributed.Client(scheduler_file=address, timeout=CONNECT_TIMEOUT)
        else:
            client = distributed.Client(address, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as exc:
        raise FarmError(f"cannot reach the scheduler at {address} ({exc})") from exc
    return client, None


def _ignore_sigint():
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGINT, signal.SIG_IGN)


def _restore_sigint(previous):
    if previous is not None:
        signal.signal(signal.SIGINT, previous)


def _run_on_cluster(args, pairs, options, bake_one, complete, dup, tally):
    distributed = _import_distributed()
    client, cluster = _connect(distributed, args)
    try:
        try:
            client.wait_for_workers(1, timeout=CONNECT_TIMEOUT)
        except TimeoutError as exc:
            raise FarmError(f"no worker joined the scheduler at {client.scheduler.address} "
                            f"within {CONNECT_TIMEOUT} s") from exc
        threads = check_workers(client, pairs)
        tally.progress(f"{tally.command}: {len(client.nthreads())} workers, {threads} threads")
        tally.t0 = time.monotonic()
        _stream(distributed, client, args, pairs, options, bake_one, complete, dup, tally, threads)
    finally:
        client.close(timeout=10)
        if cluster is not None:
            cluster.close(timeout=10)


def _stream(distributed, client, args, pairs, options, bake_one, complete, dup, tally, threads):
    """Submit in order, at most ``IN_FLIGHT_PER_THREAD * threads`` at a time; report as they finish."""
    resume = bool(args.resume)
    token = uuid.uuid4().hex[:8]
    names = {}
    pending = distributed.as_completed()
    todo = iter(enumerate(pairs))

    def submit_next():
        for i, (src, dst) in todo:
            if i in dup:
                tally.record(src, dst, "failed", dup[i])
                continue
            a_src, a_dst = os.path.abspath(src), os.path.abspath(dst)
            future = client.submit(bake_item, bake_one, complete, a_src, a_dst, options, resume,
                                   not os.path.lexists(a_dst), key=f"bumpkit-{token}-{i}",
                                   pure=False, retries=0)
            names[future.key] = (src, dst, future)
            pending.add(future)
            return True
        return False

    try:
        for _ in range(IN_FLIGHT_PER_THREAD * threads):
            if not submit_next():
                break
        for future in pending:
            src, dst, _ = names.pop(future.key)
            try:
                status, text = future.result()
            except distributed.KilledWorker as exc:
                status, text = "failed", f"{src}: every worker that ran it died ({exc})"
            future.release()
            tally.record(src, dst, status, _user_paths(text, src, dst))
            submit_next()
    except BaseException:
        left = [f for _s, _d, f in names.values()]
        names.clear()
        if left:
            client.cancel(left, force=True)
        raise


def _user_paths(text, src, dst):
    """Messages name the paths as the user gave them, not the absolute ones sent to workers."""
    text = text.replace(os.path.abspath(dst), dst).replace(os.path.abspath(src), src)
    folder = os.path.dirname(dst)
    return text.replace(os.path.abspath(folder or ".") + os.sep, folder + os.sep if folder else "")


# ---------------------------------------------------------------- the worker check

def _make_probe():
    """A probe sent by value (it needs nothing of the project to unpickle on a worker)."""

    def probe(package, folders, writable, files):
        import importlib
        import os as _os
        import sys as _sys

        report = {"python": _sys.version.split()[0]}
        try:
            root = importlib.import_module(package)
            importlib.import_module(package + ".io.bake")
            importlib.import_module(package + ".cli.farm")
            report["version"] = tuple(root.VERSION)
        except ImportError as exc:
            report["project"] = f"{type(exc).__name__}: {exc}"
        try:
            oiio = importlib.import_module("OpenImageIO")
            report["oiio"] = oiio.VERSION_STRING
        except ImportError as exc:
            report["no_oiio"] = f"{type(exc).__name__}: {exc}"
        report["bpy_loaded"] = "bpy" in _sys.modules
        report["missing"] = [f for f in folders if not _os.path.isdir(f)]
        report["missing"] += [f for f in files if not _os.path.isfile(f)]
        report["readonly"] = [f for f in writable if _os.path.isdir(f) and not _os.access(f, _os.W_OK)]
        return report

    return probe


def probe_workers(client, pairs):
    """``{worker address: report}`` from every worker (see :func:`_make_probe`)."""
    package = __package__.rsplit(".", 1)[0]
    in_dirs = sorted({os.path.dirname(os.path.abspath(s)) for s, _ in pairs})[:50]
    out_dirs = sorted({os.path.dirname(os.path.abspath(d)) for _, d in pairs})[:50]
    files = [os.path.abspath(pairs[0][0])] if pairs else []
    return client.run(_make_probe(), package, in_dirs + out_dirs, out_dirs, files)


def worker_problems(reports):
    """One line per thing a worker lacks, from :func:`probe_workers`' reports."""
    from .. import VERSION

    mine = ".".join(map(str, VERSION))
    lines = []
    for address, rep in sorted(reports.items()):
        if "project" in rep:
            lines.append(f"worker {address}: cannot import BumpKit ({rep['project']}); put the "
                         f"repository root on the worker's PYTHONPATH")
        elif tuple(rep["version"]) != tuple(VERSION):
            theirs = ".".join(map(str, rep["version"]))
            lines.append(f"worker {address}: runs BumpKit {theirs}, this command {mine}")
        if "no_oiio" in rep:
            lines.append(f"worker {address}: has no OpenImageIO module ({rep['no_oiio']}); give it "
                         f"Blender's bundled site-packages (make venv writes the .pth)")
        for path in rep["missing"]:
            lines.append(f"worker {address}: does not see {path} (inputs and outputs must be on "
                         f"storage every worker mounts at the same path)")
        for path in rep["readonly"]:
            lines.append(f"worker {address}: cannot write into {path}")
    return lines


def check_workers(client, pairs):
    """Refuse (FarmError) a cluster with a worker that cannot bake; returns the thread count."""
    problems = worker_problems(probe_workers(client, pairs))
    if problems:
        raise FarmError("the cluster cannot run this batch; nothing was submitted:\n  "
                        + "\n  ".join(problems))
    return max(1, sum(client.nthreads().values()))
