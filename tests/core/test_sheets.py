# SPDX-License-Identifier: GPL-3.0-or-later
"""core.sheets: the comparison's sheets composed without rendering (colours, grid geometry, checkers)."""

import colorsys

import numpy as np
import pytest

from addon.core import sheets


def box_label(text):
    """A stand-in for the font: a white box 5 px per character, 14 px high."""
    return np.ones((14, 5 * len(text)))


def test_error_colours_of_known_errors():
    s = sheets.ERROR_SCALE
    np.testing.assert_array_equal(sheets.error_colors(0.0), [0, 0, 0])
    np.testing.assert_allclose(sheets.error_colors(s), [1.0, 1.0, 0.75])
    np.testing.assert_allclose(sheets.error_colors(s / 2), [0.8, 0.2, 0.35])
    # Linear between stops: 3/8 of the scale is halfway from purple to red.
    np.testing.assert_allclose(sheets.error_colors(0.375 * s), [0.575, 0.125, 0.425])
    # Clamped at both ends; the shape gains a colour axis.
    np.testing.assert_allclose(sheets.error_colors(np.array([-1.0, 10.0 * s])), [[0, 0, 0], [1.0, 1.0, 0.75]])
    assert sheets.error_colors(np.zeros((3, 5))).shape == (3, 5, 3)
    # Another scale stretches the ramp: 0.1 on a 0.2 scale is the middle stop.
    np.testing.assert_allclose(sheets.error_colors(0.1, scale=0.2), [0.8, 0.2, 0.35])
    # Brightness (sum of RGB) grows with the error: a bigger error never looks smaller.
    ramp = sheets.error_colors(np.linspace(0, s, 101)).sum(axis=1)
    assert np.all(np.diff(ramp) >= -1e-12)


def test_checker_pattern():
    board = sheets.checker(20, 24, cell=8)
    assert board.shape == (20, 24)
    dark, light = sheets.CHECKER_GREYS
    assert board[0, 0] == dark and board[7, 7] == dark
    assert board[0, 8] == light and board[8, 0] == light and board[8, 8] == dark
    assert board[19, 23] == dark  # cell (2, 2)
    # Exactly half the texels of a whole number of cell pairs are each grey.
    full = sheets.checker(32, 32, cell=8)
    assert (full == dark).sum() == (full == light).sum() == 512


def test_over_checker_composites_straight_alpha():
    rgba = np.zeros((16, 16, 4))
    rgba[:, :, :3] = (1.0, 0.5, 0.25)
    rgba[:8, :, 3] = 1.0
    rgba[8:, :, 3] = 0.5
    out = sheets.over_checker(rgba)
    np.testing.assert_allclose(out[0, 0], [1.0, 0.5, 0.25])
    board = sheets.checker(16, 16)
    np.testing.assert_allclose(out[12, 3], 0.5 * np.array([1.0, 0.5, 0.25]) + 0.5 * board[12, 3])
    np.testing.assert_allclose(sheets.over_checker(np.zeros((16, 16, 4)))[:, :, 1], board)


def test_grid_geometry():
    height, width, cols, rows = sheets.grid_geometry(2, [32, 40], 32)
    assert list(cols) == [96, 96 + 36, 96 + 36 + 44]
    assert list(rows) == [16, 16 + 36]
    assert (height, width) == (16 + 2 * 36, 176)
    h2, w2, _, _ = sheets.grid_geometry(2, [32, 40], 32, footer=True)
    assert h2 == height + 16 + 10 and w2 == 96 + 300


def test_grid_places_tiles_and_marks_missing_ones():
    tile = 32
    a = np.full((tile, tile, 3), 0.7)
    b = np.full((tile, tile, 3), 0.9)
    # The second column's label (10 characters, 50 px) widens it to 50: its tile is centred.
    canvas = sheets.grid([[a, b], [None, a]], ["r0", "r1"], ["a", "long_label"], tile, box_label)
    assert canvas.shape == (16 + 2 * 36, 96 + 36 + 54, 3)
    np.testing.assert_array_equal(canvas[16:48, 96:128], a)
    x = 96 + 36 + (50 - tile) // 2
    np.testing.assert_array_equal(canvas[16:48, x:x + tile], b)
    # Background between tiles, grey for the missing one (where "n/a" is not written).
    assert np.all(canvas[16:48, 128:132] == sheets.BACKGROUND)
    assert np.all(canvas[52 + 30, 96:128] == sheets.MISSING_GREY)
    assert canvas[52 + tile // 2 - 7, 100].tolist() == [1.0, 1.0, 1.0]  # the label box
    # Column labels in the top strip, row labels at the left.
    assert canvas[1, 96].tolist() == [1.0, 1.0, 1.0] and canvas[16 + 9, 2].tolist() == [1.0, 1.0, 1.0]


def test_contact_and_error_sheets():
    tile = 16
    keys = [("cycles", 45)]
    rgba = np.zeros((tile, tile, 4))
    rgba[..., 0] = 1.0
    rgba[..., 3] = 1.0
    contact = sheets.contact_sheet({(keys[0], "displace"): rgba}, keys, ["cycles 45"], ["displace", "pom"],
                                   tile, box_label)
    # "displace" is 40 px of label: that column is 40 wide, its tile centred; "pom" stays 16.
    np.testing.assert_array_equal(contact[16:32, 108:124], rgba[:, :, :3])
    assert np.all(contact[16:32, 140:144] == sheets.MISSING_GREY)  # no pom render (left of its "n/a")
    assert contact[20, 146].tolist() == [1.0, 1.0, 1.0]
    err = np.full((tile, tile), sheets.ERROR_SCALE / 2)
    es = sheets.error_sheet({(keys[0], "pom"): err}, keys, ["cycles 45"], ["displace", "pom"], tile, box_label)
    np.testing.assert_allclose(es[16:32, 140:156], np.broadcast_to([0.8, 0.2, 0.35], (tile, tile, 3)))
    # The legend under the rows: the ramp from black to the top colour.
    y = es.shape[0] - 16 - 8
    np.testing.assert_array_equal(es[y, 96], [0, 0, 0])
    width = min(256, es.shape[1] - 96 - 8)
    np.testing.assert_allclose(es[y + 5, 96 + width - 1], [1.0, 1.0, 0.75])


@pytest.mark.parametrize("cell_row, cell_col", [(0, 0), (0, 1), (2, 5), (7, 7)])
def test_uv_checker_colours(cell_row, cell_col):
    img = sheets.uv_checker(size=256, cells=8)
    assert img.shape == (256, 256, 3)
    n = 32
    hue = (cell_col + 3 * cell_row) % 8 / 8
    value = 0.9 if (cell_row + cell_col) % 2 == 0 else 0.55
    expect = colorsys.hsv_to_rgb(hue, 0.65, value)
    centre = img[cell_row * n + n // 2, cell_col * n + n // 2]
    np.testing.assert_allclose(centre, expect, atol=1e-12)
    # Dark 2 px lines at every cell border.
    np.testing.assert_array_equal(img[cell_row * n, cell_col * n + 10], [0.08] * 3)
    np.testing.assert_array_equal(img[cell_row * n + 1, cell_col * n + 10], [0.08] * 3)
    assert img[cell_row * n + 2, cell_col * n + 10].max() > 0.08
