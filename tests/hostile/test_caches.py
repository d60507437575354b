# SPDX-License-Identifier: GPL-3.0-or-later
"""Caches that cannot go stale: distance atlases and cone maps are reused only
when made from the same pixels and options; a tampered atlas, sidecar or
cached image is refused; temporary folders are per user and per process."""

import json
import os
import stat

import bpy
import numpy as np
import pytest

from addon.blender import images
from addon.core.errors import BumpKitError
from addon.io import atomic, distance_maps, imageio

from hostile_support import noise, write_height


@pytest.fixture
def atlas_file(tmp_path):
    src = write_height(tmp_path / "h.png", shape=(12, 10))
    out = tmp_path / "d.png"
    distance_maps.bake_distance_file(src, out, slices=4)
    return out


def test_intact_atlas_reads(atlas_file):
    atlas, layout = distance_maps.read_atlas(atlas_file)
    assert layout["slices"] == 4 and len(layout["atlas_hash"]) == 64 and len(layout["source_hash"]) == 64


def test_tampered_sidecar_is_refused(atlas_file):
    side = distance_maps.sidecar_path(atlas_file)
    layout = json.load(open(side))
    layout["slices"] = 5
    open(side, "w").write(json.dumps(layout))
    with pytest.raises(BumpKitError, match="does not match"):
        distance_maps.read_atlas(atlas_file)
    open(side, "w").write("{not json")
    with pytest.raises(BumpKitError, match="JSON"):
        distance_maps.read_atlas(atlas_file)
    open(side, "w").write(json.dumps(dict(layout, slices="many")))
    with pytest.raises(BumpKitError, match="slices"):
        distance_maps.read_atlas(atlas_file)


def test_sidecar_of_another_atlas_is_refused(tmp_path, atlas_file):
    other_src = write_height(tmp_path / "g.png", shape=(12, 10), seed=9)
    distance_maps.bake_distance_file(other_src, tmp_path / "e.png", slices=4)
    os.replace(tmp_path / "e.json", distance_maps.sidecar_path(atlas_file))
    with pytest.raises(BumpKitError, match="does not match"):
        distance_maps.read_atlas(atlas_file)


def test_edited_atlas_pixels_are_refused(atlas_file):
    data = imageio.read_image(atlas_file)
    pixels = data.pixels.copy()
    pixels[3, 5, 0] ^= 0x00FF
    os.unlink(atlas_file)
    imageio.write_image(atlas_file, pixels, bits=16, metadata=data.metadata)
    with pytest.raises(BumpKitError, match="hash"):
        distance_maps.read_atlas(atlas_file)


def _height_image(name, values):
    h, w = values.shape
    image = bpy.data.images.new(name, w, h, float_buffer=True)
    rgba = np.ones((h, w, 4), np.float32)
    rgba[:, :, :3] = values[::-1, :, None]
    image.pixels.foreach_set(rgba.ravel())
    return image


@pytest.mark.parametrize("kind", ["distance", "cone"])
def test_blender_cache_follows_the_pixels(kind):
    make = (lambda im, **kw: distance_maps.ensure_distance_atlas(im, slices=4, **kw)) if kind == "distance" else \
        (lambda im, **kw: distance_maps.ensure_cone_map(im, radius=3, **kw))
    height = _height_image("H", noise((10, 12), seed=1))
    first, _ = make(height)
    first_pixels = images.image_to_array(first)
    again, _ = make(height)
    assert again == first  # same pixels and options: reused
    # The height changes: the cache is rebaked in place (materials using it follow).
    new = noise((10, 12), seed=2)
    rgba = np.ones((10, 12, 4), np.float32)
    rgba[:, :, :3] = new[::-1, :, None]
    height.pixels.foreach_set(rgba.ravel())
    rebaked, _ = make(height)
    assert rebaked == first and len(bpy.data.images) == 2
    assert not np.array_equal(images.image_to_array(rebaked), first_pixels)
    fresh = _height_image("Fresh", new)
    reference, _ = make(fresh)
    np.testing.assert_array_equal(images.image_to_array(rebaked), images.image_to_array(reference))
    # Someone edits the cached pixels: refused, never a wrong render; Overwrite rebakes.
    px = np.empty(len(rebaked.pixels), np.float32)
    rebaked.pixels.foreach_get(px)
    px[5] += 0.25
    rebaked.pixels.foreach_set(px)
    with pytest.raises(BumpKitError, match="changed after baking"):
        make(height)
    fixed, _ = make(height, overwrite=True)
    np.testing.assert_array_equal(images.image_to_array(fixed), images.image_to_array(reference))


def test_private_temp_folders():
    folder = atomic.private_temp_folder("osl")
    info = os.stat(folder)
    assert stat.S_IMODE(info.st_mode) == 0o700 and info.st_uid == os.getuid()
    assert f"-{os.getuid()}-{os.getpid()}-" in os.path.basename(folder)
    assert atomic.private_temp_folder("osl") == folder
    from addon.blender import osl

    assert osl.user_folder() == folder


def test_private_temp_folders_go_at_exit_unless_kept(tmp_path):
    """Scratch folders are removed when the process exits (a thousand headless runs left a
    thousand folders in /tmp); a bakes folder stays once it holds a file; an OSL folder stays when
    the session has a saved .blend, whose nodes may point at its files."""
    import subprocess
    import sys

    script = (
        "import json, os, sys\n"
        "from addon.io import atomic\n"
        "kept = sys.argv[1] == 'saved'\n"
        "a = atomic.private_temp_folder('scratch')\n"
        "open(os.path.join(a, 'x.exr'), 'w').close()\n"
        "b = atomic.private_temp_folder('outputs', at_exit='keep_if_used')\n"
        "open(os.path.join(b, 'bake.png'), 'w').close()\n"
        "c = atomic.private_temp_folder('empty', at_exit='keep_if_used')\n"
        "d = atomic.private_temp_folder('osl', at_exit='remove_unless', keep_if=lambda: kept)\n"
        "open(os.path.join(d, 'h.exr'), 'w').close()\n"
        "print(json.dumps([a, b, c, d]))\n")
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    for mode in ("unsaved", "saved"):
        proc = subprocess.run([sys.executable, "-c", script, mode], cwd=root, capture_output=True, text=True,
                              env=dict(os.environ, TMPDIR=str(tmp_path)), check=True)
        a, b, c, d = json.loads(proc.stdout)
        assert all(p.startswith(str(tmp_path)) for p in (a, b, c, d))
        assert not os.path.exists(a) and not os.path.exists(c)
        assert os.path.isfile(os.path.join(b, "bake.png"))
        assert os.path.isdir(d) == (mode == "saved")
    with pytest.raises(ValueError, match="at_exit"):
        atomic.private_temp_folder("x", at_exit="sometimes")
