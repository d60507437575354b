# SPDX-License-Identifier: GPL-3.0-or-later
"""Distance-map baking: files on disk and Blender images (glue around core/distance.py).

Files: the atlas is written as a single-channel image (8 or 16-bit integer
PNG/TIFF, or float EXR) holding distance / D; its layout is a JSON string in
the file's metadata, under ``bumpkit:distance_layout`` and
``ImageDescription`` (TIFF keeps only the latter), and in a sidecar
``<output without extension>.json``. Neither the image nor the sidecar
replaces an existing file unless ``overwrite``.

Blender: :func:`ensure_distance_atlas` builds a float Non-Color image named
``"<height> distance D<slices>"`` (plus the size when resampled), RGBA
"gather" packed for the PPDM shader (R is the atlas itself, G, B, A the
right, upper and upper-right neighbours; alpha mode Channel Packed; see
core.distance.gather_quads), packed into the .blend. It stores the layout in
the image's custom property ``bumpkit_distance_layout`` and reuses a
matching image instead of rebuilding; an image of that name that is not a
matching atlas is never touched (the new one gets a free name). Saving such
an image to a file (:func:`write_atlas_file`) writes the plain one-channel
atlas.
"""

import hashlib
import json
import os

import numpy as np

from ..core import distance as core
from ..core.errors import BumpKitError, OutputExistsError
from ..core.heightmap import outside_unit_range
from . import atomic
from .imageio import encoded, check_bits, check_writable, image_writer, output_extension, read_height, read_image
from ..core.constants import MAX_NAME_FREE as _MAX_NAME_FREE

LAYOUT_KEY = "bumpkit:distance_layout"
LAYOUT_PROP = "bumpkit_distance_layout"
SOURCE_PROP = "bumpkit_height_source"
GATHER_PROP = "bumpkit_atlas_gather"  # as nodes.ppdm.GATHER_PROP
#: Content hash of the height (and options) a cached image was made from.
HASH_PROP = "bumpkit_height_hash"
#: Content hash of the cached image's own pixels, checked before reuse.
PIXELS_PROP = "bumpkit_pixels_hash"
#: Room for a ".001" suffix inside Blender 4.x's 63-byte names.
MAX_NAME_FREE = _MAX_NAME_FREE
#: Largest atlas width: GPU textures of Eevee stay within 16384 texels.
MAX_ATLAS_WIDTH = 16384
#: Largest tile side chosen by itself (size=None): 16 x 512 x 512 voxels bake
#: in seconds and the RGBA atlas stays near 70 MB; Donnelly used 256.
DEFAULT_MAX_TILE = 512


def content_hash(array, **options):
    """SHA-256 of an array's shape, type and values and of the options that made it.

    The caches (distance atlas, cone map) store it and are reused only when
    the height they would be made from hashes the same (same pixels, same
    options); the atlas files store the hash of their own values too, so that
    a file edited after baking is refused.
    """
    array = np.ascontiguousarray(array)
    digest = hashlib.sha256()
    digest.update(f"{array.shape}|{array.dtype.str}|".encode())
    digest.update(json.dumps(options, sort_keys=True).encode())
    digest.update(array.tobytes())
    return digest.hexdigest()


def _stored_values(atlas, out_path, bits):
    """The atlas as it reads back from ``out_path`` (codes / top or half), float32 (h, w)."""
    from ..core.image import normalize_pixels

    data, type_name = encoded(out_path, atlas, bits)
    if type_name == "half":
        data = data.astype(np.float16)
    return normalize_pixels(data)[:, :, 0]


def sidecar_path(path):
    """The layout sidecar of an atlas file: same name, ``.json``."""
    return os.path.splitext(os.fspath(path))[0] + ".json"


def fit_size(rows, cols, slices, size=None):
    """Tile size ``(rows, cols)`` for a height map: ``size`` if given (int
    for square or a pair), else the map's own, shrunk (keeping the aspect)
    so that no side passes :data:`DEFAULT_MAX_TILE` and the strip atlas is
    at most :data:`MAX_ATLAS_WIDTH` wide."""
    if size is not None:
        if np.isscalar(size):
            size = (int(size), int(size))
        size = (int(size[0]), int(size[1]))
        if min(size) < 1:
            raise BumpKitError(f"size must be positive, got {size}")
        if slices * (size[1] + 2) > MAX_ATLAS_WIDTH:
            raise BumpKitError(
                f"an atlas of {slices} slices {size[1]} texels wide would be "
                f"{slices * (size[1] + 2)} texels wide (at most {MAX_ATLAS_WIDTH}); "
                "use a smaller --size or fewer --slices"
            )
        return size
    limit = MAX_ATLAS_WIDTH // slices - 2
    if limit < 1:
        raise BumpKitError(f"{slices} slices do not fit in an atlas {MAX_ATLAS_WIDTH} texels wide")
    scale = min(1.0, limit / cols, DEFAULT_MAX_TILE / max(rows, cols))
    if scale >= 1.0:
        return rows, cols
    return max(1, int(round(rows * scale))), max(1, min(limit, int(round(cols * scale))))


def bake_atlas(height, slices=16, size=None, wrap="repeat"):
    """Height ``(rows, cols)`` in [0, 1] -> ``(atlas float32 (h, w), layout)``."""
    slices = int(slices)
    if slices < 1:
        raise BumpKitError(f"slices must be at least 1, got {slices}")
    rows, cols = np.asarray(height).shape[:2]
    size = fit_size(rows, cols, slices, size)
    volume = core.distance_volume(height, slices=slices, size=size, wrap=wrap)
    atlas, layout = core.pack_atlas(volume, wrap=wrap)
    return atlas, layout


def bake_distance_file(in_path, out_path, slices=16, size=None, bits=16, overwrite=False, channel=None,
                       wrap="repeat", notes=None):
    """Bake the distance atlas of a height file into ``out_path`` (+ sidecar).

    Parameters
    ----------
    in_path, out_path : str; the output format follows the extension
    slices : int D; size : None, int or (rows, cols) tile size
    bits : 8 | 16 (PNG, TIFF) or 16 | 32 (EXR: half or float)
    overwrite : replace existing output and sidecar
    channel : None (luminance) or 'R' | 'G' | 'B' | 'A'
    notes : None or a list that gets a sentence where the heights leave [0, 1] (a float file):
        the atlas voxelises heights 0 to 1 only

    Returns
    -------
    layout dict. Raises BumpKitError subclasses for bad input; nothing is
    written then.
    """
    in_path = os.fspath(in_path)
    out_path = os.fspath(out_path)
    output_extension(out_path)
    check_bits(out_path, bits)
    if os.path.abspath(in_path) == os.path.abspath(out_path):
        raise OutputExistsError(f"{out_path}: is the input file; refusing to overwrite it")
    side = sidecar_path(out_path)
    if os.path.abspath(side) == os.path.abspath(in_path):
        raise OutputExistsError(f"{side}: sidecar would replace the input; choose another output name")
    check_writable(out_path, overwrite)
    check_writable(side, overwrite)
    height = read_height(in_path, channel=channel)
    lo, hi = (float(np.min(height)), float(np.max(height))) if notes is not None else (0.0, 1.0)
    if outside_unit_range(lo, hi):
        notes.append(f"heights run from {lo:.4g} to {hi:.4g}, outside [0, 1]: the atlas holds heights 0 to 1 "
                     f"only; rescale the map to [0, 1] (Height Scale times {hi - lo:.4g}) to keep the rest")
    atlas, layout = bake_atlas(height, slices, size, wrap)
    layout = dict(layout, source=os.path.basename(in_path),
                  source_hash=content_hash(height, slices=int(slices), size=size, wrap=wrap))
    return write_atlas_arrays(atlas, layout, out_path, bits=bits, overwrite=overwrite)


def write_atlas_arrays(atlas, layout, out_path, bits=16, overwrite=False):
    """Write an atlas array ``(h, w)`` and its layout (metadata + sidecar); returns the layout."""
    out_path = os.fspath(out_path)
    check_bits(out_path, bits)
    side = sidecar_path(out_path)
    check_writable(out_path, overwrite)
    check_writable(side, overwrite)
    core.unpack_atlas(atlas, layout)  # refuses an atlas that does not fit its layout
    layout = dict(layout, bits=int(bits), atlas_hash=content_hash(_stored_values(atlas, out_path, bits)))
    text = core.layout_to_json(layout)
    write, verify = image_writer(out_path, atlas, bits=bits,
                                 metadata={LAYOUT_KEY: text, "ImageDescription": text})
    side_text = json.dumps(layout, indent=2, sort_keys=True) + "\n"

    def verify_side(tmp):
        with open(tmp, "rb") as fh:
            if fh.read() != side_text.encode("utf-8"):
                raise BumpKitError(f"{side}: the written sidecar does not read back (disk full?)")

    # The atlas and its sidecar appear together or not at all.
    with atomic.outputs([out_path, side], overwrite, verify=[verify, verify_side]) as (tmp, tmp_side):
        write(tmp)
        with open(tmp_side, "w", encoding="utf-8") as fh:
            fh.write(side_text)
    return layout


def write_atlas_file(atlas_image, layout, out_path, bits=16, overwrite=False):
    """Write a Blender atlas image to ``out_path`` (+ sidecar); returns the path."""
    from ..blender.images import image_to_array

    pixels = image_to_array(atlas_image)[:, :, 0]
    write_atlas_arrays(pixels, layout, out_path, bits=bits, overwrite=overwrite)
    return os.fspath(out_path)


def _sidecar_layout(side):
    try:
        with open(side, encoding="utf-8") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise BumpKitError(f"{side}: cannot read the sidecar ({exc})") from exc
    try:
        return core.layout_from_json(text)
    except BumpKitError as exc:
        raise BumpKitError(f"{side}: {exc}") from exc


def read_layout(path, data=None):
    """Layout of an atlas file: from its metadata, else from its sidecar.

    Where both exist they must agree: an atlas whose sidecar was edited (or
    replaced by another atlas') is refused.
    """
    path = os.fspath(path)
    data = read_image(path) if data is None else data
    side = sidecar_path(path)
    layout = None
    for key in (LAYOUT_KEY, "ImageDescription"):
        text = data.metadata.get(key)
        if isinstance(text, str) and core.LAYOUT_FORMAT in text:
            try:
                layout = core.layout_from_json(text)
            except BumpKitError as exc:
                raise BumpKitError(f"{path}: {exc}") from exc
            break
    if layout is None:
        if not os.path.isfile(side):
            raise BumpKitError(f"{path}: no distance-atlas layout in its metadata and no sidecar {side}")
        return _sidecar_layout(side)
    if os.path.isfile(side) and _sidecar_layout(side) != layout:
        raise BumpKitError(f"{side}: the sidecar does not match the layout stored in {path} "
                           "(edited, or another atlas' sidecar); refusing to use either")
    return layout


def read_atlas(path):
    """``(atlas float32 (h, w) in [0, 1], layout)`` of an atlas file.

    Refuses an atlas whose values no longer hash to the ``atlas_hash`` it was
    written with (edited after baking), or that does not fit its layout.
    """
    from ..core.image import normalize_pixels

    data = read_image(path)
    layout = read_layout(path, data)
    atlas = normalize_pixels(data.pixels)[:, :, 0]
    try:
        core.unpack_atlas(atlas, layout)  # checks the size against the layout
    except BumpKitError as exc:
        raise BumpKitError(f"{path}: {exc}") from exc
    expected = layout.get("atlas_hash")
    if expected is not None and content_hash(atlas) != expected:
        raise BumpKitError(f"{path}: the atlas values do not match the hash it was baked with "
                           "(edited after baking); bake it again")
    return atlas, layout


# --------------------------------------------------------------------------
# Blender images
# --------------------------------------------------------------------------

def atlas_name(height_image, slices, size=None):
    """``"<height> distance D<slices>[ WxH]"``, shortened stably past Blender 4.x's 63-byte names."""
    from ..blender.nodes.ppdm import fit_name

    base = f"{height_image.name} distance D{int(slices)}"
    if size is not None:
        base += f" {int(size[1])}x{int(size[0])}"
    return fit_name(base)


def image_layout(image):
    """The layout stored on a Blender atlas image, or None."""
    text = image.get(LAYOUT_PROP) if image is not None else None
    if not text:
        return None
    try:
        return core.layout_from_json(text)
    except BumpKitError:
        return None


def _gather_image(name, quads, refill):
    """A Channel Packed float image of gathered RGBA quads: ``name`` refilled in place
    (``refill``), else a new image under the first free name derived from it."""
    import bpy

    from ..blender.images import array_to_image

    if refill:
        return array_to_image(name, quads, float_buffer=True, non_color=True, overwrite=True,
                              alpha_mode="CHANNEL_PACKED")
    unique = name
    i = 1
    while unique in bpy.data.images:
        unique = f"{name[:MAX_NAME_FREE]}.{i:03d}"
        i += 1
    return array_to_image(unique, quads, float_buffer=True, non_color=True, alpha_mode="CHANNEL_PACKED")


def _image_values(image):
    """The float pixels of a Blender image exactly as stored (flat float32)."""
    buf = np.empty(image.size[0] * image.size[1] * image.channels, dtype=np.float32)
    image.pixels.foreach_get(buf)
    return buf


def _cache_state(existing, options_match, height_hash, overwrite):
    """What to do with a cached image: 'reuse', 'refill' (ours, stale or asked
    to) or 'new' (none, or made with other options / for another image).

    A cache whose pixels no longer hash to what it was baked with (edited, or
    a tampered .blend) is refused unless ``overwrite``: it would render wrong.
    """
    if existing is None or not options_match:
        return "new"
    if overwrite or existing.get(HASH_PROP) != height_hash:
        return "refill"  # asked to, or the height changed since: the cache is stale
    if existing.get(PIXELS_PROP) != content_hash(_image_values(existing)):
        raise BumpKitError(f"image {existing.name!r}: its pixels were changed after baking (or the "
                           "file was tampered with); rebake it with Overwrite, or remove it")
    return "reuse"


def _store_cache(image, height_hash):
    image[HASH_PROP] = height_hash
    image[PIXELS_PROP] = content_hash(_image_values(image))
    image[GATHER_PROP] = 1  # packed by array_to_image: kept with the .blend


def _stored_json(image, prop):
    """The JSON value in ``image[prop]``, or None (no image, no such property, not JSON)."""
    text = image.get(prop) if image is not None else None
    if not text:
        return None
    try:
        return json.loads(text)
    except (TypeError, ValueError):
        return None


def _get_or_bake(height_image, name, prop, read, matches, hash_options, bake, overwrite):
    """The cached gather image ``name`` made from ``height_image``, baked when missing or stale.

    ``read(existing)`` gives the layout stored on the image of that name (None:
    none or unreadable), ``matches(existing, layout)`` whether it was made with
    these options for this height image; the height (``hash_options["channel"]``)
    hashes with ``hash_options``. ``bake(height) -> (quads, layout)`` makes the
    RGBA gather pixels and the layout stored as JSON in ``image[prop]``.
    Reused, refilled or new as :func:`_cache_state` says; a foreign image of
    that name is never touched. Returns ``(image, layout)``.
    """
    import bpy

    from ..blender.images import height_from_image

    existing = bpy.data.images.get(name)
    layout = read(existing)
    options_match = matches(existing, layout)
    height = height_from_image(height_image, channel=hash_options["channel"])
    height_hash = content_hash(height, **hash_options)
    state = _cache_state(existing, options_match, height_hash, overwrite)
    if state == "reuse":
        return existing, layout
    quads, layout = bake(height)
    image = _gather_image(name, quads, refill=(state == "refill"))
    image[prop] = json.dumps(layout, sort_keys=True)
    image[SOURCE_PROP] = height_image.name
    _store_cache(image, height_hash)
    return image, layout


def ensure_distance_atlas(height_image, slices=16, size=None, wrap="repeat", overwrite=False, channel=None):
    """The distance atlas of a Blender height image, baked when missing.

    Parameters
    ----------
    height_image : bpy.types.Image
    slices : int D; size : None (the image's own size, shrunk to fit
        :data:`MAX_ATLAS_WIDTH`), int or (rows, cols)
    wrap : 'repeat' | 'clamp'
    overwrite : rebake into the existing matching image (in place)

    Returns
    -------
    (atlas bpy.types.Image, layout dict). The image is float, Non-Color,
    RGBA "gather" packed (core.distance.gather_quads; R is the atlas itself,
    alpha mode Channel Packed) and packed into the .blend.
    """
    if height_image is None:
        raise BumpKitError("no height image given")
    w, h = height_image.size
    if size is not None and np.isscalar(size) and int(size) <= 0:
        size = None
    tile = fit_size(h, w, int(slices), size)
    name = atlas_name(height_image, slices, None if size is None else tile)

    def matches(existing, layout):
        return (layout is not None
                and layout["slices"] == int(slices)
                and (layout["tile_height"], layout["tile_width"]) == tuple(tile)
                and layout.get("wrap") == wrap
                and layout.get("channel", "AUTO") == (channel or "AUTO")
                and existing.get(SOURCE_PROP) == height_image.name)

    def bake(height):
        atlas, layout = bake_atlas(height, slices, tile, wrap)
        # RGBA gather packing: the shader reads a bilinear footprint in one
        # Closest lookup (R stays the plain atlas; see core.distance.gather_quads).
        return core.gather_quads(atlas), dict(layout, source=height_image.name, channel=channel or "AUTO")

    return _get_or_bake(height_image, name, LAYOUT_PROP, image_layout, matches,
                        dict(slices=int(slices), tile=list(tile), wrap=wrap, channel=channel), bake, overwrite)


CONE_PROP = "bumpkit_cone_layout"


def ensure_cone_map(height_image, radius=32, wrap="repeat", overwrite=False, channel=None):
    """Height and cone ratios of a Blender height image for CONE, baked when missing.

    One float image ``"<height> cone R<radius>"``: a two-tile atlas in the
    PPDM layout (core.distance.pack_atlas with slices = 2): tile 0 holds the
    height, tile 1 the cone ratio (texels per unit height,
    core.distance.cone_ratios), RGBA gather packed like the distance atlas.
    A matching image is reused; a foreign image of that name is never
    touched. Returns ``(image, layout)``.
    """
    if height_image is None:
        raise BumpKitError("no height image given")
    from ..blender.nodes.ppdm import fit_name

    name = fit_name(f"{height_image.name} cone R{int(radius)}")

    def matches(existing, layout):
        try:
            return (isinstance(layout, dict) and layout.get("wrap") == wrap
                    and existing.get(SOURCE_PROP) == height_image.name
                    and layout.get("channel", "AUTO") == (channel or "AUTO")
                    and (layout["tile_height"], layout["tile_width"]) == tuple(height_image.size)[::-1])
        except KeyError:
            return False

    def bake(height):
        cones = core.cone_ratios(height, radius=radius, wrap=wrap)
        atlas, layout = core.pack_atlas(np.stack([height, cones]), wrap=wrap)
        layout = dict(layout, content="tile 0: height h, tile 1: cone ratio (texels per unit h)",
                      radius=int(radius), normalisation="none (float)", source=height_image.name,
                      channel=channel or "AUTO")
        return core.gather_quads(atlas), layout

    return _get_or_bake(height_image, name, CONE_PROP, lambda image: _stored_json(image, CONE_PROP), matches,
                        dict(radius=int(radius), wrap=wrap, channel=channel), bake, overwrite)


EXACT_PROP = "bumpkit_exact_layout"


def ensure_exact_cells(height_image, wrap="repeat", overwrite=False, channel=None):
    """The cell image of technique EXACT's node group, baked when missing.

    One float RGBA image ``"<height> exact cells"`` (``" clamp"`` for clamp):
    :func:`addon.core.exact.gather_cells` of the Displace modifier's surface
    on a plane with one quad per texel (:func:`addon.core.exact.displace_grid`,
    vertices on the texel corners). Cached like the cone map: reused while the
    height hashes the same, a foreign image of that name never touched.
    Returns ``(image, layout)``; the layout holds ``per_uv``, ``offset``,
    ``wrap``, ``cells`` and ``gather_size`` (columns, rows of the image).
    """
    from ..blender.nodes.ppdm import fit_name
    from ..core import exact

    if height_image is None:
        raise BumpKitError("no height image given")
    name = fit_name(f"{height_image.name} exact cells" + (" clamp" if wrap == "clamp" else ""))

    def matches(existing, layout):
        return (isinstance(layout, dict) and layout.get("wrap") == wrap
                and existing.get(SOURCE_PROP) == height_image.name
                and layout.get("channel", "AUTO") == (channel or "AUTO"))

    def bake(height):
        grid = exact.displace_grid(height, None, wrap)
        quads = exact.gather_cells(grid)
        layout = {"per_uv": list(grid.per_uv), "offset": list(grid.offset), "wrap": wrap,
                  "cells": list(grid.cells), "gather_size": [int(quads.shape[1]), int(quads.shape[0])],
                  "grid": "DISPLACE", "source": height_image.name, "channel": channel or "AUTO",
                  "content": "per cell: vertex heights (g00, g10, g01, g11), core/exact.py"}
        return quads, layout

    return _get_or_bake(height_image, name, EXACT_PROP, lambda image: _stored_json(image, EXACT_PROP), matches,
                        dict(kind="exact cells", wrap=wrap, channel=channel), bake, overwrite)
