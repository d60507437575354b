# SPDX-License-Identifier: GPL-3.0-or-later
"""Image quality metrics for the comparison renders (numpy only).

Every metric compares a test image against a reference on the pixels of a
*mask*: the pixels where either render shows the surface (alpha coverage),
so that the empty background of a grazing view does not dilute the error.

Conventions
-----------
- Images are float arrays in [0, 1], ``(H, W)`` (grey) or ``(H, W, C)``.
  Renders with alpha are composited over black first (:func:`over_black`);
  the metrics never look at an alpha channel themselves.
- :func:`rmse` and :func:`psnr` use every colour channel of every masked
  pixel (peak value 1.0). Identical images give RMSE 0 and PSNR ``inf``.
- :func:`ssim` follows Wang, Bovik, Sheikh and Simoncelli, "Image quality
  assessment: from error visibility to structural similarity", IEEE TIP 13(4),
  2004: Gaussian window 11 x 11 with sigma 1.5, K1 = 0.01, K2 = 0.03,
  dynamic range L = 1. It is computed on the Rec.709 luminance of RGB
  (``channels="luminance"``, the default) or per channel and averaged
  (``channels="mean"``). The window is applied at every pixel with
  reflected borders (so the SSIM map has the image's size and a mask can
  pick from it), and the mean is taken over the masked pixels.
"""

import numpy as np
from .constants import REC709 as _REC709

REC709 = np.array(_REC709)
SSIM_WINDOW = 11
SSIM_SIGMA = 1.5
SSIM_K1 = 0.01
SSIM_K2 = 0.03


def over_black(rgba):
    """Composite straight-alpha RGBA over black.

    Parameters
    ----------
    rgba : ndarray (H, W, 4) or (H, W, 3) float

    Returns
    -------
    ndarray (H, W, 3) float64: ``rgb * alpha`` (RGB unchanged without alpha).
    """
    rgba = np.asarray(rgba, dtype=np.float64)
    if rgba.ndim != 3 or rgba.shape[2] not in (3, 4):
        raise ValueError(f"expected (H, W, 3|4) pixels, got shape {rgba.shape}")
    if rgba.shape[2] == 3:
        return rgba.copy()
    return rgba[:, :, :3] * rgba[:, :, 3:4]


def coverage_mask(alpha_a, alpha_b, threshold=0.5 / 255.0):
    """Pixels where either image shows the surface: ``(H, W)`` bool."""
    alpha_a = np.asarray(alpha_a, dtype=np.float64)
    alpha_b = np.asarray(alpha_b, dtype=np.float64)
    if alpha_a.shape != alpha_b.shape:
        raise ValueError(f"alpha shapes differ: {alpha_a.shape} vs {alpha_b.shape}")
    return (alpha_a > threshold) | (alpha_b > threshold)


def erode(mask, radius):
    """Pixels whose whole ``(2 radius + 1)^2`` square lies inside ``mask``; outside counts as False.

    Parameters
    ----------
    mask : ndarray (H, W) bool
    radius : int >= 0

    Returns
    -------
    ndarray (H, W) bool
    """
    mask = np.asarray(mask, dtype=bool)
    if radius <= 0:
        return mask.copy()
    h, w = mask.shape
    padded = np.pad(mask, radius, mode="constant", constant_values=False)
    # Separable: a square is the AND of a row window and a column window.
    rows = np.ones((h + 2 * radius, w), dtype=bool)
    for k in range(2 * radius + 1):
        rows &= padded[:, k:k + w]
    out = np.ones((h, w), dtype=bool)
    for k in range(2 * radius + 1):
        out &= rows[k:k + h, :]
    return out


def _prepare(a, b, mask):
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"image shapes differ: {a.shape} vs {b.shape}")
    if a.ndim not in (2, 3):
        raise ValueError(f"expected (H, W) or (H, W, C) images, got shape {a.shape}")
    if mask is None:
        mask = np.ones(a.shape[:2], dtype=bool)
    else:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != a.shape[:2]:
            raise ValueError(f"mask shape {mask.shape} does not match image {a.shape[:2]}")
    return a, b, mask


def rmse(a, b, mask=None):
    """Root mean square difference over the masked pixels and all channels.

    Parameters
    ----------
    a, b : ndarray (H, W) or (H, W, C) float
    mask : ndarray (H, W) bool or None (all pixels)

    Returns
    -------
    float; ``nan`` for an empty mask.
    """
    a, b, mask = _prepare(a, b, mask)
    if not mask.any():
        return float("nan")
    diff = (a - b)[mask]
    return float(np.sqrt(np.mean(diff * diff)))


def psnr(a, b, mask=None, peak=1.0):
    """Peak signal-to-noise ratio in dB: ``20 log10(peak / rmse)``; ``inf`` if identical."""
    err = rmse(a, b, mask)
    if np.isnan(err):
        return float("nan")
    if err == 0.0:
        return float("inf")
    return float(20.0 * np.log10(peak / err))


def gaussian_window(size=SSIM_WINDOW, sigma=SSIM_SIGMA):
    """Normalised 1D Gaussian weights, ``(size,)`` float64 (the 2D window is their outer product)."""
    x = np.arange(size, dtype=np.float64) - (size - 1) / 2.0
    w = np.exp(-(x * x) / (2.0 * sigma * sigma))
    return w / w.sum()


def _filter(image, weights):
    """Separable 2D filter of ``(H, W)`` with reflected borders (``numpy.pad`` 'symmetric')."""
    r = len(weights) // 2
    padded = np.pad(image, r, mode="symmetric")
    h, w = image.shape
    # Rows first, then columns; each pass is a weighted sum of shifted views.
    rows = np.zeros((h + 2 * r, w), dtype=np.float64)
    for k, wk in enumerate(weights):
        rows += wk * padded[:, k:k + w]
    out = np.zeros((h, w), dtype=np.float64)
    for k, wk in enumerate(weights):
        out += wk * rows[k:k + h, :]
    return out


def ssim_map(a, b, window=SSIM_WINDOW, sigma=SSIM_SIGMA, k1=SSIM_K1, k2=SSIM_K2, data_range=1.0):
    """Per-pixel SSIM of two grey images.

    Parameters
    ----------
    a, b : ndarray (H, W) float

    Returns
    -------
    ndarray (H, W) float64 (1 where the images agree locally).
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"expected two (H, W) images of one shape, got {a.shape} and {b.shape}")
    w = gaussian_window(window, sigma)
    c1 = (k1 * data_range) ** 2
    c2 = (k2 * data_range) ** 2
    mu_a = _filter(a, w)
    mu_b = _filter(b, w)
    # Clamp tiny negative variances that come from round-off in E[x^2] - E[x]^2.
    var_a = np.maximum(_filter(a * a, w) - mu_a * mu_a, 0.0)
    var_b = np.maximum(_filter(b * b, w) - mu_b * mu_b, 0.0)
    cov = _filter(a * b, w) - mu_a * mu_b
    num = (2.0 * mu_a * mu_b + c1) * (2.0 * cov + c2)
    den = (mu_a * mu_a + mu_b * mu_b + c1) * (var_a + var_b + c2)
    return num / den


def luminance(image):
    """Rec.709 luminance ``(H, W)`` of ``(H, W, 3+)`` values; grey images pass through."""
    image = np.asarray(image, dtype=np.float64)
    if image.ndim == 2:
        return image
    if image.shape[2] == 1:
        return image[:, :, 0]
    return image[:, :, :3] @ REC709


def ssim(a, b, mask=None, channels="luminance"):
    """Mean SSIM over the masked pixels.

    Parameters
    ----------
    a, b : ndarray (H, W) or (H, W, C) float in [0, 1]
    mask : ndarray (H, W) bool or None
    channels : {"luminance", "mean"}
        SSIM of the Rec.709 luminance, or the mean of per-channel SSIMs.

    Returns
    -------
    float in [-1, 1]; ``nan`` for an empty mask.
    """
    a, b, mask = _prepare(a, b, mask)
    if not mask.any():
        return float("nan")
    if channels == "luminance" or a.ndim == 2:
        return float(ssim_map(luminance(a), luminance(b))[mask].mean())
    if channels == "mean":
        values = [ssim_map(a[:, :, c], b[:, :, c])[mask].mean() for c in range(a.shape[2])]
        return float(np.mean(values))
    raise ValueError(f"unknown channels {channels!r}; use 'luminance' or 'mean'")


def compare_images(test_rgba, ref_rgba):
    """All metrics of a render against the reference render.

    Parameters
    ----------
    test_rgba, ref_rgba : ndarray (H, W, 4) float in [0, 1], straight alpha

    Returns
    -------
    dict with ``rmse``, ``psnr``, ``ssim`` (floats) and ``pixels`` (mask size).
    """
    test_rgba = np.asarray(test_rgba, dtype=np.float64)
    ref_rgba = np.asarray(ref_rgba, dtype=np.float64)
    if test_rgba.shape != ref_rgba.shape or test_rgba.ndim != 3 or test_rgba.shape[2] != 4:
        raise ValueError(f"expected two (H, W, 4) renders, got {test_rgba.shape} and {ref_rgba.shape}")
    mask = coverage_mask(test_rgba[:, :, 3], ref_rgba[:, :, 3])
    a = over_black(test_rgba)
    b = over_black(ref_rgba)
    return {
        "rmse": rmse(a, b, mask),
        "psnr": psnr(a, b, mask),
        "ssim": ssim(a, b, mask),
        "pixels": int(mask.sum()),
    }


def mse_from_mean(test, ref, ref_again, mask=None):
    """Mean squared difference of ``test`` from the mean of ``ref``'s sampling, estimated.

    ``ref`` and ``ref_again`` are two renders of the same reference with
    different seeds (independent, zero-mean noises of the same variance s2 per
    pixel around their mean R); ``test`` may share ``ref``'s noise (the same
    seed) but not ``ref_again``'s. Then E[(test - ref_again)^2] =
    E[(test - R)^2] + s2 and E[(ref - ref_again)^2] = 2 s2, so

        mean((test - ref_again)^2) - mean((ref - ref_again)^2) / 2

    is an unbiased estimate of mean((test - R)^2): how far ``test`` is from
    the converged reference, its own noise included and the noise it shares
    with ``ref`` no longer in its favour. It can come out at or below 0 when
    ``test`` is closer to R than the estimate can resolve. ``nan`` for an
    empty mask.
    """
    return rmse(test, ref_again, mask) ** 2 - 0.5 * rmse(ref, ref_again, mask) ** 2


def psnr_from_mean(test, ref, ref_again, mask=None, peak=1.0):
    """PSNR in dB of :func:`mse_from_mean`; ``nan`` when the estimate is not above 0 (or no pixel)."""
    mse = mse_from_mean(test, ref, ref_again, mask)
    if not mse > 0.0:
        return float("nan")
    return float(10.0 * np.log10(peak * peak / mse))


def interior_psnr(test_rgba, ref_rgba, radius=3):
    """PSNR on the pixels that both renders cover, ``radius`` pixels away from either outline.

    Silhouettes (a displaced outline that a shading technique cannot move)
    dominate :func:`compare_images`; this isolates the error inside the
    surface. ``nan`` when nothing is left.
    """
    test_rgba = np.asarray(test_rgba, dtype=np.float64)
    ref_rgba = np.asarray(ref_rgba, dtype=np.float64)
    inside = erode((test_rgba[:, :, 3] > 0.5) & (ref_rgba[:, :, 3] > 0.5), radius)
    return psnr(over_black(test_rgba), over_black(ref_rgba), inside)


def error_image(test_rgba, ref_rgba):
    """Per-pixel absolute difference (mean over RGB) after compositing, ``(H, W)`` float64."""
    a = over_black(test_rgba)
    b = over_black(ref_rgba)
    return np.abs(a - b).mean(axis=2)
