# SPDX-License-Identifier: GPL-3.0-or-later
"""Reference sphere tracer for distance-map displacement (PPDM), numpy only.

Donnelly, "Per-Pixel Displacement Mapping with Distance Functions", GPU Gems 2
ch. 8 (2005). The authority for the PPDM node group (addon/nodes/ppdm.py) and
the OSL shader (shaders/bumpkit_ppdm.osl).

Ray geometry is that of :mod:`addon.core.raymarch`: the toward-eye vector ``V``
in texture space (:func:`raymarch.view_to_texture`), the eye ray
``uv(z) = uv0 + z * V.xy / max(V.z, MIN_VZ)``, the relief between
``z_top = (1 - m) * H`` and ``z_bottom = -m * H``.

Voxel space. The distance volume (core/distance.py) measures distances in
voxels: one texel of the (possibly resampled) tile across, one slice high.
Its coordinates are ``x = s * W``, ``y = t * Ht`` and the level
``w = (z / H + m) * D`` (0 at z_bottom, D at z_top). Per unit of descent in z
the ray moves ``L = |(V.x / V.z * W, V.y / V.z * Ht, D / H)|`` voxels, so a
safe step of ``r`` voxels is a descent of ``r / L``. Marching in voxel space
makes the distance field's empty spheres apply as they are, at any UV scale
and height scale: no object-space scaling guess is needed.

Iteration (fixed count ``steps``, no early exit, identical in the shaders)::

    z = z_top
    repeat steps times:
        w = (z / H + m) * D
        r = D * sample_atlas(s, t, w) - 0.5
        z = clamp(z - r / L, z_bottom, z_top)

``sample_atlas`` is the trilinear lookup of :func:`addon.core.distance.sample_atlas`
(two bilinear atlas reads mixed by the fractional slice, levels clamped to
the slice centres). The stored distance is to the nearest *solid voxel
centre*; the half voxel subtracted is the distance from such a centre to the
voxel's face, so on a flat relief the march converges to the voxelised
surface instead of half a voxel below it. Inside the solid (r = -0.5) the
step is negative and the ray backs out towards the surface. The voxelised
surface lies at ``round(h * D)`` slices, within half a slice (``H / (2 D)``)
of the true relief.

Refinement (BumpKit's addition, ``refine_steps`` > 0): the voxelised
surface is up to half a slice off the relief, which no number of steps
removes. :func:`refine` bisects against the height map itself within one
slice of the sphere-traced hit, as RELIEF's binary search does, and keeps the
sphere-traced hit where that slab holds no crossing.

Exact finish (``finish_cells`` > 0, replaces the bisection): at grazing
angles the trace stops on the voxelised surface up to half a slice above the
real one, which is many texels short along the ray, and no bisection within
a slice reaches the hit. The finish restarts :data:`FINISH_BACK_SLICES`
slices above the traced point and runs the texel-exact traversal of
:mod:`addon.core.exact` (the Displace plane's triangles by default) from
there; measured at 15 deg (bench/bench_exact.py) it takes the rays more than
a texel off the exact hit from 0.3 to 77 % down to 0 to 0.4 %.

:func:`cone_step` is the reference of technique CONE (cone step mapping,
Dummer 2006) with the same geometry.

Outputs per ray: hit UV, ``depth = -z`` (object units), ``mask`` as in
raymarch (1 for repeat, else 1 where the hit UV is in [0, 1]^2).
"""

import numpy as np

from .distance import check_layout, pack_atlas, sample_atlas
from .exact import finish
from .raymarch import MIN_VZ, as_rays, clamp_mask, ray_uv

#: Half a voxel: from a solid voxel's centre to its face (see the module docstring).
SURFACE_OFFSET = 0.5
#: The exact finish restarts this many slices above the traced point (measured at 15 deg on
#: noise, terraces and thin walls, 16 / 32 slices: 1 slice leaves 0.1 to 0.3 % of rays more than
#: a texel off, 2 slices about half of that, at about one more cell per ray).
FINISH_BACK_SLICES = 2


def voxel_ray_length(view_ts, layout, height_scale):
    """Voxels travelled per unit of descent in z, ``(n,)`` (see the module docstring)."""
    vz = np.maximum(view_ts[:, 2], MIN_VZ)
    w = layout["tile_width"]
    h = layout["tile_height"]
    d = layout["slices"]
    if not height_scale > 0.0:
        raise ValueError("PPDM needs a positive height scale")
    return np.sqrt((view_ts[:, 0] / vz * w) ** 2 + (view_ts[:, 1] / vz * h) ** 2 + (d / height_scale) ** 2)


def refine(height, height_scale, midlevel, uv0, view_ts, z, slices, refine_steps, wrap):
    """Bisection against the height map itself around a sphere-traced hit.

    The bracket is one slice either side, ``[z - H/D, z + H/D]`` clipped to
    the relief; where its top end is above the surface and its bottom end
    at or below it (``d = z_ray - z_surface``: ``d_top > 0``, ``d_bottom <= 0``),
    ``refine_steps`` bisection steps as RELIEF's (``c <= z_surface(c)``: below)
    give the midpoint of the final interval; elsewhere ``z`` is kept.

    height (H, W) file order; uv0 (n, 2); view_ts (n, 3); z (n,) -> (n,).
    """
    from .raymarch import surface_z

    z_top = (1.0 - midlevel) * height_scale
    z_bottom = -midlevel * height_scale
    slab = height_scale / slices
    za = np.minimum(z + slab, z_top)
    zb = np.maximum(z - slab, z_bottom)
    d_top = za - surface_z(height, ray_uv(uv0, view_ts, za), height_scale, midlevel, wrap)
    d_bottom = zb - surface_z(height, ray_uv(uv0, view_ts, zb), height_scale, midlevel, wrap)
    ok = (d_top > 0.0) & (d_bottom <= 0.0)
    for _ in range(int(refine_steps)):
        c = 0.5 * (za + zb)
        below = c <= surface_z(height, ray_uv(uv0, view_ts, c), height_scale, midlevel, wrap)
        zb = np.where(below, c, zb)
        za = np.where(below, za, c)
    return np.where(ok, 0.5 * (za + zb), z)


def sphere_trace(atlas, layout, height_scale, midlevel, uv0, view_ts, steps=16, wrap=None, height=None,
                 refine_steps=0, finish_cells=0, finish_grid="DISPLACE"):
    """Sphere-trace the eye rays through a packed distance atlas.

    Parameters
    ----------
    atlas : ndarray (atlas_height, atlas_width) or (..., C) float, file order,
        normalised distances (channel 0 is used)
    layout : dict from :func:`addon.core.distance.pack_atlas`
    height_scale, midlevel : float, H (object units, > 0) and m
    uv0 : (n, 2) start UV on the polygon; view_ts : (n, 3) toward-eye in texture space
    steps : int >= 1, fixed iteration count
    wrap : None (the atlas layout's wrap), 'repeat' or 'clamp' (for the mask)
    height : (H, W) file order, the height map; needed for ``refine_steps``
    refine_steps : int >= 0, bisection steps on the height map after the
        sphere trace (:func:`refine`); 0 is Donnelly's method as published
    finish_cells : int >= 0; > 0 replaces the bisection by the exact finish
        (:func:`addon.core.exact.finish`): from :data:`FINISH_BACK_SLICES`
        slices (``2 H / D``) above the traced point, the texel-exact traversal of ``finish_grid``
        (``'DISPLACE'``: the Displace plane's surface; ``'TEXELS'``) for at
        most ``finish_cells`` cells

    Returns
    -------
    uv (n, 2), depth (n,), mask (n,)
    """
    check_layout(layout)
    atlas = np.asarray(atlas, dtype=np.float64)
    if atlas.ndim == 3:
        atlas = atlas[:, :, 0]
    uv0, view_ts = as_rays(uv0, view_ts)
    steps = int(steps)
    if steps < 1:
        raise ValueError("sphere_trace needs steps >= 1")
    wrap = wrap or layout.get("wrap", "repeat")
    d = layout["slices"]
    z_top = (1.0 - midlevel) * height_scale
    z_bottom = -midlevel * height_scale
    length = voxel_ray_length(view_ts, layout, height_scale)
    z = np.full(uv0.shape[0], z_top)
    for _ in range(steps):
        uv = ray_uv(uv0, view_ts, z)
        w = (z / height_scale + midlevel) * d
        r = d * sample_atlas(atlas, layout, uv[:, 0], uv[:, 1], w) - SURFACE_OFFSET
        z = np.clip(z - r / length, z_bottom, z_top)
    if (int(refine_steps) > 0 or int(finish_cells) > 0) and height is None:
        raise ValueError("refine_steps and finish_cells need the height map")
    if int(finish_cells) > 0:
        z = finish(np.asarray(height, dtype=np.float64), height_scale, midlevel, uv0, view_ts, z,
                   FINISH_BACK_SLICES * height_scale / d, wrap, finish_grid, int(finish_cells))
    elif int(refine_steps) > 0:
        z = refine(np.asarray(height, dtype=np.float64), height_scale, midlevel, uv0, view_ts, z, d,
                   refine_steps, wrap)
    uv = ray_uv(uv0, view_ts, z)
    return uv, -z, clamp_mask(uv, wrap)


def sphere_trace_volume(volume, height_scale, midlevel, uv0, view_ts, steps=16, wrap="repeat", height=None,
                        refine_steps=0, finish_cells=0, finish_grid="DISPLACE"):
    """:func:`sphere_trace` on an unpacked volume ``(D, rows, cols)`` (packs it first)."""
    atlas, layout = pack_atlas(volume, wrap=wrap)
    return sphere_trace(atlas, layout, height_scale, midlevel, uv0, view_ts, steps, wrap, height, refine_steps,
                        finish_cells, finish_grid)


def min_corners(image, s, t, wrap="repeat"):
    """Smallest of the four texels of the bilinear footprint at (s, t).

    image (rows, cols) file order; s, t (n,) -> (n,) float64.
    """
    from .texture import wrap_index, uv_to_texel

    rows, cols = image.shape
    x, y = uv_to_texel(s, t, cols, rows)
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    xa, xb = wrap_index(x0, cols, wrap), wrap_index(x0 + 1, cols, wrap)
    ya, yb = wrap_index(y0, rows, wrap), wrap_index(y0 + 1, rows, wrap)
    img = np.asarray(image, dtype=np.float64)
    return np.minimum(np.minimum(img[ya, xa], img[ya, xb]), np.minimum(img[yb, xa], img[yb, xb]))


def min_corner_image(cones, wrap="repeat"):
    """The image whose one Closest read gives :func:`min_corners` (the OSL shader's cone read).

    ``M[i, j]`` is the smallest of the four texels of the bilinear footprint
    whose top-left texel is ``(i, j)`` (file order, neighbours per ``wrap``).
    A footprint starts at texel ``(floor(y), floor(x))`` of
    :func:`addon.core.texture.uv_to_texel`, i.e. half a texel before the
    point, so the read happens at ``(s, t)`` moved by half a texel: one
    Closest read (OpenImageIO picks texel ``floor(u * width)``) at
    :func:`min_corner_uv` returns ``min_corners`` exactly.

    ``'repeat'``: ``M`` is ``(rows, cols)``, read with periodic wrap.
    ``'clamp'``: a footprint may start one texel before the image (index -1,
    whose clamped texels are the edge's alone), so ``M`` is
    ``(rows + 1, cols + 1)``, its index ``k`` holding the footprint that
    starts at ``k - 1``; read with clamp (a footprint beyond the far edge is
    the edge texel, which the last entry holds).

    cones (rows, cols) -> (M float32, transform ``(scale_s, offset_s, scale_t,
    offset_t)`` for :func:`min_corner_uv`).
    """
    c = np.asarray(cones, dtype=np.float64)
    if c.ndim != 2 or min(c.shape) < 1:
        raise ValueError(f"cones must be (rows, cols), got shape {c.shape}")
    rows, cols = c.shape
    if wrap == "repeat":
        p = np.pad(c, ((0, 1), (0, 1)), mode="wrap")
        a_s, b_s, a_t, b_t = 1.0, -0.5 / cols, 1.0, 0.5 / rows
    elif wrap == "clamp":
        p = np.pad(c, 1, mode="edge")
        a_s, b_s = cols / (cols + 1.0), 0.5 / (cols + 1.0)
        a_t, b_t = rows / (rows + 1.0), 0.5 / (rows + 1.0)
    else:
        raise ValueError(f"unknown wrap mode {wrap!r}; use 'repeat' or 'clamp'")
    m = np.minimum(np.minimum(p[:-1, :-1], p[:-1, 1:]), np.minimum(p[1:, :-1], p[1:, 1:]))
    return np.ascontiguousarray(m, dtype=np.float32), (a_s, b_s, a_t, b_t)


def min_corner_uv(s, t, transform):
    """Where the shader reads :func:`min_corner_image` for the height's ``(s, t)``: ``(s', t')``
    in Blender's coordinates (the shader reads OpenImageIO's ``1 - t'``).

    Repeat: ``s' = s - 1 / (2 W)``, ``t' = t + 1 / (2 H)`` (``t`` grows upward, rows downward).
    Clamp: ``s' = (s W + 1/2) / (W + 1)``, ``t' = (t H + 1/2) / (H + 1)``: texel ``floor(x) + 1`` of the
    one-larger image.
    """
    a_s, b_s, a_t, b_t = transform
    return np.asarray(s, dtype=np.float64) * a_s + b_s, np.asarray(t, dtype=np.float64) * a_t + b_t


def closest_read(image, s, t, wrap="repeat"):
    """OpenImageIO's Closest lookup as the OSL shaders make it: texel ``floor(u * W)``, row
    ``floor((1 - t) * H)`` (file order), wrapped. image (rows, cols); s, t (n,) -> (n,)."""
    from .texture import wrap_index

    rows, cols = image.shape
    col = wrap_index(np.floor(np.asarray(s, dtype=np.float64) * cols).astype(np.int64), cols, wrap)
    row = wrap_index(np.floor((1.0 - np.asarray(t, dtype=np.float64)) * rows).astype(np.int64), rows, wrap)
    return np.asarray(image, dtype=np.float64)[row, col]


def cone_step(height, cones, height_scale, midlevel, uv0, view_ts, steps=16, wrap="repeat", refine_steps=0,
              slices=16, exit_tolerance=0.0):
    """Reference cone stepping (Dummer 2006) with the same ray geometry.

    In level units ``u = z / H + m`` (0 deepest, 1 top) the ray moves
    ``g = H * |(V.x / V.z * W, V.y / V.z * Ht)|`` texels per unit of descent.
    At the current point the height ``h`` is read bilinearly and the cone
    ratio ``c`` (:func:`addon.core.distance.cone_ratios`) as the *smallest*
    of the four texels around it (a bilinear mix of a wide and a narrow cone
    overshoots into grooves: measured on bricks at 45 deg the 95th-percentile
    error drops from 0.75 texel to 0), and the ray descends ``du = c * (u - h) / (g + c)``: the farthest point along the
    ray that stays inside the empty cone (negative below the surface, which
    backs the ray out). ``steps`` iterations, then ``refine_steps``
    bisection steps within ``H / slices`` as PPDM's :func:`refine`.

    ``exit_tolerance`` > 0 stops a ray early, as the OSL shader does
    (:data:`addon.core.constants.CONE_EXIT`): once a step moves it by
    ``|du| (g + 1) < exit_tolerance``. Every cone ratio is at least 1 texel
    per unit height (a higher texel is at least 1 texel away and at most 1
    higher) and ``c / (g + c)`` grows with ``c``, so ``|du| >= |u - h| / (g + 1)``:
    the stop means the ray lies within ``exit_tolerance`` (a fraction of H)
    above the relief at its point and moved less than ``exit_tolerance``
    texels across. Near a hit the remaining steps add little (measured:
    at most 4e-4 texel at 1e-4); a ray that skims an edge closer than that
    stops on it instead of passing over (at 1e-3, 512 bricks at 4x tiling
    and 45 deg, some rays stopped 10 texels short). 0: the fixed count, no
    early exit.

    height, cones (rows, cols) file order; uv0 (n, 2); view_ts (n, 3).
    Returns uv (n, 2), depth (n,), mask (n,).
    """
    from .texture import sample_bilinear

    height = np.asarray(height, dtype=np.float64)
    cones = np.asarray(cones, dtype=np.float64)
    uv0, view_ts = as_rays(uv0, view_ts)
    rows, cols = height.shape
    vz = np.maximum(view_ts[:, 2], MIN_VZ)
    g = height_scale * np.hypot(view_ts[:, 0] / vz * cols, view_ts[:, 1] / vz * rows)
    z_top = (1.0 - midlevel) * height_scale
    z_bottom = -midlevel * height_scale
    u = np.ones(uv0.shape[0])
    moving = np.ones(uv0.shape[0], dtype=bool)
    for _ in range(int(steps)):
        z = (u - midlevel) * height_scale
        uv = ray_uv(uv0, view_ts, z)
        hp = sample_bilinear(height, uv[:, 0], uv[:, 1], wrap)
        c = min_corners(cones, uv[:, 0], uv[:, 1], wrap)
        u_next = np.clip(u - c * (u - hp) / (g + c), 0.0, 1.0)
        if exit_tolerance > 0.0:
            u_next = np.where(moving, u_next, u)
            moving &= np.abs(u_next - u) * (g + 1.0) >= exit_tolerance
        u = u_next
    z = np.clip((u - midlevel) * height_scale, z_bottom, z_top)
    if int(refine_steps) > 0:
        z = refine(height, height_scale, midlevel, uv0, view_ts, z, slices, refine_steps, wrap)
    uv = ray_uv(uv0, view_ts, z)
    return uv, -z, clamp_mask(uv, wrap)
