# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark helpers: import set-up, best-of-N timing and peak memory."""

import glob
import json
import os
import sys
import sysconfig
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "bench", "results")
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
_found = sorted(glob.glob(os.path.join(sysconfig.get_paths()["purelib"], "bpy", "*", "python", "lib", "python3*", "site-packages")))
if _found and _found[-1] not in sys.path:
    sys.path.append(_found[-1])


def best_of(fn, repeat=3):
    """Smallest wall time of ``repeat`` calls (the machine is noisy) and the last result."""
    best = float("inf")
    result = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def former_and_new(make, repeat):
    """``{False: s, True: s}``: the best time of ``make(False)()`` (the former way) and of
    ``make(True)()`` (the new one), the two interleaved ``repeat`` times so that the machine's
    drift falls on both."""
    times = {True: float("inf"), False: float("inf")}
    for _ in range(repeat):
        for on in (False, True):
            times[on] = min(times[on], best_of(make(on), 1)[0])
    return times


def map_options(description, argv=None):
    """The options of the generated-map benchmarks: ``--size``, ``--repeat``, ``--maps``."""
    import argparse

    p = argparse.ArgumentParser(description=description)
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--maps", default="scanned,walls,noise,terraces")
    a = p.parse_args(argv)
    a.maps = a.maps.split(",")
    return a


def save(name, data):
    os.makedirs(RESULTS, exist_ok=True)
    path = os.path.join(RESULTS, name + ".json")
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=2)
    print("results:", path)
    return path
