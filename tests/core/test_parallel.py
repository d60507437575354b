# SPDX-License-Identifier: GPL-3.0-or-later
"""core/parallel: every block runs once; a failure stops the blocks not yet started."""

import threading
import time

import pytest

from addon.core import parallel


def test_every_block_once():
    seen = []
    lock = threading.Lock()

    def job(b):
        with lock:
            seen.append(b)

    parallel.in_blocks(job, range(100))
    assert sorted(seen) == list(range(100))


def test_failure_propagates_and_drops_the_rest(monkeypatch):
    monkeypatch.setattr(parallel.os, "cpu_count", lambda: 2)
    started = []

    def job(b):
        started.append(b)
        if b == 1:
            raise KeyboardInterrupt  # as the interrupt handler's exception would arrive
        time.sleep(0.01)

    with pytest.raises(KeyboardInterrupt):
        parallel.in_blocks(job, range(200))
    assert len(started) < 50


def test_single_core_runs_in_order(monkeypatch):
    monkeypatch.setattr(parallel.os, "cpu_count", lambda: 1)
    seen = []
    parallel.in_blocks(seen.append, range(5))
    assert seen == [0, 1, 2, 3, 4]
