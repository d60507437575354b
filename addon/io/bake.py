# SPDX-License-Identifier: GPL-3.0-or-later
"""Height-to-normal bake shared by the operator and the command line (no bpy).

``bake_arrays`` is arrays in, arrays out; ``bake_normal_file`` is file to file
through :mod:`addon.imageio`. Both check every option before doing any work,
and the file bake checks that the output may be written before it reads the
input, so that a refusal writes nothing and costs nothing.
"""

import math
import os
import time

from ..core import heightmap
from ..core.errors import BumpKitError
from ..core.image import height_from_pixels
from . import imageio

DEFAULTS = dict(method="central", wrap="repeat", invert=False, convention="opengl",
                hybrid="none", bits=8)


def resolve_strength(strength=None, height_scale=None, texel_size=None):
    """The strength k: given directly, or ``height_scale / texel_size``, or 1.

    Giving both forms, only one of height_scale / texel_size, or a value that
    is not a finite number is an error (the operators refuse what the command
    line refuses).
    """
    for label, value in (("strength", strength), ("height scale", height_scale), ("texel size", texel_size)):
        if value is not None and not math.isfinite(value):
            raise BumpKitError(f"the {label} must be a finite number (got {value})")
    if texel_size is not None and not texel_size > 0:
        raise BumpKitError(f"the texel size must be positive (got {texel_size})")
    physical = height_scale is not None or texel_size is not None
    if physical and strength is not None:
        raise BumpKitError("give either a strength or a height scale with a texel size, not both")
    if physical:
        if height_scale is None or texel_size is None:
            raise BumpKitError("a height scale needs a texel size (and the other way round)")
        k = heightmap.strength_from_physical(height_scale, texel_size)
        if not math.isfinite(k):
            raise BumpKitError(f"height scale / texel size = {height_scale} / {texel_size} is not a finite strength")
        return k
    return 1.0 if strength is None else float(strength)


def _options_and_strength(options, strength, height_scale, texel_size):
    """``(DEFAULTS updated by options, k)``; an option :data:`DEFAULTS` does not name is refused."""
    opts = dict(DEFAULTS)
    unknown = set(options) - set(opts)
    if unknown:
        raise BumpKitError(f"unknown option(s): {', '.join(sorted(unknown))}")
    opts.update(options)
    k = resolve_strength(strength, height_scale, texel_size)
    return opts, k


def bake_arrays(height, *, strength=None, height_scale=None, texel_size=None, **options):
    """Encoded normal or hybrid map of a height array.

    Parameters
    ----------
    height : ndarray (H, W) float, file row order
    strength / height_scale + texel_size : see :func:`resolve_strength`
    **options : method, wrap, invert, convention, hybrid, bits (see
        :func:`addon.core.heightmap.bake_normal_map`)

    Returns
    -------
    ndarray (H, W, 3 or 4): uint8 / uint16 codes or float32 normals.
    """
    opts, k = _options_and_strength(options, strength, height_scale, texel_size)
    return heightmap.bake_normal_map(height, strength=k, **opts)


def default_suffix(hybrid):
    """``_normal`` for normal maps, ``_hybrid`` for hybrid maps."""
    return "_hybrid" if hybrid not in (None, "none") else "_normal"


#: What a physical bake records: the slope of a stored normal is per texel,
#: n = normalize(-k b_s, -k b_t, 1) with k = H / texel_size, so the map spans
#: texel_size * (width, height) object units along s and t.
SLOPE_UNIT = "texel"


def file_metadata(k, opts, height_scale=None, texel_size=None):
    """What a baked file says about itself in its header.

    Always: ``bumpkit:strength`` (k), method, wrap, convention, hybrid,
    invert, ``bumpkit:slope_unit``, all as text. A physical bake (``height_scale`` and
    ``texel_size`` given) also records ``bumpkit:height_scale`` (H, object
    units) and ``bumpkit:texel_size`` (object units per texel), from which the
    normal-map groups rescale the slopes to any mesh (see
    :func:`physical_from_metadata`).
    """
    # Numbers as text (repr: exact round trip): PNG keeps only text chunks.
    meta = {"Software": "BumpKit", "bumpkit:strength": repr(float(k)), "bumpkit:slope_unit": SLOPE_UNIT}
    for key in ("method", "wrap", "convention", "hybrid"):
        meta[f"bumpkit:{key}"] = str(opts[key])
    meta["bumpkit:invert"] = str(int(bool(opts["invert"])))
    if (height_scale is None) != (texel_size is None):
        raise BumpKitError("a height scale needs a texel size (and the other way round)")
    if height_scale is not None:
        meta["bumpkit:height_scale"] = repr(float(height_scale))
        meta["bumpkit:texel_size"] = repr(float(texel_size))
    return meta


def physical_from_metadata(meta, size, name="map"):
    """``(height_scale, texel_size, baked_size)`` of a physical bake, or None.

    Parameters
    ----------
    meta : dict, a file header (:func:`file_metadata`'s keys) or image properties
        with the same keys (``bumpkit:`` prefix optional)
    size : (width, height) of the map in texels
    name : the file or image, for messages

    ``baked_size`` = texel_size * (width, height): the object units that one
    UV unit spans at bake, along s and t (the ``Baked Size`` of the groups).
    """
    def get(key):
        for k in (f"bumpkit:{key}", f"bumpkit_{key}", key):
            if k in meta:
                return meta[k]
        return None

    H, texel = get("height_scale"), get("texel_size")
    if H is None and texel is None:
        return None
    try:
        H, texel = float(H), float(texel)
    except (TypeError, ValueError):
        raise BumpKitError(f"{name}: height_scale {H!r} / texel_size {texel!r} in its metadata are not "
                           "two numbers") from None
    if not (texel > 0.0) or H != H:
        raise BumpKitError(f"{name}: texel_size {texel} in its metadata must be positive")
    w, h = size
    return H, texel, (texel * w, texel * h)


def bake_normal_file(in_path, out_path, *, channel=None, overwrite=False, strength=None,
                     height_scale=None, texel_size=None, **options):
    """Bake the height map in ``in_path`` into ``out_path`` (format from the extension).

    Parameters
    ----------
    in_path, out_path : str or os.PathLike
    channel : None (luminance / single channel) or "R", "G", "B", "A"
    overwrite : replace an existing ``out_path``
    strength, height_scale, texel_size, **options : as :func:`bake_arrays`.

    Returns
    -------
    dict with ``input``, ``output``, ``size`` (W, H), ``strength``, ``seconds``.

    Raises
    ------
    BumpKitError (or a subclass) naming the file and the problem; nothing is
    written then.
    """
    t0 = time.perf_counter()
    in_path = os.fspath(in_path)
    out_path = os.fspath(out_path)
    opts, k = _options_and_strength(options, strength, height_scale, texel_size)
    # Validate everything cheap first: nothing is read or written on a refusal.
    heightmap.check_options(opts["method"], opts["wrap"], opts["convention"], opts["hybrid"], opts["bits"])
    imageio.check_bits(out_path, opts["bits"])
    imageio.check_writable(out_path, overwrite)
    if os.path.realpath(in_path) == os.path.realpath(out_path):
        raise BumpKitError(f"{out_path}: the output would replace its own input")
    data = imageio.read_image(in_path, unassociated_alpha=True)
    height = height_from_pixels(data.pixels, channel=channel, name=in_path)
    del data  # the stored pixels are not needed any more: keeps peak memory down
    size = (height.shape[1], height.shape[0])
    encoded = heightmap.bake_normal_map(height, strength=k, **opts)
    del height
    imageio.write_image(out_path, encoded, bits=opts["bits"], overwrite=overwrite,
                        metadata=file_metadata(k, opts, height_scale, texel_size),
                        unassociated_alpha=(opts["hybrid"] == "alpha"))
    return {"input": in_path, "output": out_path, "size": size, "strength": k,
            "seconds": time.perf_counter() - t0}
