# SPDX-License-Identifier: GPL-3.0-or-later
"""Blocks of an array pass handed to worker threads (numpy's FFT and ufuncs release the GIL)."""

import os
from concurrent.futures import ThreadPoolExecutor

#: Threads at most (the machine's cores, capped).
MAX_WORKERS = 8


def in_blocks(job, blocks):
    """Run ``job(block)`` for every block, on the machine's cores; exceptions propagate
    (the first block's to fail), and no block starts after one has failed."""
    blocks = list(blocks)
    workers = min(len(blocks), os.cpu_count() or 1, MAX_WORKERS)
    if workers <= 1:
        for block in blocks:
            job(block)
        return
    pool = ThreadPoolExecutor(workers)
    try:
        for _ in pool.map(job, blocks):
            pass
    except BaseException:
        # An error or an interrupt (Ctrl+C, SIGTERM through cli/signals.py): the blocks not
        # yet started are dropped, the running ones finish, then it propagates.
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
