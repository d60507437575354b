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


@pytest.mark.parametrize("cores", [1, 2])
def test_reporting_counts_every_block_from_the_calling_thread(monkeypatch, cores):
    monkeypatch.setattr(parallel.os, "cpu_count", lambda: cores)
    calls = []
    caller = threading.get_ident()

    def listen(done, total):
        calls.append((done, total, threading.get_ident() == caller))

    with parallel.reporting(listen):
        parallel.in_blocks(lambda b: time.sleep(0.001), range(7))
        parallel.in_blocks(lambda b: None, range(3))
    assert calls == [(k, 7, True) for k in range(1, 8)] + [(k, 3, True) for k in range(1, 4)]
    parallel.in_blocks(lambda b: None, range(4))  # outside the block: nobody listens
    assert len(calls) == 10
    # A pass inside a worker's block (another thread) reports nothing.
    with parallel.reporting(listen):
        parallel.in_blocks(lambda b: parallel.in_blocks(lambda c: None, range(5)), range(2))
    assert calls[10:] == [(1, 2, True), (2, 2, True)] or cores == 1


def test_a_listener_that_raises_stops_the_pass(monkeypatch):
    monkeypatch.setattr(parallel.os, "cpu_count", lambda: 2)
    started = []

    def job(b):
        started.append(b)
        time.sleep(0.005)

    def listen(done, total):
        if done == 2:
            raise KeyboardInterrupt  # the user gave up

    with pytest.raises(KeyboardInterrupt), parallel.reporting(listen):
        parallel.in_blocks(job, range(100))
    assert len(started) < 20
    assert parallel._listener is None
