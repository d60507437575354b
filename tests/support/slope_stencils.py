# SPDX-License-Identifier: GPL-3.0-or-later
"""The per-texel slope stencils of docs/conventions.md ("Height to normal"), for float64 references.

numpy only (the core tests use it). The references differ in how they reach a
neighbour (index arithmetic, padding); the stencils are written once here.
"""


def stencil_slopes(at, method):
    """``(b_s, b_t)`` of ``method`` from ``at(dr, dc)``, the height ``dr`` rows down and ``dc`` columns
    right of every texel (``dr = -1``: the row above, t + 1)."""
    if method == "forward":
        return at(0, 1) - at(0, 0), at(-1, 0) - at(0, 0)
    if method == "central":
        return (at(0, 1) - at(0, -1)) / 2, (at(-1, 0) - at(1, 0)) / 2
    a, b, den = (1, 2, 8) if method == "sobel" else (3, 10, 32)
    bs = (a * (at(-1, 1) - at(-1, -1)) + b * (at(0, 1) - at(0, -1)) + a * (at(1, 1) - at(1, -1))) / den
    bt = (a * (at(-1, -1) - at(1, -1)) + b * (at(-1, 0) - at(1, 0)) + a * (at(-1, 1) - at(1, 1))) / den
    return bs, bt
