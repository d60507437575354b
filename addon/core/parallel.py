# SPDX-License-Identifier: GPL-3.0-or-later
"""Blocks of an array pass handed to worker threads (numpy's FFT and ufuncs release the GIL)."""

import os
from concurrent.futures import ThreadPoolExecutor

#: Threads at most (the machine's cores, capped).
MAX_WORKERS = 8


def in_blocks(job, blocks):
    """Run ``job(block)`` for every block, on the machine's cores; exceptions propagate."""
    blocks = list(blocks)
    workers = min(len(blocks), os.cpu_count() or 1, MAX_WORKERS)
    if workers <= 1:
        for block in blocks:
            job(block)
        return
    with ThreadPoolExecutor(workers) as pool:
        for _ in pool.map(job, blocks):
            pass
