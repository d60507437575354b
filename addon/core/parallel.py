# SPDX-License-Identifier: GPL-3.0-or-later
"""Blocks of an array pass handed to worker threads (numpy's FFT and ufuncs release the GIL)."""

import contextlib
import os
import threading
from concurrent.futures import ThreadPoolExecutor

#: Threads at most (the machine's cores, capped).
MAX_WORKERS = 8
#: ``(callback, thread id)`` of the :func:`reporting` in force (None: no one listens).
_listener = None


@contextlib.contextmanager
def reporting(callback):
    """Within the block, every :func:`in_blocks` pass that this thread runs calls
    ``callback(done, total)`` from this thread after each of its blocks (a long bake's progress,
    e.g. Blender's cursor counter, which only the main thread may touch; a pass started inside a
    worker's block reports nothing). A callback's exception stops the pass as a block's would."""
    global _listener
    before, _listener = _listener, (callback, threading.get_ident())
    try:
        yield
    finally:
        _listener = before


def in_blocks(job, blocks):
    """Run ``job(block)`` for every block, on the machine's cores; exceptions propagate
    (the first block's to fail), and no block starts after one has failed."""
    blocks = list(blocks)
    total = len(blocks)
    listener = _listener[0] if _listener is not None and _listener[1] == threading.get_ident() else None
    workers = min(len(blocks), os.cpu_count() or 1, MAX_WORKERS)
    if workers <= 1:
        for done, block in enumerate(blocks, 1):
            job(block)
            if listener is not None:
                listener(done, total)
        return
    pool = ThreadPoolExecutor(workers)
    try:
        for done, _ in enumerate(pool.map(job, blocks), 1):
            if listener is not None:
                listener(done, total)
    except BaseException:
        # An error or an interrupt (Ctrl+C, SIGTERM through cli/signals.py): the blocks not
        # yet started are dropped, the running ones finish, then it propagates.
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
