# SPDX-License-Identifier: GPL-3.0-or-later
"""Contact and error sheets of the comparison: pure numpy composition.

Images are float arrays in file row order (row 0 = top), values in [0, 1].
Text is drawn by a ``label(text) -> (h, w) float`` callable that the caller
supplies (the comparison uses Blender's font drawing, ``compare.labels``;
the tests use a box), so this module needs nothing but numpy.
"""

import numpy as np

# The error sheet maps |difference| (mean over RGB, display values) linearly
# from 0 to this value, the same for every tile, so tiles compare by eye.
ERROR_SCALE = 0.5
# The error colour ramp: black, purple, red, orange, yellow-white at 0, 1/4, 1/2, 3/4, 1 of the scale.
ERROR_STOPS = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
ERROR_RAMP = np.array([[0.0, 0.0, 0.0], [0.35, 0.05, 0.5], [0.8, 0.2, 0.35], [1.0, 0.6, 0.1], [1.0, 1.0, 0.75]])
# The checkerboard behind transparent pixels: two greys, cells of CHECKER_CELL px.
CHECKER_CELL = 8
CHECKER_GREYS = (0.18, 0.24)
# Grid geometry, pixels.
LABEL_HEIGHT = 16      # the column-label strip at the top (and the footer's label strip)
ROW_LABEL_WIDTH = 96   # the row-label column at the left
GAP = 4                # between tiles
FOOTER_MARGIN = 10     # extra rows under the footer's label strip
MISSING_GREY = 0.3     # a tile that has no image
BACKGROUND = 0.12


def checker(height, width, cell=CHECKER_CELL, greys=CHECKER_GREYS):
    """Grey checkerboard, ``(height, width)`` float: ``greys[0]`` where (row // cell + col // cell) is even."""
    yy, xx = np.mgrid[0:height, 0:width]
    return np.where(((yy // cell) + (xx // cell)) % 2 == 0, greys[0], greys[1])


def over_checker(rgba, cell=CHECKER_CELL):
    """Composite a straight-alpha ``(H, W, 4)`` render over the checkerboard; ``(H, W, 3)``."""
    rgba = np.asarray(rgba, dtype=np.float64)
    board = checker(rgba.shape[0], rgba.shape[1], cell)[:, :, None]
    a = rgba[:, :, 3:4]
    return rgba[:, :, :3] * a + board * (1.0 - a)


def error_colors(err, scale=ERROR_SCALE):
    """Map |difference| ``(...)`` to colours ``(..., 3)``: linear between ERROR_RAMP's stops over [0, scale]."""
    x = np.clip(np.asarray(err, dtype=np.float64) / scale, 0.0, 1.0)
    return np.stack([np.interp(x, ERROR_STOPS, ERROR_RAMP[:, i]) for i in range(3)], axis=-1)


def paste_text(canvas, mask, y, x, width):
    """Blend white text ``mask`` (h, w) into ``canvas`` (H, W, 3) at (y, x), cut to ``width`` and the canvas."""
    mask = np.asarray(mask, dtype=np.float64)[:, :max(0, width)]
    y1 = min(canvas.shape[0], y + mask.shape[0])
    x1 = min(canvas.shape[1], x + mask.shape[1])
    if y1 <= y or x1 <= x:
        return
    alpha = mask[: y1 - y, : x1 - x, None]
    canvas[y:y1, x:x1] = canvas[y:y1, x:x1] * (1.0 - alpha) + alpha


def grid_geometry(n_rows, col_widths, tile, footer=False):
    """Where a grid's tiles go.

    Parameters
    ----------
    n_rows : int
    col_widths : sequence of int, each column's width (at least ``tile``: a long label widens its column)
    tile : int, tile side in pixels
    footer : bool, leave room for a footer (legend) under the rows

    Returns
    -------
    (height, width, col_starts, row_starts): canvas size; x of each column's
    left edge (``len(col_widths) + 1`` values, the last is the right end);
    y of each row's top.
    """
    widths = np.asarray(col_widths, dtype=np.int64)
    starts = ROW_LABEL_WIDTH + np.concatenate([[0], np.cumsum(widths + GAP)])
    height = LABEL_HEIGHT + n_rows * (tile + GAP) + (LABEL_HEIGHT + FOOTER_MARGIN if footer else 0)
    width = int(max(starts[-1], ROW_LABEL_WIDTH + 300 if footer else 0))
    rows = LABEL_HEIGHT + np.arange(n_rows) * (tile + GAP)
    return height, width, starts.astype(int), rows.astype(int)


def grid(tiles, row_labels, col_labels, tile, label, footer=None):
    """Labelled grid of ``(tile, tile, 3)`` images.

    ``tiles[r][c]`` is an image or None (drawn grey with "n/a");
    ``label(text)`` gives a text mask; ``footer(canvas, y, x)`` draws under
    the rows. Returns the canvas ``(H, W, 3)``.
    """
    col_widths = [max(tile, label(n).shape[1]) for n in col_labels]
    height, width, starts, rows = grid_geometry(len(row_labels), col_widths, tile, footer is not None)
    canvas = np.full((height, width, 3), BACKGROUND)
    for c, name in enumerate(col_labels):
        paste_text(canvas, label(name), 1, starts[c], col_widths[c])
    for r, name in enumerate(row_labels):
        y = rows[r]
        paste_text(canvas, label(name), y + tile // 2 - 7, 2, ROW_LABEL_WIDTH - 4)
        for c in range(len(col_labels)):
            x = starts[c] + (col_widths[c] - tile) // 2
            img = tiles[r][c]
            if img is None:
                canvas[y:y + tile, x:x + tile] = MISSING_GREY
                paste_text(canvas, label("n/a"), y + tile // 2 - 7, x + 4, tile - 4)
            else:
                canvas[y:y + tile, x:x + tile] = img
    if footer is not None:
        footer(canvas, height - LABEL_HEIGHT - 8, ROW_LABEL_WIDTH)
    return canvas


def contact_sheet(renders, row_keys, row_labels, columns, tile, label):
    """Rows ``row_keys`` x ``columns`` of renders over the checkerboard.

    ``renders`` maps ``(row_key, column)`` to ``(tile, tile, 4)`` straight-alpha
    renders; a missing one is an "n/a" tile.
    """
    tiles = [[over_checker(renders[k, c]) if (k, c) in renders else None for c in columns] for k in row_keys]
    return grid(tiles, row_labels, columns, tile, label)


def error_sheet(errors, row_keys, row_labels, columns, tile, label, scale=ERROR_SCALE):
    """|render - reference| tiles on one colour scale (0 to ``scale``), with a legend under the rows.

    ``errors`` maps ``(row_key, column)`` to ``(tile, tile)`` absolute differences.
    """
    tiles = [[error_colors(errors[k, c], scale) if (k, c) in errors else None for c in columns] for k in row_keys]

    def legend(canvas, y, x):
        width = min(256, canvas.shape[1] - x - 8)
        canvas[y:y + 10, x:x + width] = error_colors(np.linspace(0.0, scale, width)[None, :].repeat(10, axis=0),
                                                     scale)
        paste_text(canvas, label("0"), y + 10, x, 40)
        paste_text(canvas, label(f"|diff| {scale:g}"), y + 10, x + max(0, width - 80), 90)

    return grid(tiles, row_labels, columns, tile, label, footer=legend)


def uv_checker(size=256, cells=8):
    """The comparison's default colour texture: a UV checker, float ``(size, size, 3)`` in file row order.

    Hue follows the cell's column and row (``(col + 3 * row) % cells / cells``),
    brightness alternates per cell (0.9 / 0.55, saturation 0.65) and 2 px dark
    lines (0.08) mark the cell borders, so any UV shift moves visible edges.
    Coarse on purpose: tiny comparison renders of a fine pattern would
    measure aliasing, not the techniques.
    """
    n = size // cells
    yy, xx = np.mgrid[0:size, 0:size]
    col = xx // n
    row = yy // n
    hue = (col + 3 * row) % cells / cells
    value = np.where((col + row) % 2 == 0, 0.9, 0.55)
    # HSV to RGB with saturation 0.65.
    k = (np.stack([5.0, 3.0, 1.0])[:, None, None] + hue[None] * 6.0) % 6.0
    rgb = value[None] - value[None] * 0.65 * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)
    rgb = np.moveaxis(rgb, 0, -1)
    line = ((xx % n) < 2) | ((yy % n) < 2)
    rgb[line] = 0.08
    return rgb
