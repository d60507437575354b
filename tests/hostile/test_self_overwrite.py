# SPDX-License-Identifier: GPL-3.0-or-later
"""A batch never eats its own inputs: a run whose outputs would replace one of
its inputs is refused before any work (exit 2); two inputs mapping to one
output fail that input."""

import glob
import os

from addon.cli import main

from hostile_support import write_height


def _snapshot(folder):
    return {n: (folder / n).read_bytes() for n in sorted(os.listdir(folder))}


def test_second_run_into_the_input_folder_is_refused(tmp_path, capsys):
    maps = tmp_path / "maps"
    maps.mkdir()
    for i in range(3):
        write_height(maps / f"m{i}.png", seed=i)
    first = ["bake-normal", *sorted(glob.glob(str(maps / "*.png"))), "--out-dir", str(maps), "--overwrite", "-q"]
    assert main(first) == 0
    before = _snapshot(maps)
    assert len(before) == 6
    again = ["bake-normal", *sorted(glob.glob(str(maps / "*.png"))), "--out-dir", str(maps), "--overwrite", "-q"]
    assert main(again) == 2
    err = capsys.readouterr().err
    assert "is also an input of this run" in err and "m0_normal.png" in err
    assert _snapshot(maps) == before  # nothing read, nothing written


def test_same_for_distance_and_links(tmp_path, capsys):
    maps = tmp_path / "maps"
    maps.mkdir()
    write_height(maps / "a.png")
    assert main(["bake-distance", str(maps / "a.png"), "--out-dir", str(maps), "--slices", "2", "-q"]) == 0
    assert main(["bake-distance", str(maps / "a.png"), str(maps / "a_distance.png"), "--out-dir", str(maps),
                 "--slices", "2", "--overwrite", "-q"]) == 2
    # An output reached through a symbolic link, or a hard link, is the same file.
    os.symlink(maps / "a.png", tmp_path / "link_normal.png")
    write_height(tmp_path / "link.png")
    assert main(["bake-normal", str(tmp_path / "link.png"), str(tmp_path / "link_normal.png"),
                 "--out-dir", str(tmp_path), "--overwrite", "-q"]) == 2
    os.link(maps / "a.png", tmp_path / "hard.png")
    assert main(["bake-normal", str(maps / "a.png"), "-o", str(tmp_path / "hard.png"), "--overwrite", "-q"]) == 2
    assert "is also an input" in capsys.readouterr().err


def test_duplicate_stems_fail_one_input(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    (tmp_path / "y").mkdir()
    a = write_height(tmp_path / "x" / "h.png", seed=1)
    b = write_height(tmp_path / "y" / "h.png", seed=2)
    assert main(["bake-normal", str(a), str(b), "--out-dir", str(tmp_path / "o"), "-q"]) == 1
    out = capsys.readouterr().out
    assert "1 of 2 baked, 1 failed" in out and "same output as input" in out
