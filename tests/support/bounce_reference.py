# SPDX-License-Identifier: GPL-3.0-or-later
"""Brute-force gather of light bounced inside a height field, the reference of core/bounce.

From each texel centre (on the Displace grid's triangles) rays are drawn on a
fixed stratified grid of the cosine-weighted hemisphere around the vertex
normal and marched in small steps; the first point where a ray passes under
the relief within the radius is its hit, and the ray brings the radiance
there (bilinear between texel centres). The mean over the rays is the
gathered light in irradiance-over-pi units. Slow: for small maps.
"""

import numpy as np

from ao_reference import _bilinear, _triangles, cosine_rays, normal_frames


def brute_force_gather(z, radiance, normals, radius_texels, wrap="repeat", rings=12, sectors=48, step=0.25):
    """``(H, W, C)`` float64: ``radiance`` ``(H, W, C)`` gathered over cosine-weighted rays."""
    z = np.asarray(z, np.float64)
    radiance = np.asarray(radiance, np.float64)
    rows, cols = np.mgrid[0:z.shape[0], 0:z.shape[1]].astype(np.float64)
    n, t, b = normal_frames(np.stack([np.asarray(c, np.float64) for c in normals], axis=-1))
    out = np.zeros(z.shape + radiance.shape[2:])
    channels = [radiance[..., c] for c in range(radiance.shape[2])]
    for d in cosine_rays(n, t, b, rings, sectors):
        hit = np.zeros(z.shape, bool)
        got = np.zeros(out.shape)
        dist = step
        while dist <= radius_texels:
            py = rows + d[..., 1] * dist
            px = cols + d[..., 0] * dist
            new = (~hit) & (_triangles(z, py, px, wrap) > z + d[..., 2] * dist + 1e-9)
            if np.any(new):
                for k, ch in enumerate(channels):
                    got[..., k] = np.where(new, _bilinear(ch, py, px, wrap), got[..., k])
                hit |= new
            dist += step
        out += got
    return out / (rings * sectors)
