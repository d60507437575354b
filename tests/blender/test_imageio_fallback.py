# SPDX-License-Identifier: GPL-3.0-or-later
"""The Blender reader used where no OpenImageIO module exists (the bpy 4.2 wheel).

Files are written with OpenImageIO, then read once with OpenImageIO and once
with the fallback (OpenImageIO hidden): the heights must agree, integer files
code for code.
"""

import numpy as np
import pytest

from addon.io import imageio
from addon.core.errors import ImageReadError

CASES = [(".png", 8), (".png", 16), (".tif", 8), (".tif", 16), (".exr", 32), (".exr", 16)]


@pytest.fixture
def no_oiio(monkeypatch):
    monkeypatch.setattr(imageio, "_import_oiio", lambda: None)


@pytest.mark.parametrize("ext,bits", CASES)
@pytest.mark.parametrize("channels", [1, 3, 4])
def test_fallback_heights_equal_oiio(tmp_path, monkeypatch, ext, bits, channels):
    rng = np.random.default_rng(bits * 10 + channels)
    pixels = rng.random((6, 9, channels)).astype(np.float32)
    if channels == 4:
        pixels[..., 3] = 1.0  # Blender premultiplies partly transparent pixels on load
    path = str(tmp_path / f"h{ext}")
    imageio.write_image(path, pixels, bits=bits)
    expected = imageio.read_height(path)
    monkeypatch.setattr(imageio, "_import_oiio", lambda: None)
    data = imageio.read_image(path)
    assert data.metadata.get("bumpkit:reader") == "blender"
    got = imageio.read_height(path)
    assert got.shape == expected.shape
    # Integer codes come back exactly; grey files arrive as R = G = B, whose Rec.709 luminance
    # equals the grey value up to float rounding.
    tol = 2e-6 if ext != ".exr" else 1e-6
    assert np.max(np.abs(got - expected)) <= tol
    if ext != ".exr":
        assert data.bits == bits and data.pixels.dtype == (np.uint8 if bits == 8 else np.uint16)


def test_fallback_keeps_rows_in_file_order(tmp_path, monkeypatch):
    ramp = np.linspace(1.0, 0.0, 8, dtype=np.float32)[:, None].repeat(5, axis=1)  # top row white
    path = str(tmp_path / "ramp.png")
    imageio.write_image(path, ramp, bits=16)
    monkeypatch.setattr(imageio, "_import_oiio", lambda: None)
    height = imageio.read_height(path)
    assert height[0, 0] == pytest.approx(1.0) and height[-1, 0] == pytest.approx(0.0)
    assert np.all(np.diff(height[:, 2]) < 0)


def test_fallback_refuses_missing_and_garbage(tmp_path, no_oiio):
    with pytest.raises(ImageReadError, match="no such file"):
        imageio.read_image(str(tmp_path / "missing.png"))
    bad = tmp_path / "garbage.png"
    bad.write_bytes(b"not an image at all" * 10)
    with pytest.raises(ImageReadError):
        imageio.read_image(str(bad))
