# SPDX-License-Identifier: GPL-3.0-or-later
"""Scores of each render against the same engine's and angle's Displace-modifier render."""

import numpy as np

from ..core import metrics as M
from .options import GROUND_TRUTH

# The "inside" scores leave out pixels this close to either outline, which
# separates silhouette errors from errors within the surface.
INSIDE_RADIUS = 3


def inside_mask(test_rgba, ref_rgba, radius=INSIDE_RADIUS):
    """Pixels both renders cover, at least ``radius`` px from either outline, ``(H, W)`` bool."""
    return M.erode((np.asarray(test_rgba)[:, :, 3] > 0.5) & (np.asarray(ref_rgba)[:, :, 3] > 0.5), radius)


def scores(test_rgba, ref_rgba):
    """psnr, ssim, rmse (pixels either render covers) and psnr_inside, ssim_inside (:func:`inside_mask`)."""
    m = M.compare_images(test_rgba, ref_rgba)
    inside = inside_mask(test_rgba, ref_rgba)
    a, b = M.over_black(test_rgba), M.over_black(ref_rgba)
    return {"psnr": m["psnr"], "ssim": m["ssim"], "rmse": m["rmse"],
            "psnr_inside": M.psnr(a, b, inside), "ssim_inside": M.ssim(a, b, inside)}


def noise_floors(pixels, again):
    """``{(engine, angle): PSNR inside}`` of the Displace plane's second-seed render (``again``)
    against its render in ``pixels``: how far the reference's own sampling noise reaches."""
    return {key: scores(rgba, pixels[(*key, GROUND_TRUTH)])["psnr_inside"] for key, rgba in again.items()}


def from_mean(test_rgba, ref_rgba, again_rgba):
    """PSNR inside of ``test_rgba`` against the Displace plane's seed-averaged render, estimated from
    ``ref_rgba`` (seed 0, the test's own seed) and ``again_rgba`` (another seed): metrics.psnr_from_mean
    on the pixels inside all three; ``nan`` where the estimate is not above 0."""
    inside = inside_mask(test_rgba, ref_rgba) & inside_mask(again_rgba, ref_rgba)
    return M.psnr_from_mean(M.over_black(test_rgba), M.over_black(ref_rgba), M.over_black(again_rgba), inside)


def score(rows, pixels, again=None):
    """Add the :func:`scores` to each row (None where the ground truth is missing); returns ``rows``.

    ``again``: ``{(engine, angle): RGBA}``, the Displace plane rendered with another seed
    (render.second_seed); where given, each row also gets ``psnr_inside_mean`` (:func:`from_mean`),
    else None."""
    again = again or {}
    for row in rows:
        key = row["engine"], row["angle"]
        ref = pixels.get((*key, GROUND_TRUTH))
        if ref is None:
            row.update(psnr=None, ssim=None, rmse=None, psnr_inside=None, ssim_inside=None, psnr_inside_mean=None)
            continue
        test = pixels[(*key, row["technique"])]
        row.update(scores(test, ref))
        row["psnr_inside_mean"] = from_mean(test, ref, again[key]) if key in again else None
    return rows


def errors(pixels):
    """``{(engine, angle, technique): |render - ground truth|}`` for the error sheet."""
    out = {}
    for (engine, angle, tech), test in pixels.items():
        ref = pixels.get((engine, angle, GROUND_TRUTH))
        if ref is not None:
            out[engine, angle, tech] = M.error_image(test, ref)
    return out
