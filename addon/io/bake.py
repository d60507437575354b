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
    for name, value in (("strength", strength), ("height scale", height_scale), ("texel size", texel_size)):
        if value is not None and not math.isfinite(float(value)):
            raise BumpKitError(f"the {name} must be a finite number, got {value!r}")
    physical = height_scale is not None or texel_size is not None
    if physical and strength is not None:
        raise BumpKitError("give either a strength or a height scale with a texel size, not both")
    if physical:
        if height_scale is None or texel_size is None:
            raise BumpKitError("a height scale needs a texel size (and the other way round)")
        return heightmap.strength_from_physical(height_scale, texel_size)
    return 1.0 if strength is None else float(strength)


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
    opts = dict(DEFAULTS)
    unknown = set(options) - set(opts)
    if unknown:
        raise BumpKitError(f"unknown option(s): {', '.join(sorted(unknown))}")
    opts.update(options)
    k = resolve_strength(strength, height_scale, texel_size)
    return heightmap.bake_normal_map(height, strength=k, **opts)


def default_suffix(hybrid):
    """``_normal`` for normal maps, ``_hybrid`` for hybrid maps."""
    return "_hybrid" if hybrid not in (None, "none") else "_normal"


def file_metadata(k, opts):
    """What a baked file says about itself in its header."""
    meta = {"Software": "BumpKit", "bumpkit:strength": float(k)}
    for key in ("method", "wrap", "convention", "hybrid"):
        meta[f"bumpkit:{key}"] = str(opts[key])
    meta["bumpkit:invert"] = int(bool(opts["invert"]))
    return meta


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
    opts = dict(DEFAULTS)
    unknown = set(options) - set(opts)
    if unknown:
        raise BumpKitError(f"unknown option(s): {', '.join(sorted(unknown))}")
    opts.update(options)
    k = resolve_strength(strength, height_scale, texel_size)
    # Validate everything cheap first: nothing is read or written on a refusal.
    heightmap.check_options(opts["method"], opts["wrap"], opts["convention"], opts["hybrid"], opts["bits"])
    imageio.check_bits(out_path, opts["bits"])
    imageio.check_writable(out_path, overwrite)
    if os.path.abspath(in_path) == os.path.abspath(out_path):
        raise BumpKitError(f"{out_path}: the output would replace its own input")
    data = imageio.read_image(in_path)
    height = height_from_pixels(data.pixels, channel=channel, name=in_path)
    del data  # the stored pixels are not needed any more: keeps peak memory down
    size = (height.shape[1], height.shape[0])
    encoded = heightmap.bake_normal_map(height, strength=k, **opts)
    del height
    imageio.write_image(out_path, encoded, bits=opts["bits"], overwrite=overwrite,
                        metadata=file_metadata(k, opts),
                        unassociated_alpha=(opts["hybrid"] == "alpha"))
    return {"input": in_path, "output": out_path, "size": size, "strength": k,
            "seconds": time.perf_counter() - t0}
