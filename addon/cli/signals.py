# SPDX-License-Identifier: GPL-3.0-or-later
"""SIGINT and SIGTERM become :class:`~addon.core.errors.Interrupted`.

``with stop_on_signals():`` around a command turns Ctrl-C and SIGTERM into an
``Interrupted`` raised in the main thread at the next Python bytecode (so after
the current numpy block or render); the command's own cleanup runs in its
``finally`` blocks, and :func:`addon.cli.main` turns it into exit status 130
(SIGINT) or 143 (SIGTERM) after printing what was done. Outside the main
thread (Blender's UI, a worker) it does nothing.
"""

import contextlib
import signal
import threading

from ..core.errors import Interrupted


def _raise(signum, _frame):
    raise Interrupted(signum)


@contextlib.contextmanager
def stop_on_signals(signums=(signal.SIGINT, signal.SIGTERM)):
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for s in signums:
        previous[s] = signal.signal(s, _raise)
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
