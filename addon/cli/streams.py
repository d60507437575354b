# SPDX-License-Identifier: GPL-3.0-or-later
"""Standard streams that cannot turn a good run into a failure.

A reader that goes away (``bumpkit ... | head``), a closed stdout or stderr
(``>&-``) or a file name with undecodable bytes must not stop a batch or
change its exit status: output that cannot be written is dropped, the work
and the exit status stay as they are. Inside :func:`tolerant_streams`
SIGPIPE is ignored (Blender's own Python may leave it fatal), so a closed
pipe shows up as EPIPE, which is dropped here.
"""

import contextlib
import errno
import os
import signal
import sys
import threading

_GONE = (errno.EPIPE, errno.EBADF, errno.EINVAL)


class _Tolerant:
    """A text stream whose writes never raise: undecodable bytes are escaped
    (``\\xNN``), and a closed or broken stream swallows what follows."""

    def __init__(self, stream):
        self._stream = stream
        self.broken = stream is None

    def write(self, text):
        if self.broken:
            return len(text)
        text = text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
        try:
            try:
                self._stream.write(text)
            except UnicodeEncodeError:
                enc = getattr(self._stream, "encoding", None) or "ascii"
                self._stream.write(text.encode(enc, "backslashreplace").decode(enc))
        except OSError as exc:
            if exc.errno not in _GONE and not isinstance(exc, BrokenPipeError):
                raise
            self.broken = True
        return len(text)

    def flush(self):
        if self.broken:
            return
        try:
            self._stream.flush()
        except OSError as exc:
            if exc.errno not in _GONE and not isinstance(exc, BrokenPipeError):
                raise
            self.broken = True

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _silence(stream):
    """Point a broken stream's descriptor at /dev/null so that the flush at
    interpreter exit cannot fail (Python would exit 120 then)."""
    try:
        fd = stream.fileno()
    except (AttributeError, OSError, ValueError):
        return
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, fd)
    except OSError:
        pass
    finally:
        os.close(null)


@contextlib.contextmanager
def tolerant_streams():
    """Replace sys.stdout / sys.stderr by tolerant wrappers for the block."""
    old_out, old_err = sys.stdout, sys.stderr
    out, err = _Tolerant(old_out), _Tolerant(old_err)
    main_thread = threading.current_thread() is threading.main_thread()
    old_pipe = signal.signal(signal.SIGPIPE, signal.SIG_IGN) if main_thread and hasattr(signal, "SIGPIPE") else None
    sys.stdout, sys.stderr = out, err
    try:
        yield
    finally:
        out.flush()
        err.flush()
        sys.stdout, sys.stderr = old_out, old_err
        for wrapper, stream in ((out, old_out), (err, old_err)):
            if wrapper.broken and stream is not None:
                _silence(stream)
        if old_pipe is not None:
            signal.signal(signal.SIGPIPE, old_pipe)
