# SPDX-License-Identifier: GPL-3.0-or-later
"""Generate the sample height maps in samples/ with the project's own numpy code.

    .venv/bin/python tools/make_samples.py [--out-dir samples] [--size 512] [--overwrite]

Writes 16-bit single-channel PNGs (white = high, conventions.md) through
``addon.io.imageio.write_image``: bricks.png, cobblestones.png, rivets.png (all
tileable: every feature is laid out on a periodic lattice and every blur wraps)
and text.png (embossed "BUMP" and "KIT" on two lines, drawn with the small bitmap
font below).
The random parts use a fixed seed, so reruns give identical files.
"""

import argparse
import os
import sys

import numpy as np

from paths import ROOT  # noqa: E402 - sets sys.path for addon and Blender's bundled modules

from addon.io.imageio import write_image  # noqa: E402

SEED = 20261213


def periodic_blur(img, sigma):
    """Gaussian blur with wrap-around edges (keeps tileable maps tileable).

    img : (H, W) float; sigma in texels. Done in the Fourier domain: the
    transform of a Gaussian is a Gaussian, and the FFT is periodic by nature.
    """
    if sigma <= 0:
        return img
    h, w = img.shape
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.rfftfreq(w)[None, :]
    kernel = np.exp(-2.0 * (np.pi * sigma) ** 2 * (fx * fx + fy * fy))
    return np.fft.irfft2(np.fft.rfft2(img) * kernel, s=img.shape)


def smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def value_noise(size, cells, rng):
    """Tileable smooth noise in [0, 1], (size, size): a periodic random lattice, bicubic-smoothed."""
    lattice = rng.random((cells, cells))
    coord = np.arange(size) * cells / size
    i0 = np.floor(coord).astype(int)
    f = coord - i0
    f = f * f * (3 - 2 * f)
    i1 = (i0 + 1) % cells
    a = lattice[i0[:, None], i0[None, :]]
    b = lattice[i0[:, None], i1[None, :]]
    c = lattice[i1[:, None], i0[None, :]]
    d = lattice[i1[:, None], i1[None, :]]
    fy, fx = f[:, None], f[None, :]
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


def normalise(h, low=0.0, high=1.0):
    h = (h - h.min()) / max(float(h.max() - h.min()), 1e-12)
    return low + (high - low) * h


def bricks(size=512, rng=None):
    """Running-bond brick wall: 4 bricks per row, 8 rows, bevelled bricks, recessed mortar.

    Returns (size, size) float64 in [0, 1]. Every second row shifts by half a
    brick; 8 rows keep the pattern periodic in both directions.
    """
    rng = rng or np.random.default_rng(SEED)
    cols, rows = 4, 8
    bw, bh = size / cols, size / rows
    mortar = size / 80.0
    y, x = np.mgrid[0:size, 0:size] + 0.5
    row = np.floor(y / bh).astype(int)
    xs = x + (row % 2) * bw / 2.0
    col = np.floor(xs / bw).astype(int) % cols
    # Distance (texels) from each texel to its brick's nearest edge.
    dx = np.minimum(np.mod(xs, bw), bw - np.mod(xs, bw))
    dy = np.minimum(np.mod(y, bh), bh - np.mod(y, bh))
    edge = np.minimum(dx, dy) - mortar / 2.0
    bevel = smoothstep(0.0, 2.5 * mortar, edge)
    # Each brick sits at its own height and is slightly rough.
    per_brick = rng.uniform(0.85, 1.0, size=(rows, cols))[row % rows, col]
    rough = value_noise(size, 32, rng)
    h = 0.25 + bevel * (per_brick - 0.25 - 0.08 * rough)
    h = h + 0.03 * (1 - bevel) * value_noise(size, 64, rng)  # grainy mortar
    return normalise(periodic_blur(h, 0.8))


def cobblestones(size=512, rng=None, n_stones=48):
    """Rounded stones in a periodic Voronoi pattern (distance to the cell border makes the dome)."""
    rng = rng or np.random.default_rng(SEED + 1)
    # Jittered grid of seeds: even coverage, no huge cells.
    g = int(np.ceil(np.sqrt(n_stones)))
    gy, gx = np.mgrid[0:g, 0:g]
    pts = (np.stack([gy.ravel(), gx.ravel()], 1) + rng.uniform(0.15, 0.85, (g * g, 2))) * (size / g)
    y, x = np.mgrid[0:size, 0:size] + 0.5
    f1 = np.full((size, size), np.inf)
    f2 = np.full((size, size), np.inf)
    for py, px in pts:  # one vectorised pass per stone (tens), not per texel
        ddy = np.abs(y - py)
        ddx = np.abs(x - px)
        ddy = np.minimum(ddy, size - ddy)  # periodic distance: the map tiles
        ddx = np.minimum(ddx, size - ddx)
        d = np.hypot(ddy, ddx)
        f2 = np.where(d < f1, f1, np.minimum(f2, d))
        f1 = np.minimum(f1, d)
    border = (f2 - f1) / 2.0  # texels to the bisector with the nearest neighbour
    cell = size / g
    dome = np.sqrt(np.clip(border / (0.32 * cell), 0.0, 1.0))
    h = dome * (0.9 + 0.1 * value_noise(size, 16, rng)) - 0.05 * value_noise(size, 128, rng) * dome
    return normalise(periodic_blur(h, 1.0))


def rivets(size=512, per_side=8):
    """Riveted steel plate: panel seams every half tile, a grid of domed rivets."""
    y, x = np.mgrid[0:size, 0:size] + 0.5
    pitch = size / per_side
    # Rivet centres sit in the middle of each pitch cell.
    ry = np.mod(y, pitch) - pitch / 2.0
    rx = np.mod(x, pitch) - pitch / 2.0
    radius = pitch * 0.22
    r = np.hypot(ry, rx) / radius
    dome = np.sqrt(np.clip(1.0 - r * r, 0.0, 1.0))
    # Panel seams (grooves) on the lines between rivet rows, twice per tile.
    half = size / 2.0
    to_seam = np.minimum(np.abs(np.mod(y + half / 2.0, half) - half / 2.0),
                         np.abs(np.mod(x + half / 2.0, half) - half / 2.0))
    groove = 1.0 - smoothstep(1.0, 3.0, to_seam)
    h = 0.5 + 0.5 * dome - 0.3 * groove
    return normalise(periodic_blur(h, 0.7))


# A 5 x 7 bitmap font: each glyph is 7 rows of 5 bits, most significant bit on the left.
FONT = {
    "A": (0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11),
    "B": (0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E),
    "C": (0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E),
    "D": (0x1E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1E),
    "E": (0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F),
    "I": (0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E),
    "K": (0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11),
    "L": (0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F),
    "M": (0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11),
    "N": (0x11, 0x19, 0x15, 0x13, 0x11, 0x11, 0x11),
    "O": (0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E),
    "P": (0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10),
    "R": (0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11),
    "S": (0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E),
    "T": (0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04),
    "U": (0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E),
    "X": (0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11),
    " ": (0, 0, 0, 0, 0, 0, 0),
}


def glyph_mask(text):
    """Boolean (7, 6 * len(text) - 1) bitmap of ``text`` (one blank column between glyphs)."""
    cols = []
    for i, ch in enumerate(text.upper()):
        rows = FONT.get(ch)
        if rows is None:
            raise ValueError(f"no glyph for {ch!r}; the font has {''.join(sorted(FONT))}")
        bits = (np.array(rows)[:, None] >> np.arange(4, -1, -1)[None, :]) & 1
        cols.append(bits.astype(bool))
        if i < len(text) - 1:
            cols.append(np.zeros((7, 1), bool))
    return np.concatenate(cols, axis=1)


def text(size=512, lines=("BUMP", "KIT")):
    """Embossed letters on a flat plate with a raised border; (size, size) in [0, 1]."""
    canvas = np.zeros((size, size), bool)
    line_h = size // (len(lines) + 1)
    for n, line in enumerate(lines):
        mask = glyph_mask(line)
        scale = max(1, min(line_h // 8, (size - size // 8) // mask.shape[1]))
        big = np.kron(mask, np.ones((scale, scale), bool))  # nearest-neighbour upscale
        top = int((n + 0.5) * size / len(lines) - big.shape[0] / 2)
        left = (size - big.shape[1]) // 2
        canvas[top:top + big.shape[0], left:left + big.shape[1]] = big
    # Emboss: a soft shoulder from blurring the hard mask, clipped to a flat top.
    soft = periodic_blur(canvas.astype(float), size / 160.0)
    letters = smoothstep(0.1, 0.7, soft)
    y, x = np.mgrid[0:size, 0:size] + 0.5
    edge = np.minimum(np.minimum(x, size - x), np.minimum(y, size - y))
    frame = smoothstep(size / 40.0, size / 40.0 + 3.0, edge) * (1 - smoothstep(size / 20.0, size / 20.0 + 3.0, edge))
    return np.clip(0.3 + 0.7 * np.maximum(letters, frame), 0.0, 1.0)


SAMPLES = {
    "bricks": bricks,
    "cobblestones": cobblestones,
    "rivets": rivets,
    "text": text,
}


def make_all(out_dir, size=512, overwrite=False, names=None):
    """Write the samples; returns the list of written paths."""
    os.makedirs(out_dir, exist_ok=True)
    written = []
    for name in names or SAMPLES:
        h = SAMPLES[name](size)
        path = os.path.join(out_dir, name + ".png")
        write_image(path, h.astype(np.float32), bits=16, overwrite=overwrite,
                    metadata={"Software": "BumpKit tools/make_samples.py"})
        os.chmod(path, 0o644)  # the atomic writer's temp file is private; samples are shared files
        written.append(path)
        print(f"wrote {path} ({size}x{size}, 16-bit)")
    return written


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", default=os.path.join(ROOT, "samples"))
    parser.add_argument("--size", type=int, default=512)
    parser.add_argument("--overwrite", action="store_true", help="replace existing files")
    parser.add_argument("names", nargs="*", help="which samples: " + ", ".join(SAMPLES) + " (default: all)")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in SAMPLES]
    if unknown:
        parser.error(f"unknown sample(s) {', '.join(unknown)}; choose from {', '.join(SAMPLES)}")
    try:
        make_all(args.out_dir, args.size, args.overwrite, args.names or None)
    except Exception as exc:  # noqa: BLE001 - a clear one-line message for the user
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
