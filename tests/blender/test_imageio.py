# SPDX-License-Identifier: GPL-3.0-or-later
"""Image files through OpenImageIO (addon/io/imageio.py): formats, rows, atomic writes, refusals."""

import os

import bpy
import numpy as np
import pytest

from addon.io import imageio
from addon.core.errors import BumpKitError, ImageReadError, InvalidImageError, OutputExistsError
from addon.core.image import height_from_pixels

CASES = [(".png", 8), (".png", 16), (".tif", 8), (".tif", 16), (".tif", 32), (".exr", 16), (".exr", 32)]


def sample(shape, bits, seed=0):
    rng = np.random.default_rng(seed)
    if bits == 8:
        return rng.integers(0, 256, shape, dtype=np.uint8)
    if bits == 16:
        return rng.integers(0, 65536, shape, dtype=np.uint16)
    return rng.standard_normal(shape).astype(np.float32)


@pytest.mark.parametrize("ext,bits", CASES)
@pytest.mark.parametrize("channels", [1, 2, 3, 4])
def test_round_trip(tmp_path, ext, bits, channels):
    is_float = ext == ".exr" or bits == 32
    if is_float and bits == 16:
        # Half: values that half stores exactly.
        pixels = (np.random.default_rng(1).integers(-2048, 2048, (9, 13, channels)) / 64).astype(np.float32)
    else:
        pixels = sample((9, 13, channels), 32 if is_float else bits)
    if channels in (2, 4) and not is_float:
        pixels[..., -1] = np.maximum(pixels[..., -1], 1)  # no zero alpha in a plain (associated) file
    path = tmp_path / f"img{ext}"
    imageio.write_image(path, pixels, bits=bits, unassociated_alpha=True)
    data = imageio.read_image(path, unassociated_alpha=True)
    assert data.pixels.shape == (9, 13, channels)
    assert data.bits == bits and data.is_float == is_float
    assert data.pixels.dtype == pixels.dtype
    assert np.array_equal(data.pixels, pixels)


def test_hybrid_alpha_is_data_not_coverage(tmp_path):
    # A texel with alpha 0 keeps its RGB (unassociated alpha both ways).
    px = np.zeros((4, 4, 4), np.uint16)
    px[..., 0] = 40000
    px[..., 1] = 20000
    px[..., 2] = 65535
    px[0, 0, 3] = 0
    px[1:, :, 3] = 30000
    path = tmp_path / "h.png"
    imageio.write_image(path, px, bits=16, unassociated_alpha=True)
    back = imageio.read_image(path, unassociated_alpha=True).pixels
    assert np.array_equal(back, px)
    tif = tmp_path / "h.tif"
    imageio.write_image(tif, px, bits=16, unassociated_alpha=True)
    assert np.array_equal(imageio.read_image(tif, unassociated_alpha=True).pixels, px)


def test_rows_in_file_order_checked_by_blender(tmp_path, clean_blender):
    # Row 0 of our arrays is the top of the file. Blender's pixels start at the
    # bottom row: its first row must equal our last one.
    px = np.zeros((6, 5), np.uint8)
    px[0] = 255  # the top row is white
    px[-1] = 10
    path = tmp_path / "rows.png"
    imageio.write_image(path, px, bits=8)
    data = imageio.read_image(path)
    assert (data.pixels[0, :, 0] == 255).all() and (data.pixels[-1, :, 0] == 10).all()
    img = bpy.data.images.load(str(path))
    buf = np.empty(6 * 5 * 4, np.float32)
    img.pixels.foreach_get(buf)
    blender_rows = buf.reshape(6, 5, 4)
    assert np.allclose(blender_rows[0, :, 0], 10 / 255)  # Blender row 0 = bottom of the file
    assert np.allclose(blender_rows[-1, :, 0], 1.0)


def test_atomic_write_leaves_no_temp_files(tmp_path):
    imageio.write_image(tmp_path / "a.png", sample((8, 8, 3), 8), bits=8)
    imageio.write_image(tmp_path / "a.exr", sample((8, 8, 3), 32), bits=32)
    assert sorted(os.listdir(tmp_path)) == ["a.exr", "a.png"]
    # A failing write (bits the format cannot hold, or bad data) leaves nothing behind.
    with pytest.raises(BumpKitError):
        imageio.write_image(tmp_path / "b.png", sample((8, 8, 3), 8).astype(np.int64), bits=8)
    assert sorted(os.listdir(tmp_path)) == ["a.exr", "a.png"]


def test_refuses_existing_file_byte_for_byte(tmp_path):
    path = tmp_path / "keep.png"
    imageio.write_image(path, sample((8, 8, 3), 8, seed=1), bits=8)
    before = path.read_bytes()
    with pytest.raises(OutputExistsError, match="exists"):
        imageio.write_image(path, sample((8, 8, 3), 8, seed=2), bits=8)
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["keep.png"]
    imageio.write_image(path, sample((8, 8, 3), 8, seed=2), bits=8, overwrite=True)
    assert path.read_bytes() != before


@pytest.mark.parametrize("ext,bits", [(".png", 32), (".exr", 8), (".jpg", 8)])
def test_refuses_bits_the_format_cannot_store(tmp_path, ext, bits):
    with pytest.raises(BumpKitError, match="cannot"):
        imageio.write_image(tmp_path / f"x{ext}", sample((4, 4), 8), bits=bits)
    assert os.listdir(tmp_path) == []


def test_missing_file(tmp_path):
    with pytest.raises(ImageReadError, match="no such file") as exc:
        imageio.read_image(tmp_path / "nope.png")
    assert "nope.png" in str(exc.value)


def test_truncated_file(tmp_path):
    path = tmp_path / "cut.png"
    imageio.write_image(path, sample((64, 64, 3), 16), bits=16)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ImageReadError) as exc:
        imageio.read_image(path)
    assert "cut.png" in str(exc.value)


def test_unsupported_and_garbage(tmp_path):
    bmp = tmp_path / "x.bmp"
    bmp.write_bytes(b"BM" + b"\0" * 64)
    with pytest.raises(ImageReadError, match="unsupported format"):
        imageio.read_image(bmp)
    fake = tmp_path / "x.png"
    fake.write_text("not an image")
    with pytest.raises(ImageReadError, match="x.png"):
        imageio.read_image(fake)


def test_empty_inputs(tmp_path):
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    with pytest.raises(ImageReadError, match="empty.png"):
        imageio.read_image(empty)
    with pytest.raises(InvalidImageError, match="empty"):
        height_from_pixels(np.zeros((0, 4), np.uint8))
    with pytest.raises(BumpKitError, match="empty"):
        imageio.write_image(tmp_path / "z.png", np.zeros((0, 3), np.uint8), bits=8)


def test_nan_and_inf_counted(tmp_path):
    px = np.full((5, 6), 0.5, np.float32)
    px[0, 0] = np.nan
    px[1, 2] = np.nan
    px[3, 3] = np.inf
    path = tmp_path / "bad.exr"
    imageio.write_image(path, px, bits=32)
    with pytest.raises(InvalidImageError) as exc:
        imageio.read_height(path)
    msg = str(exc.value)
    assert "bad.exr" in msg and "3 texel" in msg and "2 NaN" in msg and "1 infinite" in msg


def test_read_height_conventions(tmp_path):
    # Integers divided by the largest code; RGB -> Rec.709 luminance; --channel picks one.
    rgb = np.zeros((2, 2, 3), np.uint16)
    rgb[..., 0] = 65535
    path = tmp_path / "rgb.png"
    imageio.write_image(path, rgb, bits=16)
    assert np.allclose(imageio.read_height(path), 0.2126, atol=1e-6)
    assert np.allclose(imageio.read_height(path, channel="R"), 1.0)
    assert np.allclose(imageio.read_height(path, channel="G"), 0.0)
    grey = tmp_path / "g.png"
    imageio.write_image(grey, np.array([[0, 255], [51, 102]], np.uint8), bits=8)
    assert np.allclose(imageio.read_height(grey), [[0, 1], [0.2, 0.4]], atol=1e-7)
    with pytest.raises(InvalidImageError, match="channel"):
        imageio.read_height(grey, channel="B")
