# SPDX-License-Identifier: GPL-3.0-or-later
"""Outputs that appear whole or not at all (no bpy).

Every file BumpKit writes goes through :func:`outputs`:

1. the data is written to a temporary beside the destination, named
   ``.NAME.bumpkit-tmp-PID.EXT`` (the extension stays last: writers choose the
   format from it);
2. the temporary is flushed to the disk (``fsync``) and *verified* by a check
   of the caller (an image is decoded back and compared, a text read back):
   some writers (OpenImageIO's PNG writer) do not report a full disk;
3. it gets the permissions the umask gives (as ``cp`` would) and only then is
   renamed over the destination, with SIGINT / SIGTERM held back during the
   renames so that a set of outputs (an atlas and its sidecar) appears
   together. Without ``overwrite`` the rename cannot replace a file that
   appeared meanwhile (a hard link is made, never a replace).

On any failure the temporaries are removed and an :class:`OutputWriteError`
names the path and the reason; an existing destination is untouched until
its replacement was verified. Temporaries left by a killed run (whose PID is
dead) are removed by the next write into that folder.
"""

import atexit
import contextlib
import errno
import hashlib
import os
import re
import shutil
import signal
import tempfile
import threading

from ..core.errors import BumpKitError, Interrupted, OutputExistsError, OutputWriteError

TMP_TAG = ".bumpkit-tmp-"
# The optional "@" is Blender's own temporary of a .blend being saved.
_TMP_RE = re.compile(r"^\..*\.bumpkit-tmp-(\d+)(\.[A-Za-z0-9]{1,8})?@?$")
#: Longest file name (bytes) most file systems accept.
NAME_MAX = 255

_REASONS = {
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.EROFS: "read-only file system",
    errno.ENAMETOOLONG: "file name too long for the file system",
    errno.EISDIR: "is a folder",
    errno.ENOTDIR: "a part of the path is not a folder",
    errno.ENOENT: "no such file or folder",
    errno.EIO: "input/output error",
}


def describe_oserror(path, exc):
    """``"PATH: reason"`` for an OSError, in words a user can act on."""
    reason = _REASONS.get(exc.errno) or exc.strerror or str(exc)
    return f"{printable(path)}: {reason}"


def printable(path):
    """A path as text that can always be printed (undecodable bytes as \\xNN)."""
    text = os.fspath(path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


def check_name(path):
    """Refuse a path whose name is not valid text (undecodable bytes)."""
    text = os.fspath(path)
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise BumpKitError(f"{printable(text)}: the file name is not valid UTF-8; rename it") from None
    return text


def check_writable(path, overwrite=False):
    """Refuse, before any work, an output that cannot or may not be written.

    An existing file needs ``overwrite``; a folder in the way, a missing
    folder, a name too long or an unwritable folder are refused whatever it.
    """
    path = check_name(path)
    shown = printable(path)
    if os.path.isdir(path):
        raise OutputWriteError(f"{shown}: is a folder, not a file")
    if os.path.exists(path) and not os.path.isfile(path):
        raise OutputWriteError(f"{shown}: exists and is not a regular file (a device, FIFO or socket); "
                               "refusing to replace it")
    if os.path.lexists(path) and not overwrite:
        raise OutputExistsError(f"{shown}: exists; refusing to overwrite (ask with --overwrite)")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise OutputWriteError(f"{shown}: the folder {printable(folder)} does not exist")
    if len(os.fsencode(os.path.basename(path))) > NAME_MAX:
        raise OutputWriteError(f"{shown}: file name too long for the file system")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputWriteError(f"{shown}: the folder {printable(folder)} is not writable")


def temp_path(path):
    """The temporary of ``path``: ``.NAME.bumpkit-tmp-PID.EXT`` in the same folder."""
    folder, name = os.path.split(os.path.abspath(os.fspath(path)))
    ext = os.path.splitext(name)[1]
    tmp = f".{name}{TMP_TAG}{os.getpid()}{ext}"
    if len(os.fsencode(tmp)) > NAME_MAX:
        digest = hashlib.sha1(os.fsencode(name)).hexdigest()[:16]
        tmp = f".{digest}{TMP_TAG}{os.getpid()}{ext}"
    return os.path.join(folder, tmp)


def _alive(pid):
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True


def remove_stale(folder):
    """Remove the temporaries of dead BumpKit runs in ``folder``; returns their names."""
    removed = []
    try:
        names = os.listdir(folder)
    except OSError:
        return removed
    for name in names:
        m = _TMP_RE.match(name)
        if m is None or _alive(int(m.group(1))):
            continue
        with contextlib.suppress(FileNotFoundError, PermissionError):
            os.unlink(os.path.join(folder, name))
            removed.append(name)
    return removed


def remove_temporaries_of(paths):
    """Remove every BumpKit temporary of the outputs ``paths``, whatever process wrote it.

    For a batch that has finished: no task of it writes any more, so a
    temporary left beside one of its outputs belongs to an attempt that died
    (a worker killed on another machine, whose PID means nothing here).
    Returns the names removed."""
    removed = []
    by_folder = {}
    for path in paths:
        folder, name = os.path.split(os.path.abspath(os.fspath(path)))
        by_folder.setdefault(folder, set()).add(name)
    for folder, names in by_folder.items():
        try:
            listed = os.listdir(folder)
        except OSError:
            continue
        prefixes = {f".{n}{TMP_TAG}" for n in names}
        prefixes |= {f".{hashlib.sha1(os.fsencode(n)).hexdigest()[:16]}{TMP_TAG}" for n in names}
        for entry in listed:
            if _TMP_RE.match(entry) and any(entry.startswith(p) for p in prefixes):
                with contextlib.suppress(FileNotFoundError, PermissionError):
                    os.unlink(os.path.join(folder, entry))
                    removed.append(entry)
    return removed


_PRIVATE_FOLDERS = {}
#: What happens to a private temporary folder when the process exits.
AT_EXIT = ("remove", "remove_unless", "keep_if_used")


def private_temp_folder(purpose, at_exit="remove", keep_if=None):
    """A temporary folder of this user and this process only (mode 0700, made
    by ``mkstemp``'s rules: never an existing folder or a link someone else
    put there), one per ``purpose``, kept for the process's life.

    ``at_exit`` (fixed by the first call for a purpose): ``"remove"`` the folder and everything in
    it when the process exits (scratch files: a thousand headless runs left a thousand folders in
    /tmp); ``"remove_unless"`` likewise unless ``keep_if()`` is true then (files that a saved
    .blend may point at); ``"keep_if_used"`` keeps it unless it is still empty (a user's outputs).
    """
    if at_exit not in AT_EXIT:
        raise ValueError(f"unknown at_exit {at_exit!r}; one of {', '.join(AT_EXIT)}")
    entry = _PRIVATE_FOLDERS.get(purpose)
    if entry is None or not os.path.isdir(entry[0]):
        uid = os.getuid() if hasattr(os, "getuid") else "user"
        folder = tempfile.mkdtemp(prefix=f"bumpkit-{purpose}-{uid}-{os.getpid()}-")
        if not _PRIVATE_FOLDERS:
            atexit.register(_clean_private_folders)
        entry = _PRIVATE_FOLDERS[purpose] = (folder, at_exit, keep_if, os.getpid())
    return entry[0]


def _clean_private_folders():
    """At exit: each private folder as its ``at_exit`` says; a failure keeps the folder."""
    for folder, at_exit, keep_if, pid in list(_PRIVATE_FOLDERS.values()):
        if os.getpid() != pid:
            continue  # a forked child: the folder is its parent's
        try:
            if at_exit == "keep_if_used":
                os.rmdir(folder)  # only when empty
            elif at_exit == "remove" or not (keep_if is not None and keep_if()):
                shutil.rmtree(folder)
        except Exception:  # noqa: BLE001 - at exit nothing may raise; the folder then stays
            pass


def current_umask():
    """The process umask, read without changing it where the system allows."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def output_mode():
    """Permissions of a new output: ``0o666`` less the umask, as ``cp`` gives."""
    return 0o666 & ~current_umask()


@contextlib.contextmanager
def signals_held():
    """Hold SIGINT / SIGTERM back (delivered on exit) while outputs are renamed."""
    can = hasattr(signal, "pthread_sigmask") and threading.current_thread() is threading.main_thread()
    if not can:
        yield
        return
    mask = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, mask)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _fsync(path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _place(tmp, path, overwrite):
    if overwrite:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise OutputExistsError(f"{printable(path)}: appeared while writing; refusing to overwrite") from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK):
            raise
        if os.path.lexists(path):  # a file system without hard links
            raise OutputExistsError(f"{printable(path)}: appeared while writing; refusing to overwrite") from None
        os.replace(tmp, path)
        return
    os.unlink(tmp)


@contextlib.contextmanager
def outputs(paths, overwrite=False, verify=None, modes=None):
    """Write several files that appear together: yields their temporaries.

    Parameters
    ----------
    paths : list of destination paths
    overwrite : replace existing destinations (each stays until all the new
        ones are verified)
    verify : None or a list of callables ``verify(tmp)`` raising BumpKitError
        when a temporary does not hold what was meant (one per path, or None)
    modes : None (the umask's permissions) or a list of modes, one per path

    Raises
    ------
    OutputWriteError naming the path (any OSError on the way), OutputExistsError,
    or the BumpKitError of a verifier. The temporaries are gone afterwards.
    """
    paths = [os.fspath(p) for p in paths]
    for p in paths:
        check_writable(p, overwrite)
    for folder in {os.path.dirname(os.path.abspath(p)) for p in paths}:
        remove_stale(folder)
    tmps = [temp_path(p) for p in paths]
    placed = []
    current = paths[0]
    try:
        try:
            yield tmps
            for i, (tmp, path) in enumerate(zip(tmps, paths)):
                current = path
                if not os.path.isfile(tmp) or os.path.getsize(tmp) == 0:
                    raise OutputWriteError(f"{printable(path)}: nothing was written (disk full?)")
                _fsync(tmp)
                if verify is not None and verify[i] is not None:
                    verify[i](tmp)
                os.chmod(tmp, output_mode() if modes is None or modes[i] is None else modes[i])
            try:
                with signals_held():
                    for tmp, path in zip(tmps, paths):
                        current = path
                        _place(tmp, path, overwrite)
                        placed.append(path)
            except (Interrupted, KeyboardInterrupt) as exc:
                # A signal held back during the renames arrives here: the
                # outputs are complete, and the interrupt says so.
                if len(placed) == len(paths):
                    exc.outputs_written = list(paths)
                raise
        except OSError as exc:
            for path in placed if not overwrite else ():
                with contextlib.suppress(OSError):
                    os.unlink(path)
            named = dict(zip(tmps, paths)).get(exc.filename, exc.filename or current)  # the output, not its temporary
            raise OutputWriteError(describe_oserror(named, exc)) from exc
    finally:
        for tmp in tmps:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)


def write_text(path, text, overwrite=False):
    """Write UTF-8 text atomically, read back and compared before the rename."""
    data = text.encode("utf-8")

    def verify(tmp):
        with open(tmp, "rb") as fh:
            if fh.read() != data:
                raise OutputWriteError(f"{printable(path)}: the written text does not read back (disk full?)")

    with outputs([path], overwrite, verify=[verify]) as (tmp,):
        with open(tmp, "wb") as fh:
            fh.write(data)
    return os.fspath(path)
