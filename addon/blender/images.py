# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender images <-> numpy arrays in file row order.

Blender stores ``Image.pixels`` bottom row first; the arrays of BumpKit are in
file order (row 0 = top, ``t = 1``). The flip goes through
``core.texture.to_blender_rows`` / ``from_blender_rows``, the one place of the
code that flips rows. Data images (height, normal, distance) get the
Non-Color colour space so that Blender never colour-manages them.
"""

import os

import bpy
import numpy as np

from ..core.errors import ImageReadError, InvalidImageError, OutputExistsError
from ..core.image import height_from_pixels
from ..io import imageio
from ..core.texture import from_blender_rows, to_blender_rows

NON_COLOR = "Non-Color"


def set_non_color(image):
    """Mark an image as data (Non-Color).

    An image that is Non-Color already is left alone: setting the colour space of an image
    made in Blender (source GENERATED: a bake, a hybrid's height) regenerates it, blank
    (measured with bpy 5.0.1: its pixels render as 0 afterwards, alpha as 1).
    """
    settings = image.colorspace_settings
    if settings.is_data and settings.name == NON_COLOR:
        return
    image.colorspace_settings.is_data = True
    try:
        image.colorspace_settings.name = NON_COLOR
    except TypeError:  # pragma: no cover - a config without the name
        pass


def image_to_array(image):
    """Pixels of a Blender image, float32 ``(H, W, 4)`` in file row order.

    Blender gives every image four channels; for a float image the values are
    as stored, for a byte image they are codes / 255.
    """
    w, h = image.size
    if w == 0 or h == 0:
        # A datablock whose file is missing has size (0, 0).
        source = image.filepath_raw or image.name
        raise ImageReadError(f"image {image.name!r} has no pixels (file {source!r} missing or unreadable)")
    channels = image.channels
    buf = np.empty(w * h * channels, dtype=np.float32)
    image.pixels.foreach_get(buf)
    return np.ascontiguousarray(from_blender_rows(buf.reshape(h, w, channels)))


def file_of_image(image):
    """The file an image was loaded from, when its pixels are still that file's
    (unpacked, not edited, a format BumpKit reads); else None."""
    from ..io import imageio

    if image.source != "FILE" or image.packed_file is not None or image.is_dirty:
        return None
    path = bpy.path.abspath(image.filepath_raw or image.filepath, library=image.library)
    if not path or not os.path.isfile(path):
        return None
    if os.path.splitext(path)[1].lower() not in imageio.READ_EXTENSIONS:
        return None
    return path


def height_from_image(image, channel=None, source=None):
    """Height in [0, 1] (float32 ``(H, W)``, file order) of a Blender image.

    An image that still holds its file's pixels is read from the file (exact
    codes, whatever its colour space; alpha unassociated). Otherwise its
    pixels are used: Blender hands them over as stored, colour never
    multiplied by alpha, whatever the image's alpha mode (tested for
    Straight, Premultiplied, Channel Packed and None). Blender images always
    have RGBA; an image whose file has one channel carries it in R=G=B, so
    the luminance equals that channel. Alpha enters only with ``channel="A"``.

    ``source``: None, or a list that gets ``"file"`` or ``"pixels"`` appended.
    """
    from ..io import imageio

    path = file_of_image(image)
    if path is not None:
        data = imageio.read_image(path, unassociated_alpha=True)
        if source is not None:
            source.append("file")
        return height_from_pixels(data.pixels, channel=channel, name=path)
    pixels = image_to_array(image)
    if channel is None and pixels.shape[2] >= 3:
        pixels = pixels[:, :, :3]
    if source is not None:
        source.append("pixels")
    return height_from_pixels(pixels, channel=channel, name=f"image {image.name!r}")


#: Custom property of an image BumpKit baked: what it was baked from (a user's image has none).
BAKED_PROP = "bumpkit_baked_from"


def array_to_image(name, pixels, float_buffer=False, non_color=True, alpha_mode=None, overwrite=False):
    """Create (or, with ``overwrite``, refill) a Blender image from an array.

    Parameters
    ----------
    name : str
        Datablock name. An existing image of this name is never replaced
        unless ``overwrite`` is True (then its pixels are replaced in place, so
        materials that use it keep working).
    pixels : ndarray (H, W) or (H, W, C), float in [0, 1] (or any float for a
        float buffer), file row order. Missing channels: grey is spread to RGB,
        alpha is 1.
    float_buffer : bool
        32-bit float pixels instead of 8-bit.
    alpha_mode : None or a Blender alpha mode ('CHANNEL_PACKED' for hybrid maps).

    The image is packed (:func:`keep_with_file`), so it is saved with the .blend.
    """
    pixels = np.asarray(pixels, dtype=np.float32)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    h, w, c = pixels.shape
    rgba = np.ones((h, w, 4), dtype=np.float32)
    if c == 1:
        rgba[:, :, :3] = pixels
    elif c == 2:
        rgba[:, :, :3] = pixels[:, :, :1]
        rgba[:, :, 3] = pixels[:, :, 1]
    else:
        rgba[:, :, :c] = pixels[:, :, :4]
    existing = bpy.data.images.get(name)
    if existing is not None and not overwrite:
        raise OutputExistsError(f"image {name!r} already exists; refusing to replace it")
    if existing is not None and tuple(existing.size) == (w, h) and existing.is_float == float_buffer:
        image = existing
    else:
        if existing is not None:
            existing.name = name + ".bumpkit-old"
        image = bpy.data.images.new(name, w, h, alpha=True, float_buffer=float_buffer)
        if existing is not None:
            existing.user_remap(image)
            bpy.data.images.remove(existing)
            image.name = name
    if non_color:
        set_non_color(image)
    if alpha_mode is not None:
        image.alpha_mode = alpha_mode
    image.pixels.foreach_set(np.ascontiguousarray(to_blender_rows(rgba)).ravel())
    image.update()
    keep_with_file(image)
    return image


def keep_with_file(image):
    """Pack ``image``'s pixels into the .blend (again, after a refill): a generated image's pixels
    are not saved with the file, so a bake would come back black when the file is opened again.
    Float images pack as OpenEXR (32-bit), byte images as PNG; both keep the values exactly."""
    try:
        image.pack()
    except RuntimeError:
        pass  # nothing to pack (no pixels): the image is used as it is


def load_image(path, non_color=True, check_existing=True, alpha_mode=None):
    """Load a file as a Blender image (Non-Color by default for data maps)."""
    from ..io.imageio import check_readable

    # Refused before Blender opens it: a FIFO or /dev/zero would never end.
    path = check_readable(os.path.abspath(os.fspath(path)), extensions=None)
    try:
        image = bpy.data.images.load(path, check_existing=check_existing)
    except RuntimeError as exc:
        raise ImageReadError(f"{path}: Blender cannot read it ({exc})") from exc
    if non_color:
        set_non_color(image)
    if alpha_mode is not None:
        image.alpha_mode = alpha_mode
    return image


def height_of_image(image, channel=None):
    """``(height (H, W) float32 file order, source description)`` of a Blender image."""
    source = []
    height = height_from_image(image, channel=channel, source=source)
    return height, source[0]


def alpha_below_one(image):
    """Whether a Blender image has a pixel whose alpha is under 1 (an alpha channel that Blender's
    texture system, the Displace modifier's, would fold into the height)."""
    if tuple(image.size) == (0, 0):
        return False
    return bool(np.min(image_to_array(image)[..., 3]) < 1.0)


def height_range(image, channel=None):
    """``(lo, hi)`` of a float height image; None for an integer one (its codes span [0, 1])."""
    if not getattr(image, "is_float", False) or tuple(image.size) == (0, 0):
        return None
    height, _ = height_of_image(image, channel=channel)
    return float(np.min(height)), float(np.max(height))


def check_finite_height(image, channel=None):
    """Refuse a height image with NaN or infinite pixels (every technique reads it;
    ``channel``: a hybrid map's 'A' / 'B', None for the default height)."""
    if not getattr(image, "is_float", False):
        return  # integer codes are always finite
    height, _ = height_of_image(image, channel=channel)
    bad = int(np.count_nonzero(~np.isfinite(height)))
    if bad:
        raise InvalidImageError(f"height image {image.name!r}: {bad} pixel(s) are not finite (NaN or infinity); "
                                "heights must be finite numbers")
