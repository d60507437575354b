# SPDX-License-Identifier: GPL-3.0-or-later
"""The Blender-facing core on every supported Blender (4.2 LTS, 4.5 LTS, 5.0).

Run by ``tools/compat.py`` (``make test-compat``) in ``.venv-compat/4.2``,
``.venv-compat/4.5`` and the main ``.venv`` (5.0); also part of the main suite.
Checks: every operator registers; every technique's node group builds on the
unrolled path (all versions) and the repeat-zone path (5.0+), with the shared
interface; one tiny Cycles render per technique that shows the surface and,
for the parallax family, differs from the flat material; the Eevee engine id
of this version; unregistering leaves no class behind.
"""

import os
import sys

import bpy
import numpy as np
import pytest

import addon
from addon.blender import images
from specs import group_spec, spec

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "tools"))

VERSION = bpy.app.version
REPEAT_ZONES = VERSION >= (5, 0, 0)
OPERATORS = ("bumpkit.bake_normal_map", "bumpkit.compute_tangents", "bumpkit.setup_material",
             "bumpkit.bake_distance_map", "bumpkit.compare", "bumpkit.run_job", "bumpkit.add_node_group",
             "bumpkit.load_height_image")
PARALLAX_FAMILY = ("PARALLAX", "PARALLAX_LIMITED", "RELIEF", "POM")
TECHNIQUES = ("FLAT", "BUMP", "NORMAL_MAP", "PARALLAX", "PARALLAX_LIMITED", "RELIEF", "POM", "PPDM",
              "DISPLACE_MODIFIER")
OUTPUTS = {"UV", "Depth", "Normal", "Mask", "Shadow"}


def _op_registered(idname):
    mod, name = idname.split(".")
    try:
        getattr(getattr(bpy.ops, mod), name).get_rna_type()
    except KeyError:
        return False
    return True


def _eevee_id():
    return "BLENDER_EEVEE_NEXT" if VERSION < (5, 0, 0) else "BLENDER_EEVEE"


def test_every_operator_registers():
    missing = [op for op in OPERATORS if not _op_registered(op)]
    assert missing == []


def test_eevee_engine_id_of_this_version(clean_blender):
    items = bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items.keys()
    assert _eevee_id() in items, items
    bpy.context.scene.render.engine = _eevee_id()
    assert bpy.context.scene.render.engine == _eevee_id()


def test_unregister_leaves_nothing_and_registers_again():
    addon.unregister()
    try:
        left = [n for n in dir(bpy.types) if n.startswith("BUMPKIT") or n.startswith("NODE_MT_bumpkit")]
        assert left == [] and not hasattr(bpy.types.Scene, "bumpkit")
    finally:
        addon.register()
    assert all(_op_registered(op) for op in ("bumpkit.run_job", "bumpkit.add_node_group"))


def test_zip_builds_installs_and_uninstalls_on_this_version(tmp_path):
    """This version's own extension tooling validates and builds the zip, and its
    extension system installs, enables, runs, disables and removes it cleanly."""
    import build_zip
    from test_packaging import install_roundtrip

    zip_path = build_zip.build(str(tmp_path / "dist"))
    out, user = install_roundtrip(zip_path, tmp_path, operators=OPERATORS)
    assert out["install"] == ["FINISHED"] and out["enabled"]
    assert [op for op, ok in out["operators"].items() if not ok] == []
    assert out["output_folder"].startswith(str(user / "extensions"))
    assert out["bake"] == ["FINISHED"]
    assert out["classes_left"] == [] and out["stray_handlers"] == [] and out["stray_menu_draw"] == []
    assert out["uninstall"] == ["FINISHED"] and not out["folder_after"]


def _height(tmp_path, name="h.png", size=32):
    """A small relief: a raised square on a low floor, plus a ramp (float image, Non-Color).

    Made through Blender, not OpenImageIO: the bpy 4.2 wheel does not bundle
    the OpenImageIO Python module, and these tests must run there.
    """
    y, x = np.mgrid[0:size, 0:size] / size
    h = 0.3 + 0.4 * x
    h[(np.abs(x - 0.5) < 0.25) & (np.abs(y - 0.5) < 0.25)] = 1.0
    return images.array_to_image(name, h.astype(np.float32), float_buffer=True, non_color=True)


def _contains_repeat_zone(tree, seen=None):
    seen = set() if seen is None else seen
    if tree.name in seen:
        return False
    seen.add(tree.name)
    for node in tree.nodes:
        if node.bl_idname in ("GeometryNodeRepeatInput", "GeometryNodeRepeatOutput"):
            return True
        if node.bl_idname == "ShaderNodeGroup" and node.node_tree is not None:
            if _contains_repeat_zone(node.node_tree, seen):
                return True
    return False


def _sockets(group):
    ins = {i.name for i in group.interface.items_tree if i.item_type == "SOCKET" and i.in_out == "INPUT"}
    outs = {i.name for i in group.interface.items_tree if i.item_type == "SOCKET" and i.in_out == "OUTPUT"}
    return ins, outs


LOOPS = ("UNROLLED", "REPEAT") if REPEAT_ZONES else ("UNROLLED",)


@pytest.mark.parametrize("loop", LOOPS)
@pytest.mark.parametrize("technique", PARALLAX_FAMILY + ("PPDM",))
def test_node_groups_build_on_this_version(clean_blender, tmp_path, technique, loop):
    img = _height(tmp_path)
    if technique == "PPDM":
        from addon.io import distance_maps
        from addon.blender.nodes import ppdm
        atlas, layout = distance_maps.ensure_distance_atlas(img, slices=4)
        group = ppdm.ensure_ppdm_group(group_spec("PPDM", img, steps=4, unrolled=(loop == "UNROLLED")), atlas, layout)
    else:
        from addon.blender.nodes import parallax
        group = parallax.ensure_parallax_group(group_spec(technique, img, loop=loop, steps=4, min_steps=2, refine_steps=2))
    ins, outs = _sockets(group)
    assert {"UV", "Height Scale", "Midlevel"} <= ins
    assert OUTPUTS <= outs
    marching = technique in ("RELIEF", "POM", "PPDM")
    assert _contains_repeat_zone(group) == (loop == "REPEAT" and marching)


def test_repeat_zones_refused_before_5(clean_blender, tmp_path):
    if REPEAT_ZONES:
        pytest.skip("Blender 5.0+ has shader repeat zones")
    from addon.blender.nodes import parallax
    with pytest.raises(ValueError, match="5.0"):
        parallax.ensure_parallax_group(group_spec("POM", _height(tmp_path), loop="REPEAT"))


def test_normal_map_groups_build(clean_blender):
    from addon.blender.nodes import normal_map
    for space in ("TANGENT", "TEXTURE"):
        group = normal_map.ensure_normal_map_group(space=space)
        assert group is normal_map.ensure_normal_map_group(space=space)  # reused
        assert len(group.nodes) > 2


def _scene(resolution=24):
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.cycles.seed = 0
    scene.render.resolution_x = scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_depth = "16"
    scene.view_settings.view_transform = "Standard"
    from addon.blender.scene import add_camera, add_sun

    # 45 degrees above the plane, looking at its centre
    add_camera(scene, "cam", (0.0, -3.0, 3.0), (np.radians(45.0), 0.0, 0.0), ortho_scale=2.2)
    add_sun(scene, "sun", 4.0, (0.5, 0.3, 0.0))
    world = bpy.data.worlds.new("w")
    scene.world = world
    return scene


def _render(scene, path):
    """Render to a PNG and read it back through Blender: (H, W, 4) float in [0, 1]."""
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(path)
    w, h = img.size
    buf = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(buf)
    bpy.data.images.remove(img)
    return buf.reshape(h, w, 4).astype(np.float64)


@pytest.fixture(scope="module")
def flat_render(tmp_path_factory):
    return {}


@pytest.mark.parametrize("technique", TECHNIQUES)
def test_one_tiny_render_per_technique(clean_blender, tmp_path, technique, flat_render):
    from addon.blender import materials

    scene = _scene()
    img = _height(tmp_path)
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    obj = bpy.context.active_object
    kwargs = dict(height_scale=0.15, midlevel=1.0, steps=8, min_steps=4, refine_steps=3)
    if not REPEAT_ZONES and technique in PARALLAX_FAMILY + ("PPDM",):
        kwargs["loop"] = "UNROLLED"
    mat = materials.build_material(obj, spec(technique, img, **kwargs))
    assert mat.get("bumpkit_technique") == technique
    if technique == "DISPLACE_MODIFIER":
        copy = bpy.data.objects[mat["bumpkit_displace_object"]]
        assert copy.active_material == mat and any(m.type == "DISPLACE" for m in copy.modifiers)
        obj.hide_render = True  # the displaced copy stands in for it
    else:
        assert obj.active_material == mat
    pixels = _render(scene, str(tmp_path / f"{technique}.png"))
    rgb = pixels[:, :, :3]
    assert np.isfinite(rgb).all()
    assert rgb.mean() > 0.02, f"{technique}: render is black"
    # the plane fills a good part of the frame: not a blank background
    assert rgb.std() > 0.005 or technique == "FLAT"
    if technique == "FLAT":
        flat_render["FLAT"] = rgb
    elif technique in PARALLAX_FAMILY + ("PPDM", "DISPLACE_MODIFIER") and "FLAT" in flat_render:
        # a 0.15 deep relief seen at 45 degrees must move the texture visibly
        diff = np.abs(rgb - flat_render["FLAT"]).mean()
        assert diff > 0.01, f"{technique}: looks like FLAT (mean difference {diff:.4f})"


def test_exact_search_renders_as_the_full_walk(clean_blender, tmp_path):
    """EXACT with Search Steps on this version's loop (unrolled on 4.x, repeat zones on 5.0):
    on a raised square and a ramp (no feature thinner than a step) it renders as the full walk."""
    from dataclasses import replace

    from addon.blender import materials

    scene = _scene()
    img = _height(tmp_path)
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    obj = bpy.context.active_object
    shots = {}
    for search in (0, 4):
        sp = spec("EXACT", img, height_scale=0.15, midlevel=1.0, steps=24)
        obj.data.materials.clear()
        mat = materials.build_material(obj, sp.with_(march=replace(sp.march, search_steps=search)))
        assert ("Search Steps" in materials.parallax_node(mat).inputs) == bool(search)
        shots[search] = _render(scene, str(tmp_path / f"exact{search}.png"))[:, :, :3]
    assert shots[0].std() > 0.005
    assert np.abs(shots[4] - shots[0]).mean() < 2e-3, np.abs(shots[4] - shots[0]).mean()


@pytest.mark.skipif(not os.environ.get("BUMPKIT_COMPAT_EEVEE"),
                    reason="Eevee through software OpenGL compiles for about a minute per shader: "
                           "set BUMPKIT_COMPAT_EEVEE=1 (tools/compat.py --eevee)")
def test_eevee_renders_pom(clean_blender, tmp_path):
    """One Eevee render of the POM group (unrolled on 4.x, repeat zone on 5.0)."""
    from addon.blender import materials

    scene = _scene()
    scene.render.engine = _eevee_id()
    scene.eevee.taa_render_samples = 1
    img = _height(tmp_path)
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    obj = bpy.context.active_object
    kwargs = dict(height_scale=0.15, steps=8, min_steps=4)
    if not REPEAT_ZONES:
        kwargs["loop"] = "UNROLLED"
    materials.build_material(obj, spec("FLAT", img))
    flat = _render(scene, str(tmp_path / "flat.png"))[:, :, :3]
    materials.build_material(obj, spec("POM", img, **kwargs))
    pom = _render(scene, str(tmp_path / "pom.png"))[:, :, :3]
    assert np.isfinite(pom).all() and pom.mean() > 0.02
    assert np.abs(pom - flat).mean() > 0.01


def _has_oiio():
    import importlib.util
    return importlib.util.find_spec("OpenImageIO") is not None


def test_file_backed_height_image_bakes(clean_blender):
    """A height image loaded from a file (as an artist does) through the baking path.

    On the bpy 4.2 wheel, which bundles no OpenImageIO module, the file is read
    through Blender's own loader (addon/io/imageio.py's fallback reader)."""
    from addon.blender import materials

    img = images.load_image(os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                                         "samples", "rivets.png"), non_color=True)
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    mat = materials.build_material(bpy.context.active_object, spec("NORMAL_MAP", img, height_scale=0.03))
    assert mat.get("bumpkit_technique") == "NORMAL_MAP"
    assert bpy.ops.bumpkit.bake_normal_map(height_image=img.name, strength=2.0) == {"FINISHED"}


@pytest.mark.skipif(not _has_oiio(),
                    reason="the bpy 4.2 wheel bundles neither OpenImageIO nor oslquery Python modules, and "
                           "a Cycles render with an OSL script node crashes it (segmentation fault)")
def test_osl_pom_renders_like_nodes(clean_blender, tmp_path):
    """The OSL path (Cycles, CPU, OSL shading system) renders POM close to the node group."""
    from addon.blender import materials

    scene = _scene(16)
    scene.cycles.shading_system = True
    img = _height(tmp_path)
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    obj = bpy.context.active_object
    kwargs = dict(height_scale=0.15, steps=8, min_steps=4)
    materials.build_material(obj, spec("POM", img, use_osl=True, **kwargs))
    osl = _render(scene, str(tmp_path / "osl.png"))[:, :, :3]
    scene.cycles.shading_system = False
    if not REPEAT_ZONES:
        kwargs["loop"] = "UNROLLED"
    materials.build_material(obj, spec("POM", img, **kwargs))
    nodes = _render(scene, str(tmp_path / "nodes.png"))[:, :, :3]
    assert osl.mean() > 0.02
    # the same march: most pixels agree (edges of steps may land on either side)
    assert np.median(np.abs(osl - nodes)) < 0.02
