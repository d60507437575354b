# SPDX-License-Identifier: GPL-3.0-or-later
"""Minimal PNG encoder for test inputs OpenImageIO cannot write (palette + tRNS).

PNG (ISO/IEC 15948): signature, IHDR, PLTE, tRNS, IDAT (zlib, filter 0 per row), IEND.
"""

import struct
import zlib

import numpy as np


def _chunk(kind, data):
    body = kind + data
    return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)


def palette_png(path, indices, palette_rgb, palette_alpha):
    """Write an 8-bit palette PNG: ``indices`` (H, W) uint8, palette (N, 3), alpha (N,)."""
    indices = np.asarray(indices, dtype=np.uint8)
    h, w = indices.shape
    raw = b"".join(b"\x00" + indices[y].tobytes() for y in range(h))
    data = b"\x89PNG\r\n\x1a\n"
    data += _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 3, 0, 0, 0))
    data += _chunk(b"PLTE", np.asarray(palette_rgb, dtype=np.uint8).tobytes())
    data += _chunk(b"tRNS", np.asarray(palette_alpha, dtype=np.uint8).tobytes())
    data += _chunk(b"IDAT", zlib.compress(raw))
    data += _chunk(b"IEND", b"")
    with open(path, "wb") as fh:
        fh.write(data)


def huge_header_png(path, width=100000, height=100000):
    """A tiny PNG whose header claims an enormous grey image (the data is one row)."""
    data = b"\x89PNG\r\n\x1a\n"
    data += _chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
    data += _chunk(b"IDAT", zlib.compress(b"\x00" * 64))
    data += _chunk(b"IEND", b"")
    with open(path, "wb") as fh:
        fh.write(data)
