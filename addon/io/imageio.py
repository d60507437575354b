# SPDX-License-Identifier: GPL-3.0-or-later
"""Image files through OpenImageIO, the module bundled with Blender.

Rows stay in file order (row 0 = top of the image). Writes go through
:mod:`addon.io.atomic`: the data goes to a temporary file in the destination
folder, is decoded back and compared with what was meant (OpenImageIO's PNG
writer does not report a full disk), and only then renamed over the
destination. Existing files are never replaced unless ``overwrite=True``.

Reads refuse, before opening, anything that is not a regular, non-empty,
readable file (a FIFO or ``/dev/zero`` would never end), and every read keeps
alpha unassociated: colour is never multiplied by alpha, so a height never
depends on transparency (docs/conventions.md).

OpenImageIO is imported lazily: inside Blender its bundled module is on the
path; with the bpy wheel, the project's launcher (a ``.pth`` file written by
``make venv``) or the tests put it there. This module never changes sys.path.
"""

import os
import stat
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import BumpKitError, ImageReadError, OutputWriteError
from ..core.image import height_from_pixels
from . import atomic

READ_EXTENSIONS = (".png", ".tif", ".tiff", ".exr")
WRITE_FORMATS = {"png": ".png", "tif": ".tif", "tiff": ".tif", "exr": ".exr"}
# Bit depths each format can store: 32 means float (16 in EXR means half).
FORMAT_BITS = {".png": (8, 16), ".tif": (8, 16, 32), ".tiff": (8, 16, 32), ".exr": (16, 32)}
#: Largest image read (texels x channels): 16384^2 RGBA. A header that claims
#: more is refused before any pixel memory is taken.
MAX_VALUES = 16384 * 16384 * 4
#: Written images up to this many bytes are decoded whole and compared after
#: writing; larger ones have their header and last scanline checked.
FULL_VERIFY_BYTES = 64 << 20


def oiio():
    """The OpenImageIO module, with a clear message when it is not importable."""
    module = _import_oiio()
    if module is None:
        raise BumpKitError(
            "OpenImageIO is not importable: run inside Blender 4.5 or later, or through the "
            "project's .venv (make venv adds Blender's bundled site-packages); the bpy 4.2 "
            "wheel ships no OpenImageIO module, so writing files needs a newer Blender there"
        )
    return module


def _import_oiio():
    try:
        import OpenImageIO
    except ImportError:  # the bpy 4.2 wheel bundles no OpenImageIO Python module
        return None
    return OpenImageIO


def _blender_available():
    try:
        import bpy  # noqa: F401
    except ImportError:
        return False
    return True


def _read_with_blender(path):
    """Fallback reader through Blender's own loader, for a Blender without OpenImageIO.

    Blender hands every image over as RGBA floats, so the file's channel count
    is not known here: a grey file arrives as R = G = B (its luminance is the
    grey value) and the result always has four channels, except 8-bit grey
    files. Integer files are turned back into their codes (Blender divides by
    255 or 65535 for data images); the metadata says which reader was used.
    """
    import bpy

    from ..core.texture import from_blender_rows

    ext = os.path.splitext(path)[1].lower()
    try:
        image = bpy.data.images.load(path, check_existing=False)
    except RuntimeError as exc:
        raise ImageReadError(f"{path}: cannot open image ({exc})") from exc
    try:
        image.colorspace_settings.is_data = True
        w, h = image.size
        if w == 0 or h == 0:
            raise ImageReadError(f"{path}: truncated or corrupt image (Blender read no pixels)")
        buf = np.empty(w * h * image.channels, dtype=np.float32)
        image.pixels.foreach_get(buf)
        pixels = np.ascontiguousarray(from_blender_rows(buf.reshape(h, w, image.channels)))
        is_float = bool(image.is_float)
        depth = image.depth
    finally:
        bpy.data.images.remove(image)
    if ext == ".exr":
        bits, out = 32, pixels
    elif is_float:
        # 16-bit PNG / TIFF (a 32-bit float TIFF cannot be told apart: kept as float).
        codes = np.rint(pixels * 65535.0)
        if np.all((codes >= 0) & (codes <= 65535)) and np.allclose(codes / 65535.0, pixels, atol=1e-6):
            bits, out, is_float = 16, codes.astype(np.uint16), False
        else:
            bits, out = 32, pixels
    else:
        bits, out = 8, np.rint(pixels * 255.0).astype(np.uint8)
        if depth == 8:
            out = out[:, :, :1]
    return ImageData(path=path, pixels=np.ascontiguousarray(out), bits=bits, is_float=is_float,
                     metadata={"bumpkit:reader": "blender"})


@dataclass
class ImageData:
    """Pixels of a file as stored, with what is known about them.

    ``pixels`` is ``(H, W, C)`` in file row order, dtype uint8, uint16 or
    float32 (half is widened to float32).
    """

    path: str
    pixels: np.ndarray
    bits: int
    is_float: bool
    metadata: dict = field(default_factory=dict)

    @property
    def height(self):
        return self.pixels.shape[0]

    @property
    def width(self):
        return self.pixels.shape[1]

    @property
    def channels(self):
        return self.pixels.shape[2]


_TYPE_FOR_BITS = {8: "uint8", 16: "uint16", 32: "float"}


def _native(spec_format):
    base = str(spec_format)
    if base in ("uint8", "int8"):
        return "uint8", 8, False
    if base in ("uint16", "int16"):
        return "uint16", 16, False
    if base == "half":
        return "float", 16, True
    if base in ("float", "double"):
        return "float", 32, True
    # 32-bit integer data and anything else: read as float.
    return "float", 32, True


def check_readable(path, extensions=READ_EXTENSIONS):
    """Refuse, before opening it, a path that is not a regular, non-empty,
    readable image file of a supported format (``extensions``; None: any);
    returns the path as text."""
    path = atomic.check_name(os.fspath(path))
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise ImageReadError(f"{path}: no such file") from None
    except OSError as exc:
        raise ImageReadError(atomic.describe_oserror(path, exc)) from exc
    if stat.S_ISDIR(info.st_mode):
        raise ImageReadError(f"{path}: is a folder, not an image")
    if not stat.S_ISREG(info.st_mode):
        raise ImageReadError(f"{path}: not a regular file (a FIFO, device or socket); refusing to read it")
    ext = os.path.splitext(path)[1].lower()
    if extensions is not None and ext not in extensions:
        raise ImageReadError(
            f"{path}: unsupported format {ext or '(no extension)'}; "
            f"use one of {', '.join(extensions)}"
        )
    if info.st_size == 0:
        raise ImageReadError(f"{path}: the file is empty (0 bytes)")
    if not os.access(path, os.R_OK):
        raise ImageReadError(f"{path}: permission denied")
    return path


def read_image(path, unassociated_alpha=True):
    """Read an image file as stored.

    Parameters
    ----------
    path : str or os.PathLike
    unassociated_alpha : bool
        Keep RGB independent of alpha (the default: heights and hybrid maps
        hold data, never colour multiplied by coverage). False gives
        OpenImageIO's own behaviour (RGB multiplied by alpha).

    Raises
    ------
    ImageReadError for a missing, truncated, unsupported or unreadable file.
    """
    path = check_readable(path)
    io = _import_oiio()
    if io is None and _blender_available():
        return _read_with_blender(path)
    io = oiio()
    config = io.ImageSpec()
    if unassociated_alpha:
        config.attribute("oiio:UnassociatedAlpha", 1)
    inp = io.ImageInput.open(path, config)
    if inp is None:
        msg = io.geterror() or "unknown error"
        raise ImageReadError(f"{path}: cannot open image ({_one_line(msg)})")
    try:
        spec = inp.spec()
        if spec.width <= 0 or spec.height <= 0 or spec.nchannels <= 0:
            raise ImageReadError(f"{path}: the image is empty")
        if spec.width * spec.height * spec.nchannels > MAX_VALUES:
            raise ImageReadError(
                f"{path}: the header claims {spec.width} x {spec.height} x {spec.nchannels} values, "
                f"more than the {MAX_VALUES} BumpKit reads; refusing to read it")
        fmt, bits, is_float = _native(spec.format)
        pixels = inp.read_image(0, 0, 0, spec.nchannels, fmt)
        err = inp.geterror() if inp.has_error else ""
        if pixels is None or err:
            raise ImageReadError(f"{path}: truncated or corrupt image ({_one_line(err or 'read failed')})")
        metadata = {}
        for attr in spec.extra_attribs:
            try:
                metadata[attr.name] = attr.value
            except Exception:  # noqa: BLE001 - exotic attribute types are skipped
                continue
    finally:
        inp.close()
        io.geterror()  # clear any pending global message
    pixels = np.asarray(pixels)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    if is_float:
        pixels = pixels.astype(np.float32, copy=False)
    return ImageData(path=path, pixels=np.ascontiguousarray(pixels), bits=bits,
                     is_float=is_float, metadata=metadata)


def image_channels(path):
    """The channel count in a file's header (nothing else is read)."""
    path = check_readable(path)
    io = oiio()
    inp = io.ImageInput.open(path)
    if inp is None:
        raise ImageReadError(f"{path}: cannot open image ({_one_line(io.geterror())})")
    try:
        return inp.spec().nchannels
    finally:
        inp.close()


def read_height(path, channel=None):
    """Height in [0, 1], float32 ``(H, W)`` in file row order (alpha never multiplied in)."""
    data = read_image(path, unassociated_alpha=True)
    return height_from_pixels(data.pixels, channel=channel, name=os.fspath(path))


def output_extension(path):
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext not in FORMAT_BITS:
        raise BumpKitError(
            f"{path}: cannot write {ext or '(no extension)'}; use .png, .tif or .exr"
        )
    return ext


def check_bits(path, bits):
    """Raise BumpKitError if the file format cannot store ``bits``."""
    ext = output_extension(path)
    if bits not in FORMAT_BITS[ext]:
        allowed = ", ".join(str(b) for b in FORMAT_BITS[ext])
        raise BumpKitError(f"{path}: {ext} cannot store {bits}-bit data (allowed: {allowed})")


def check_writable(path, overwrite=False):
    """Refuse an output that may not or cannot be written (see :func:`atomic.check_writable`)."""
    atomic.check_writable(path, overwrite)


def encoded(path, pixels, bits):
    """``(data (H, W, C), type name)`` of what will be stored for ``pixels``."""
    ext = output_extension(path)
    pixels = np.asarray(pixels)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    h, w, _c = pixels.shape
    if h == 0 or w == 0:
        raise BumpKitError(f"{path}: refusing to write an empty image")
    if bits == 32 or (ext == ".exr"):
        data = pixels.astype(np.float32, copy=False)
        type_name = "half" if (ext == ".exr" and bits == 16) else "float"
    else:
        target = np.uint8 if bits == 8 else np.uint16
        if pixels.dtype == target:
            data = pixels
        elif np.issubdtype(pixels.dtype, np.floating):
            top = 255.0 if bits == 8 else 65535.0
            data = np.rint(np.clip(pixels, 0.0, 1.0) * top).astype(target)
        else:
            raise BumpKitError(f"{path}: cannot store {pixels.dtype} data as {bits}-bit")
        type_name = _TYPE_FOR_BITS[bits]
    return data, type_name


def _encode(tmp, spec, data):
    """Write ``data`` to ``tmp`` with OpenImageIO; False (and the message) when it says it failed."""
    io = oiio()
    out = io.ImageOutput.create(tmp)
    if out is None:
        return False, io.geterror().strip()
    if not out.open(tmp, spec):
        return False, out.geterror().strip()
    # In blocks of rows: a whole-image write makes OpenImageIO hold a
    # second copy of the image (about +70 MiB for a 4096^2 16-bit RGB PNG).
    h, w, c = data.shape
    ok = True
    step = max(1, (1 << 22) // max(1, w * c * data.itemsize))
    for y0 in range(0, h, step):
        y1 = min(h, y0 + step)
        ok = out.write_scanlines(y0, y1, 0, np.ascontiguousarray(data[y0:y1]))
        if not ok:
            break
    ok = out.close() and ok
    return ok, ("" if ok else out.geterror().strip())


def _one_line(message):
    """OpenImageIO's messages on one line (a log keeps one line per failure)."""
    return " ".join((message or "").split())


def _verify(path, tmp, data, type_name, unassociated_alpha):
    """Decode ``tmp`` back and compare with ``data`` (whole, or header + last row
    for big images; values only where the round trip is exact: not for
    associated alpha); raises OutputWriteError naming ``path``."""
    io = oiio()
    h, w, c = data.shape
    config = io.ImageSpec()
    if unassociated_alpha:
        config.attribute("oiio:UnassociatedAlpha", 1)
    inp = io.ImageInput.open(tmp, config)
    if inp is None:
        raise OutputWriteError(f"{path}: the written file does not read back "
                               f"({_one_line(io.geterror())}; disk full?)")
    try:
        spec = inp.spec()
        if (spec.width, spec.height, spec.nchannels) != (w, h, c):
            raise OutputWriteError(f"{path}: the written file reads back as {spec.width} x {spec.height} "
                                   f"x {spec.nchannels}, not {w} x {h} x {c}")
        fmt = "float" if type_name in ("half", "float") else type_name
        if data.nbytes <= FULL_VERIFY_BYTES:
            back, expected = inp.read_image(0, 0, 0, c, fmt), data
        else:
            back, expected = inp.read_scanline(h - 1, 0, fmt), data[h - 1]
        err = inp.geterror() if inp.has_error else ""
    finally:
        inp.close()
        io.geterror()
    if back is None or err:
        raise OutputWriteError(f"{path}: the written file is truncated or corrupt "
                               f"({_one_line(err or 'read failed')}; disk full?)")
    if c in (2, 4) and not unassociated_alpha:
        # Associated alpha: the writer divides colour by alpha and the reader
        # multiplies it back, which is not exact; a whole decode is the check.
        return
    if type_name == "half":
        expected = expected.astype(np.float16).astype(np.float32)
    back = np.asarray(back).reshape(np.shape(expected))
    if not np.array_equal(back, expected, equal_nan=np.issubdtype(back.dtype, np.floating)):
        raise OutputWriteError(f"{path}: the written file does not read back as written (disk full?)")


def image_writer(path, pixels, bits=8, metadata=None, unassociated_alpha=False):
    """``(write(tmp), verify(tmp))`` for :func:`atomic.outputs`; checks everything first."""
    path = os.fspath(path)
    check_bits(path, bits)
    data, type_name = encoded(path, pixels, bits)
    h, w, c = data.shape
    ext = output_extension(path)
    io = oiio()
    spec = io.ImageSpec(w, h, c, type_name)
    if c == 4:
        spec.alpha_channel = 3
    elif c == 2:
        spec.alpha_channel = 1
    if unassociated_alpha:
        spec.attribute("oiio:UnassociatedAlpha", 1)
    if ext == ".exr":
        spec.attribute("compression", "zip")
    for key, value in (metadata or {}).items():
        spec.attribute(str(key), value if isinstance(value, (int, float)) else str(value))

    def write(tmp):
        ok, message = _encode(tmp, spec, data)
        if not ok:
            raise OutputWriteError(f"{path}: write failed ({_one_line(message) or 'no reason given'}; disk full?)")

    def verify(tmp):
        _verify(path, tmp, data, type_name, unassociated_alpha)

    return write, verify


def write_image(path, pixels, bits=8, overwrite=False, metadata=None, unassociated_alpha=False):
    """Write ``pixels`` atomically, verified by a read-back before the rename.

    Parameters
    ----------
    path : str or os.PathLike; the format follows the extension.
    pixels : ndarray (H, W) or (H, W, C), file row order. Integer arrays of the
        target depth are written as they are; float arrays are written as
        float (bits 32, or half for EXR with bits 16), or, for integer depths,
        must already be in [0, 1] and are rounded to the nearest code.
    bits : 8, 16 or 32
    metadata : dict of str to str/int/float, stored in the file's header.
    unassociated_alpha : bool
        Store RGB as given, not divided by alpha (alpha is data).

    Raises
    ------
    OutputWriteError (full disk, permissions, a folder in the way, ...),
    OutputExistsError; the destination is untouched then.
    """
    path = os.fspath(path)
    check_bits(path, bits)
    check_writable(path, overwrite)
    write, verify = image_writer(path, pixels, bits, metadata, unassociated_alpha)
    with atomic.outputs([path], overwrite, verify=[verify]) as (tmp,):
        write(tmp)
    return path
