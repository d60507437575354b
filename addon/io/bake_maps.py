# SPDX-License-Identifier: GPL-3.0-or-later
"""File bakes of the maps made from a normal or height map (no bpy).

- :func:`bake_height_file`: a normal map (or hybrid) integrated back into a height.
- :func:`bake_ao_file`: ambient occlusion of a height map.
- :func:`bake_curvature_file`: the signed mean-curvature (cavity) image of a height map.

Each is a pure function of (input path, output path, options): every option
is checked and the output is checked writable before the input is read, so a
refusal reads nothing and writes nothing; the write is atomic
(:func:`addon.io.imageio.write_image`). Each returns a dict that describes
the result, and the header of the file says how it was made.
"""

import os
import time

from ..core import ao as core_ao
from ..core import curvature as core_curvature
from ..core import integrate
from ..core.errors import BumpKitError
from ..core.image import height_from_pixels
from . import imageio
from .bake import resolve_strength

HEIGHT_DEFAULTS = dict(method="central", wrap="repeat", invert=False, convention="opengl",
                       hybrid="none", fit="offset", bits=16)
AO_DEFAULTS = dict(radius=None, directions=16, wrap="repeat", bits=8)
CURVATURE_DEFAULTS = dict(sigmas=(0.0,), curvature_range=None, wrap="repeat", bits=8)


def _text(meta):
    """Header values as text: PNG's text chunks keep strings only (numbers would be dropped)."""
    return {k: (f"{v:.9g}" if isinstance(v, float) else str(v)) for k, v in meta.items()}


def _options(defaults, options):
    unknown = set(options) - set(defaults)
    if unknown:
        raise BumpKitError(f"unknown option(s): {', '.join(sorted(unknown))}")
    opts = dict(defaults)
    opts.update(options)
    return opts


def _check_paths(in_path, out_path, bits, overwrite):
    imageio.check_bits(out_path, bits)
    imageio.check_writable(out_path, overwrite)
    if os.path.abspath(in_path) == os.path.abspath(out_path):
        raise BumpKitError(f"{out_path}: the output would replace its own input")


def height_depth(strength, height_scale, texel_size, result):
    """``(depth, height scale to use, units)`` of an integrated height.

    With physical sizes the heights are in units of ``height_scale``; with a
    bare strength k they are in units of k texels (``z / texel = k h``).
    """
    if height_scale is not None:
        unit, units = float(height_scale), "object units"
    else:
        unit, units = resolve_strength(strength, None, None), "texels"
    return unit * result["range"], unit * result["scale"], units


def height_arrays(pixels, *, strength=None, height_scale=None, texel_size=None, **options):
    """Integrate stored normal-map pixels; returns the dict of
    :func:`addon.core.integrate.height_from_normals` plus ``depth``,
    ``use_height_scale``, ``units`` and ``strength``."""
    opts = _options(HEIGHT_DEFAULTS, options)
    k = resolve_strength(strength, height_scale, texel_size)
    integrate.check_options(opts["method"], opts["wrap"], opts["convention"], opts["hybrid"], opts["fit"])
    res = integrate.height_from_normals(pixels, strength=k, method=opts["method"], wrap=opts["wrap"],
                                        invert=opts["invert"], convention=opts["convention"],
                                        hybrid=opts["hybrid"], fit=opts["fit"])
    depth, use, units = height_depth(strength, height_scale, texel_size, res)
    res.update(depth=depth, use_height_scale=use, units=units, strength=k)
    return res


def height_metadata(res, opts):
    meta = {"Software": "BumpKit", "bumpkit:map": "height", "bumpkit:depth": float(res["depth"]),
            "bumpkit:depth_units": res["units"], "bumpkit:height_scale": float(res["use_height_scale"]),
            "bumpkit:strength": float(res["strength"])}
    for key in ("method", "wrap", "convention", "hybrid", "fit"):
        meta[f"bumpkit:{key}"] = str(opts[key])
    meta["bumpkit:invert"] = int(bool(opts["invert"]))
    return _text(meta)


def bake_height_file(in_path, out_path, *, overwrite=False, strength=None, height_scale=None,
                     texel_size=None, **options):
    """Integrate the normal map in ``in_path`` into the height map ``out_path``.

    Options: method, wrap, invert, convention, hybrid (the bake's own), fit
    ("offset" / "stretch"), bits. Returns a dict with ``input``, ``output``,
    ``size``, ``depth``, ``units``, ``use_height_scale``, ``seconds``.
    """
    t0 = time.perf_counter()
    in_path, out_path = os.fspath(in_path), os.fspath(out_path)
    opts = _options(HEIGHT_DEFAULTS, options)
    resolve_strength(strength, height_scale, texel_size)
    integrate.check_options(opts["method"], opts["wrap"], opts["convention"], opts["hybrid"], opts["fit"])
    _check_paths(in_path, out_path, opts["bits"], overwrite)
    data = imageio.read_image(in_path, unassociated_alpha=(opts["hybrid"] == "alpha"))
    if data.channels < 3:
        raise BumpKitError(f"{in_path}: a normal map needs 3 or 4 channels, the file has {data.channels}")
    pixels = data.pixels
    del data
    res = height_arrays(pixels, strength=strength, height_scale=height_scale, texel_size=texel_size,
                        **{k: v for k, v in opts.items()})
    del pixels
    imageio.write_image(out_path, res["height"], bits=opts["bits"], overwrite=overwrite,
                        metadata=height_metadata(res, opts))
    h, w = res["height"].shape
    return {"input": in_path, "output": out_path, "size": (w, h), "depth": res["depth"],
            "units": res["units"], "use_height_scale": res["use_height_scale"],
            "seconds": time.perf_counter() - t0}


def ao_metadata(height_scale, texel_size, radius, opts):
    return _text({"Software": "BumpKit", "bumpkit:map": "ambient occlusion", "bumpkit:height_scale": float(height_scale),
            "bumpkit:texel_size": float(texel_size), "bumpkit:radius": float(radius),
            "bumpkit:directions": int(opts["directions"]), "bumpkit:wrap": str(opts["wrap"]),
            "bumpkit:weighting": "cosine"})


def effective_radius(radius, texel_size):
    """The AO distance in object units (default: 16 texels)."""
    return core_ao.DEFAULT_RADIUS_TEXELS * float(texel_size) if radius is None else float(radius)


def bake_ao_file(in_path, out_path, *, height_scale, texel_size, channel=None, overwrite=False, **options):
    """Ambient occlusion of the height map in ``in_path`` into ``out_path``.

    Options: radius (object units, default 16 texels), directions, wrap, bits.
    """
    t0 = time.perf_counter()
    in_path, out_path = os.fspath(in_path), os.fspath(out_path)
    opts = _options(AO_DEFAULTS, options)
    radius = effective_radius(opts["radius"], texel_size)
    core_ao.check_options(height_scale, texel_size, radius, opts["directions"], opts["wrap"])
    _check_paths(in_path, out_path, opts["bits"], overwrite)
    height = height_from_pixels(imageio.read_image(in_path).pixels, channel=channel, name=in_path)
    occlusion = core_ao.ambient_occlusion(height, height_scale, texel_size, radius=radius,
                                          directions=opts["directions"], wrap=opts["wrap"])
    imageio.write_image(out_path, occlusion, bits=opts["bits"], overwrite=overwrite,
                        metadata=ao_metadata(height_scale, texel_size, radius, opts))
    h, w = occlusion.shape
    return {"input": in_path, "output": out_path, "size": (w, h), "radius": radius,
            "mean": float(occlusion.mean()), "seconds": time.perf_counter() - t0}


def curvature_metadata(height_scale, texel_size, ranges, opts):
    return _text({"Software": "BumpKit", "bumpkit:map": "mean curvature", "bumpkit:height_scale": float(height_scale),
            "bumpkit:texel_size": float(texel_size),
            "bumpkit:blur_texels": ",".join(f"{s:g}" for s in opts["sigmas"]),
            "bumpkit:curvature_range": ",".join(f"{k:.6g}" for k in ranges),
            "bumpkit:mapping": "0.5 + 0.5 * clip(mean(kappa_i / K_i), -1, 1); kappa > 0 convex",
            "bumpkit:wrap": str(opts["wrap"])})


def bake_curvature_file(in_path, out_path, *, height_scale, texel_size, channel=None, overwrite=False,
                        **options):
    """The mean-curvature image of the height map in ``in_path`` into ``out_path``.

    Options: sigmas (blur radii in texels, one per scale), curvature_range
    (K, object units^-1; default per scale), wrap, bits.
    """
    t0 = time.perf_counter()
    in_path, out_path = os.fspath(in_path), os.fspath(out_path)
    opts = _options(CURVATURE_DEFAULTS, options)
    core_curvature.check_options(height_scale, texel_size, list(opts["sigmas"]), opts["wrap"],
                                 opts["curvature_range"])
    _check_paths(in_path, out_path, opts["bits"], overwrite)
    height = height_from_pixels(imageio.read_image(in_path).pixels, channel=channel, name=in_path)
    image, ranges = core_curvature.curvature_map(height, height_scale, texel_size, sigmas=opts["sigmas"],
                                                 curvature_range=opts["curvature_range"], wrap=opts["wrap"])
    imageio.write_image(out_path, image, bits=opts["bits"], overwrite=overwrite,
                        metadata=curvature_metadata(height_scale, texel_size, ranges, opts))
    h, w = image.shape
    return {"input": in_path, "output": out_path, "size": (w, h), "ranges": ranges,
            "seconds": time.perf_counter() - t0}
