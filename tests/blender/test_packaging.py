# SPDX-License-Identifier: GPL-3.0-or-later
"""Packaging and the artist workflow (issue 7).

Packaging: the manifest validates with Blender's own tooling, the zip holds
only the add-on, and the zip installs into a temporary Blender user folder
(in a subprocess, so this session's Blender is untouched), registers,
runs an operator, and disables and uninstalls without leaving anything behind.

Workflow: preferences, panels (disabled states say why), Add > BumpKit node
groups (built once, reused, upgraded), the progress job (banded bake equals
the operator's bake), the sample maps (as documented, deterministic,
tileable) and the demo .blend script.
"""

import json
import os
import subprocess
import sys
import tomllib
import zipfile

import bpy
import numpy as np
import pytest

if __name__ == "__main__":  # run as a script (--write-cli-doc): the repository root is not on the path
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
import addon  # noqa: E402
from addon.io import imageio  # noqa: E402
from addon.ops import jobs  # noqa: E402
from addon.ui import menus, preferences  # noqa: E402
from addon.ui import panels as ui  # noqa: E402
from addon.core import heightmap  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))
import build_zip  # noqa: E402
import make_samples  # noqa: E402

PY = sys.executable
OPERATORS = ("bumpkit.bake_normal_map", "bumpkit.compute_tangents", "bumpkit.setup_material",
             "bumpkit.bake_distance_map", "bumpkit.compare")
EXT_PKG = "bl_ext.user_default.bumpkit"


# ---------------------------------------------------------------- manifest and zip

def test_manifest_validates_with_blender_tooling():
    proc = subprocess.run([PY, build_zip.find_blender_ext(), "validate", ROOT], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_manifest_version_is_addon_version():
    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as fh:
        manifest = tomllib.load(fh)
    assert tuple(int(p) for p in manifest["version"].split(".")) == addon.VERSION
    assert manifest["id"] == "bumpkit"
    assert build_zip.code_version() == addon.VERSION


def test_forbidden_entry_detector():
    names = ["__init__.py", "addon/core/texture.py", "tests/test_x.py", "addon/__pycache__/a.cpython-311.pyc",
             ".venv/lib/x.py", "bench/run.py", "samples/bricks.png", "tools/compat.py", "shaders/a.osl"]
    assert build_zip.forbidden_entries(names) == names[2:8]


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory):
    return build_zip.build(str(tmp_path_factory.mktemp("dist")))


def test_zip_holds_the_addon_and_nothing_else(built_zip):
    with zipfile.ZipFile(built_zip) as zf:
        names = set(zf.namelist())
    assert os.path.basename(built_zip) == "bumpkit-%d.%d.%d.zip" % addon.VERSION
    assert build_zip.forbidden_entries(sorted(names)) == []
    # Every source file of the add-on ships (nothing lost to an exclude pattern).
    expected = {"__init__.py", "blender_manifest.toml"}
    for folder in ("addon", "shaders"):
        for dirpath, dirnames, filenames in os.walk(os.path.join(ROOT, folder)):
            dirnames[:] = [d for d in dirnames if d != "__pycache__"]
            for f in filenames:
                if f.endswith((".py", ".osl")):
                    expected.add(os.path.relpath(os.path.join(dirpath, f), ROOT).replace(os.sep, "/"))
    assert expected - names == set()
    assert not any(n.startswith(("tests/", "bench/", "samples/", "docs/", "tools/")) for n in names)
    assert not any(n.endswith(".pyc") or "__pycache__" in n for n in names)


_INSTALL_SCRIPT = r'''
import json, os, sys
import bpy
out = {}
handlers_before = {n: len(getattr(bpy.app.handlers, n)) for n in dir(bpy.app.handlers)
                   if isinstance(getattr(bpy.app.handlers, n), list)}
bpy.ops.wm.read_factory_settings(use_empty=True)
res = bpy.ops.extensions.package_install_files(filepath=sys.argv[-1], repo="user_default",
                                               enable_on_install=True)
out["install"] = sorted(res)
PKG = "bl_ext.user_default.bumpkit"
out["enabled"] = PKG in bpy.context.preferences.addons
out["node_groups_after_enable"] = len(bpy.data.node_groups)
ops = {}
for idname in json.loads(os.environ["BK_OPERATORS"]):
    mod, name = idname.split(".")
    try:
        getattr(getattr(bpy.ops, mod), name).get_rna_type()
        ops[idname] = True
    except KeyError:
        ops[idname] = False
out["operators"] = ops
out["scene_prop"] = hasattr(bpy.types.Scene, "bumpkit")
prefs = bpy.context.preferences.addons[PKG].preferences
out["prefs"] = None if prefs is None else prefs.shader_path
pkg = sys.modules[PKG + ".addon.ui.preferences"]
out["output_folder"] = pkg.default_output_folder()
# run an operator: bake a tiny normal map of a flat height image
img = bpy.data.images.new("flat", 4, 4)
img.pixels.foreach_set([0.5] * 64)
res = bpy.ops.bumpkit.bake_normal_map(height_image="flat")
out["bake"] = sorted(res)
baked = bpy.data.images.get("flat_normal")
out["baked_pixel"] = list(baked.pixels[:4]) if baked else None
# disable
bpy.ops.preferences.addon_disable(module=PKG)
out["enabled_after_disable"] = PKG in bpy.context.preferences.addons
out["classes_left"] = [n for n in dir(bpy.types) if n.startswith("BUMPKIT") or n.startswith("NODE_MT_bumpkit")]
out["scene_prop_after"] = hasattr(bpy.types.Scene, "bumpkit")
stray = []
for n, count in handlers_before.items():
    lst = getattr(bpy.app.handlers, n)
    stray += [f"{n}:{getattr(f, '__module__', '?')}" for f in lst
              if str(getattr(f, "__module__", "")).startswith(PKG)]
out["stray_handlers"] = stray
draw_funcs = getattr(bpy.types.NODE_MT_add.draw, "_draw_funcs", [])
out["stray_menu_draw"] = [f.__module__ for f in draw_funcs if str(getattr(f, "__module__", "")).startswith(PKG)]
cli = sys.modules.get(PKG + ".addon.cli.blender")
out["cli_handle_after"] = None if cli is None else repr(getattr(cli, "_handle", None))
# uninstall
repos = bpy.context.preferences.extensions.repos
index = [i for i, r in enumerate(repos) if r.module == "user_default"][0]
folder = os.path.join(repos[index].directory, "bumpkit")
out["folder_before"] = os.path.isdir(folder)
res = bpy.ops.extensions.package_uninstall(repo_index=index, pkg_id="bumpkit")
out["uninstall"] = sorted(res)
out["folder_after"] = os.path.isdir(folder)
out["enabled_after_uninstall"] = PKG in bpy.context.preferences.addons
print("BKJSON" + json.dumps(out))
'''


def install_roundtrip(zip_path, tmp_path, operators=OPERATORS, python=PY):
    """Install, enable, use, disable and uninstall ``zip_path`` in a subprocess with a
    temporary Blender user folder; returns (what the subprocess saw, the user folder)."""
    user = tmp_path / "user"
    env = dict(os.environ)
    env.update(BLENDER_USER_RESOURCES=str(user / "resources"), BLENDER_USER_CONFIG=str(user / "config"),
               BLENDER_USER_EXTENSIONS=str(user / "extensions"), BLENDER_USER_SCRIPTS=str(user / "scripts"),
               BK_OPERATORS=json.dumps(list(operators)), PYTHONPATH="")
    script = tmp_path / "install.py"
    script.write_text(_INSTALL_SCRIPT)
    # cwd outside the repository: the subprocess must use the installed copy, not ./addon
    proc = subprocess.run([python, str(script), zip_path], capture_output=True, text=True, cwd=str(tmp_path),
                          env=env, timeout=300)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("BKJSON")]
    assert proc.returncode == 0 and lines, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads(lines[-1][len("BKJSON"):]), user


def test_install_enable_run_disable_remove(built_zip, tmp_path):
    out, user = install_roundtrip(built_zip, tmp_path)
    assert out["install"] == ["FINISHED"] and out["enabled"]
    assert out["node_groups_after_enable"] == 0  # enabling never writes into the user's file
    assert out["scene_prop"] and out["prefs"] == "AUTO"
    # user data goes to the extension's user folder inside the temporary user folder
    assert out["output_folder"].startswith(str(user / "extensions"))
    assert out["bake"] == ["FINISHED"]
    assert out["baked_pixel"] == pytest.approx([128 / 255, 128 / 255, 1.0, 1.0], abs=1e-6)
    assert not out["enabled_after_disable"]
    assert out["classes_left"] == [] and not out["scene_prop_after"]
    assert out["stray_handlers"] == [] and out["stray_menu_draw"] == []
    assert out["cli_handle_after"] in (None, "None")
    assert out["folder_before"] and out["uninstall"] == ["FINISHED"]
    assert not out["folder_after"] and not out["enabled_after_uninstall"]
    # this session's Blender is untouched
    assert EXT_PKG not in bpy.context.preferences.addons
    # the team's five operators (last: the others' modules land in parallel)
    assert all(out["operators"].values()), out["operators"]


# ---------------------------------------------------------------- preferences and panels

def test_preferences_defaults_and_output_folder(clean_blender):
    prefs = preferences.get()
    assert prefs.shader_path == "AUTO" and prefs.default_tangent_method == "LENGYEL"
    assert prefs.default_normal_method in dict((i[0], i) for i in preferences.NORMAL_METHODS)
    folder = preferences.output_folder()
    assert os.path.isdir(folder)
    # never the add-on's own folder
    assert not os.path.abspath(folder).startswith(os.path.join(ROOT, "addon"))
    bpy.context.scene.render.engine = "CYCLES"
    bpy.context.scene.cycles.shading_system = False
    assert preferences.use_osl() is False
    bpy.context.scene.cycles.shading_system = True
    assert preferences.use_osl() is (bpy.context.scene.cycles.device == "CPU")


def test_panels_menu_and_settings_registered():
    for name in ("BUMPKIT_PT_shader_editor", "BUMPKIT_PT_material", "NODE_MT_bumpkit_add",
                 "BUMPKIT_OT_run_job", "BUMPKIT_OT_add_node_group", "BUMPKIT_OT_load_height_image"):
        assert hasattr(bpy.types, name), name
    assert bpy.types.BUMPKIT_PT_shader_editor.bl_category == "BumpKit"
    assert isinstance(bpy.context.scene.bumpkit, ui.BumpKitSettings)
    assert menus.draw_add_menu in bpy.types.NODE_MT_add.draw._draw_funcs
    # every operator of ours has a tooltip
    for cls in (jobs.BUMPKIT_OT_run_job, menus.BUMPKIT_OT_add_node_group, ui.BUMPKIT_OT_load_height_image):
        assert cls.__doc__ and len(cls.__doc__.strip()) > 10
        assert cls.bl_options >= {"REGISTER", "UNDO"}


class _Props:
    """Stands in for OperatorProperties: the real operator's RNA, recorded values."""

    def __init__(self, idname):
        mod, name = idname.split(".")
        object.__setattr__(self, "bl_rna", getattr(getattr(bpy.ops, mod), name).get_rna_type())
        object.__setattr__(self, "values", {})

    def __setattr__(self, key, value):
        self.values[key] = value


class FakeLayout:
    """Records what a panel draws (background Blender cannot draw a real panel)."""

    def __init__(self, log=None):
        self.log = [] if log is None else log
        self.enabled = True
        self.use_property_split = False
        self.operator_context = "INVOKE_DEFAULT"

    def _child(self, *a, **k):
        child = FakeLayout(self.log)
        child.parent = self
        return child

    row = column = box = split = _child

    def label(self, text="", icon="NONE"):
        self.log.append(("label", text))

    def prop(self, data, attr, **k):
        assert attr in data.bl_rna.properties, attr
        self.log.append(("prop", attr))

    def prop_search(self, *a, **k):
        self.log.append(("prop_search", a[1]))

    def separator(self, **k):
        pass

    def menu(self, idname, **k):
        self.log.append(("menu", idname))

    def _enabled(self):
        node = self
        while node is not None:
            if not node.enabled:
                return False
            node = getattr(node, "parent", None)
        return True

    def operator(self, idname, text="", icon="NONE"):
        props = _Props(idname)
        self.log.append(("operator", idname, text, self._enabled(), props.values))
        return props


def _draw():
    layout = FakeLayout()
    ui.draw_bumpkit(layout, bpy.context)
    return layout.log


def test_panel_says_why_buttons_are_disabled(clean_blender):
    log = _draw()
    labels = [e[1] for e in log if e[0] == "label"]
    assert "Pick or load a height image" in labels
    assert "Select a mesh with UVs" in labels
    enabled_ops = {e[1] for e in log if e[0] == "operator" and e[3]}
    # with nothing to work on, only loading a height map can run
    assert enabled_ops <= {"bumpkit.load_height_image"}, enabled_ops

    bpy.ops.mesh.primitive_plane_add()
    bpy.context.active_object.data.uv_layers.remove(bpy.context.active_object.data.uv_layers[0])
    labels = [e[1] for e in _draw() if e[0] == "label"]
    assert any("has no UV map" in t for t in labels)


def test_panel_buttons_carry_the_settings(clean_blender):
    bpy.ops.mesh.primitive_plane_add()
    img = bpy.data.images.new("h", 8, 8)
    s = bpy.context.scene.bumpkit
    s.height_image, s.technique, s.height_scale, s.hybrid, s.tangent_method = img, "RELIEF", 0.07, "alpha", "CHEAT"
    log = _draw()
    labels = [e[1] for e in log if e[0] == "label"]
    assert "Pick or load a height image" not in labels and "Select a mesh with UVs" not in labels
    ops = {e[1]: e for e in log if e[0] == "operator"}
    job = [e for e in log if e[0] == "operator" and e[1] == "bumpkit.run_job"][0]
    assert job[3] and job[4]["job"] == "bake_normal_map"
    assert json.loads(job[4]["options"])["image"] == "h" and json.loads(job[4]["options"])["hybrid"] == "alpha"
    assert ops["bumpkit.compute_tangents"][3] and ops["bumpkit.compute_tangents"][4]["method"] == "CHEAT"
    assert ops["bumpkit.bake_normal_map"][4]["height_image"] == "h"
    values = ops["bumpkit.setup_material"][4]
    assert values.get("technique") == "RELIEF"
    assert values.get("height_scale") == pytest.approx(0.07)
    # a generated height image has no file for the comparison to read
    assert "Save the height image to a file first" in labels
    # two selected meshes: tangents run as a job with progress, one step per object
    bpy.ops.mesh.primitive_plane_add(location=(3, 0, 0))
    for o in bpy.context.scene.objects:
        o.select_set(True)
    jobs_drawn = [json.loads(e[4].get("options", "{}")) for e in _draw()
                  if e[0] == "operator" and e[1] == "bumpkit.run_job"]
    assert {"operator": "bumpkit.compute_tangents", "props": {"method": "CHEAT"}} in jobs_drawn
    # RELIEF shows its refinement steps, not POM's minimum
    props = {e[1] for e in log if e[0] == "prop"}
    assert "refine_steps" in props and "min_steps" not in props


def test_panel_draws_and_passes_the_rows_options(clean_blender):
    """What the panel shows for a technique is what it passes to the operator (the technique table)."""
    from addon import techniques

    bpy.ops.mesh.primitive_plane_add()
    s = bpy.context.scene.bumpkit
    s.height_image = bpy.data.images.new("h", 8, 8)
    s.shadow = "HARD"
    for row in techniques.TABLE:
        s.technique = row.id
        log = _draw()
        props = {e[1] for e in log if e[0] == "prop"}
        values = [e for e in log if e[0] == "operator" and e[1] == "bumpkit.setup_material"][0][4]
        for option in ("steps", "min_steps", "refine_steps", "shadow"):
            assert (option in props) == row.uses(option), (row.id, option)
            assert (option in values) == row.uses(option), (row.id, option)
        assert values["engine"] == (preferences.get().shader_path if row.has_osl else "NODES"), row.id
    # the stored shadow reaches PARALLAX (it shadows) and not FLAT (it cannot)
    s.technique = "PARALLAX"
    values = [e for e in _draw() if e[0] == "operator" and e[1] == "bumpkit.setup_material"][0][4]
    assert values["shadow"] == "HARD"


def test_panel_tangent_method_defaults_to_preferences(clean_blender):
    bpy.ops.mesh.primitive_plane_add()
    assert bpy.context.scene.bumpkit.tangent_method == "PREFERENCES"
    ops = {e[1]: e for e in _draw() if e[0] == "operator"}
    assert ops["bumpkit.compute_tangents"][4]["method"] == preferences.get().default_tangent_method


def test_panel_compare_button_uses_the_file(clean_blender, tmp_path):
    img = _height_image(tmp_path, name="bricks_h.png")
    bpy.context.scene.bumpkit.height_image = img
    log = _draw()
    runs = [json.loads(e[4].get("options", "{}")) for e in log if e[0] == "operator" and e[1] == "bumpkit.run_job"
            and json.loads(e[4].get("options", "{}")).get("height_path")]
    assert runs and runs[0]["height_path"] == str(tmp_path / "bricks_h.png")
    assert runs[0]["out_dir"].endswith("compare_bricks_h")
    op = [e for e in log if e[0] == "operator" and e[1] == "bumpkit.compare"][0]
    assert op[3] and op[4]["height_path"] == runs[0]["height_path"]


def test_load_height_image_operator(clean_blender, tmp_path):
    path = str(tmp_path / "ramp.png")
    imageio.write_image(path, np.tile(np.linspace(0, 1, 8, dtype=np.float32), (4, 1)), bits=16)
    assert bpy.ops.bumpkit.load_height_image(filepath=path) == {"FINISHED"}
    img = bpy.context.scene.bumpkit.height_image
    assert img is not None and tuple(img.size) == (8, 4)
    assert img.colorspace_settings.is_data
    with pytest.raises(RuntimeError, match="no such file"):
        bpy.ops.bumpkit.load_height_image(filepath=str(tmp_path / "missing.png"))


# ---------------------------------------------------------------- Add > BumpKit

def _height_image(tmp_path, name="height.png", size=(16, 16), seed=1):
    rng = np.random.default_rng(seed)
    path = str(tmp_path / name)
    imageio.write_image(path, rng.random(size).astype(np.float32), bits=16)
    img = bpy.data.images.load(path)
    return img


def test_add_node_group_creates_reuses_and_upgrades(clean_blender, tmp_path):
    pytest.importorskip("addon.blender.nodes.parallax")
    img = _height_image(tmp_path)
    mat = bpy.data.materials.new("M")
    if mat.node_tree is None:
        mat.use_nodes = True
    assert bpy.ops.bumpkit.add_node_group(kind="POM", height_image=img.name, material="M") == {"FINISHED"}
    nodes = [n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeGroup"]
    assert len(nodes) == 1 and nodes[0].node_tree.name.startswith("BumpKit POM v")
    assert f"[{img.name}]" in nodes[0].node_tree.name
    group = nodes[0].node_tree
    count = len(bpy.data.node_groups)
    assert bpy.ops.bumpkit.add_node_group(kind="POM", height_image=img.name, material="M") == {"FINISHED"}
    nodes = [n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeGroup"]
    assert len(nodes) == 2 and all(n.node_tree == group for n in nodes)
    assert len(bpy.data.node_groups) == count  # reused, not duplicated
    # an older revision is rebuilt in place (the materials that use it follow)
    from addon.blender.nodes import common
    group[common.REVISION_KEY] = -1
    group.nodes.clear()
    bpy.ops.bumpkit.add_node_group(kind="POM", height_image=img.name, material="M")
    assert group[common.REVISION_KEY] >= 0 and len(group.nodes) > 2
    assert group in menus.bumpkit_groups()
    assert bpy.ops.bumpkit.add_node_group(kind="EXISTING", group_name=group.name, material="M") == {"FINISHED"}


def test_add_node_group_refuses_bad_input(clean_blender):
    mat = bpy.data.materials.new("M")
    if mat.node_tree is None:
        mat.use_nodes = True
    with pytest.raises(RuntimeError, match="choose the height image"):
        bpy.ops.bumpkit.add_node_group(kind="RELIEF", material="M")
    with pytest.raises(RuntimeError, match="no image named"):
        bpy.ops.bumpkit.add_node_group(kind="RELIEF", height_image="nope", material="M")
    with pytest.raises(RuntimeError, match="no shader node group"):
        bpy.ops.bumpkit.add_node_group(kind="EXISTING", group_name="nope", material="M")
    with pytest.raises(RuntimeError, match="Shader Editor"):
        bpy.ops.bumpkit.add_node_group(kind="RELIEF", height_image="x")  # no editor, no material


# ---------------------------------------------------------------- jobs (progress, cancel)

@pytest.mark.parametrize("method,wrap,rows", [("central", "repeat", 5), ("sobel", "clamp", 3),
                                              ("forward", "clamp", 7), ("scharr", "repeat", 1)])
def test_banded_bake_equals_whole_bake(method, wrap, rows):
    rng = np.random.default_rng(3)
    h = rng.random((23, 17)).astype(np.float32)
    whole = heightmap.bake_normal_map(h, strength=3.0, method=method, wrap=wrap, bits=32)
    gen = jobs.bake_in_bands(h, rows_per_band=rows, strength=3.0, method=method, wrap=wrap, bits=32)
    fractions = []
    try:
        while True:
            f, _ = next(gen)
            fractions.append(f)
    except StopIteration as stop:
        banded = stop.value
    np.testing.assert_array_equal(banded, whole)
    assert fractions == sorted(fractions) and fractions[-1] == 1.0 and len(fractions) == -(-23 // rows)


@pytest.mark.parametrize("hybrid,bits", [("none", "8"), ("alpha", "16"), ("blue", "32")])
def test_bake_job_matches_bake_operator(clean_blender, tmp_path, hybrid, bits):
    img = _height_image(tmp_path, size=(12, 20), seed=7)
    reports = jobs.run_sync("bake_normal_map", bpy.context, image=img.name, name="by_job", strength=2.5,
                            hybrid=hybrid, bits=int(bits), method="sobel")
    assert reports and reports[0][0] == "INFO" and "by_job" in reports[0][1]
    assert bpy.ops.bumpkit.bake_normal_map(height_image=img.name, output_name="by_op", strength=2.5,
                                           hybrid=hybrid, bits=bits, method="sobel") == {"FINISHED"}
    a, b = bpy.data.images["by_job"], bpy.data.images["by_op"]
    pa = np.array(a.pixels[:], np.float32)
    pb = np.array(b.pixels[:], np.float32)
    np.testing.assert_array_equal(pa, pb)
    assert a.alpha_mode == b.alpha_mode and a.colorspace_settings.is_data
    # the operator through run_job (EXEC) reports the same and refuses to overwrite
    with pytest.raises(RuntimeError, match="already exists"):
        bpy.ops.bumpkit.run_job(job="bake_normal_map", options=json.dumps({"image": img.name, "name": "by_job"}))


def test_bake_job_overwrite_only_when_asked(clean_blender, tmp_path):
    img = _height_image(tmp_path, size=(8, 8), seed=2)
    jobs.run_sync("bake_normal_map", bpy.context, image=img.name, strength=1.0)
    first = bpy.data.images[img.name.rsplit(".", 1)[0] + "_normal"]
    before = np.array(first.pixels[:], np.float32)
    with pytest.raises(Exception, match="already exists"):
        jobs.run_sync("bake_normal_map", bpy.context, image=img.name, strength=5.0)
    jobs.run_sync("bake_normal_map", bpy.context, image=img.name, strength=5.0, overwrite=True)
    after = bpy.data.images[first.name]
    assert after == first  # refilled in place: materials using it follow
    assert np.abs(np.array(after.pixels[:], np.float32) - before).max() > 0.05
    assert len([i for i in bpy.data.images if i.name.startswith(first.name)]) == 1


def test_job_cancel_runs_cleanup(clean_blender):
    state = {"cleaned": False, "steps": 0}

    @jobs.job("_test_cancel", "Test")
    def _job(context, n=100):
        try:
            for i in range(n):
                state["steps"] += 1
                yield i / n, "step"
            return [("INFO", "done")]
        finally:
            state["cleaned"] = True

    try:
        run = jobs.JobRun("_test_cancel", bpy.context, {"n": 100})
        for _ in range(3):
            assert not run.step()
        assert run.fraction == pytest.approx(0.02)
        run.cancel()
        assert state == {"cleaned": True, "steps": 3} and run.done
        assert jobs.run_sync("_test_cancel", bpy.context, n=2) == [("INFO", "done")]
    finally:
        jobs.JOBS.pop("_test_cancel", None)


def test_run_job_refuses_bad_input(clean_blender):
    with pytest.raises(RuntimeError, match="unknown job"):
        bpy.ops.bumpkit.run_job(job="nope")
    with pytest.raises(RuntimeError, match="JSON object"):
        bpy.ops.bumpkit.run_job(job="bake_normal_map", options="[1, 2]")
    with pytest.raises(RuntimeError, match="no height image"):
        bpy.ops.bumpkit.run_job(job="bake_normal_map", options='{"image": "missing"}')
    with pytest.raises(RuntimeError, match="select one or more mesh"):
        bpy.ops.bumpkit.run_job(job="operator_per_object", options='{"operator": "bumpkit.compute_tangents"}')


def test_per_object_job_runs_tangents(clean_blender):
    for x in (0, 3):
        bpy.ops.mesh.primitive_plane_add(location=(x, 0, 0))
    for o in bpy.context.scene.objects:
        o.select_set(True)
    reports = jobs.run_sync("operator_per_object", bpy.context, operator="bumpkit.compute_tangents",
                            props={"method": "LENGYEL"})
    assert len(reports) == 2 and all(level == "INFO" for level, _ in reports)
    for o in bpy.context.scene.objects:
        assert "bumpkit_tangent" in o.data.attributes


def _tiny_compare(tmp_path, out):
    path = str(tmp_path / "h.png")
    if not os.path.exists(path):
        y, x = np.mgrid[0:16, 0:16] / 16.0
        imageio.write_image(path, (0.5 + 0.5 * ((x > 0.5) ^ (y > 0.5))).astype(np.float32), bits=16)
    return dict(height_path=path, out_dir=str(tmp_path / out), engine="cycles", angles="45",
                techniques="flat,pom", resolution=16, samples=1, height_scale=0.1)


def test_compare_job_cancel_removes_the_scene(clean_blender, tmp_path):
    opts = _tiny_compare(tmp_path, "cancel")
    scenes, objects = len(bpy.data.scenes), len(bpy.data.objects)
    run = jobs.JobRun("compare", bpy.context, opts)
    run.step()
    run.step()  # the scene is built, the first render is next
    assert len(bpy.data.scenes) == scenes + 1
    run.cancel()
    assert len(bpy.data.scenes) == scenes and len(bpy.data.objects) == objects
    assert not os.path.exists(os.path.join(opts["out_dir"], "metrics.json"))
    with pytest.raises(RuntimeError, match="no height map"):
        bpy.ops.bumpkit.run_job(job="compare", options="{}")


# ---------------------------------------------------------------- samples and demo

SAMPLE_NAMES = ("bricks", "cobblestones", "rivets", "text")


@pytest.mark.parametrize("name", SAMPLE_NAMES)
def test_sample_files_are_as_documented(name):
    data = imageio.read_image(os.path.join(ROOT, "samples", name + ".png"))
    assert data.pixels.shape == (512, 512, 1) and data.bits == 16 and data.pixels.dtype == np.uint16
    h = data.pixels[:, :, 0].astype(np.float64) / 65535.0
    assert h.min() < 0.35 and h.max() > 0.99  # a real relief, white = high
    assert np.any(data.pixels % 257 != 0)  # real 16-bit codes, not 8-bit codes stored wide (c * 257)


@pytest.mark.parametrize("name", ("bricks", "cobblestones", "rivets"))
def test_tileable_samples_tile(name):
    h = imageio.read_height(os.path.join(ROOT, "samples", name + ".png")).astype(np.float64)
    # the step across the wrap seam is no larger than the typical step inside the image
    inner_x = np.abs(np.diff(h, axis=1)).mean()
    inner_y = np.abs(np.diff(h, axis=0)).mean()
    assert np.abs(h[:, 0] - h[:, -1]).mean() < 2.0 * inner_x
    assert np.abs(h[0, :] - h[-1, :]).mean() < 2.0 * inner_y


def test_text_sample_has_letters():
    h = imageio.read_height(os.path.join(ROOT, "samples", "text.png"))
    # the first line, "BUMP": the raised fraction of its band is a real glyph coverage, not empty or full
    band = h[90:170, 60:450] > 0.9
    assert 0.1 < band.mean() < 0.6
    assert make_samples.glyph_mask("I").sum() == 3 + 3 + 5  # top serif, bottom serif, the stem between


def test_samples_regenerate_identically(tmp_path):
    make_samples.make_all(str(tmp_path), size=512, names=["rivets", "bricks"])
    for name in ("rivets", "bricks"):
        a = imageio.read_image(str(tmp_path / (name + ".png"))).pixels
        b = imageio.read_image(os.path.join(ROOT, "samples", name + ".png")).pixels
        np.testing.assert_array_equal(a, b)
    with pytest.raises(Exception, match="refusing to overwrite"):
        make_samples.make_all(str(tmp_path), size=64, names=["rivets"])


def test_demo_blend_script(clean_blender, tmp_path):
    out = tmp_path / "demo.blend"
    proc = subprocess.run([PY, os.path.join(ROOT, "tools", "make_demo_blend.py"), "-o", str(out),
                           "--techniques", "FLAT,NORMAL_MAP,POM", "--height",
                           os.path.join(ROOT, "samples", "rivets.png")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode in (0, 1), proc.stderr[-2000:]
    assert out.is_file()
    built = proc.stdout.strip().splitlines()[-1]
    unavailable = [ln for ln in proc.stderr.splitlines() if ln.startswith("unavailable:")]
    # every technique is either built or reported, never silently missing
    for tech in ("FLAT", "NORMAL_MAP", "POM"):
        assert (tech in built) != any(ln.startswith(f"unavailable: {tech}:") for ln in unavailable)
    assert (proc.returncode == 0) == (not unavailable)
    # the file reopens with its baked maps: images made in memory were packed
    bpy.ops.wm.open_mainfile(filepath=str(out))
    assert {o.name for o in bpy.data.objects} >= {"BumpKit FLAT", "BumpKit POM", "Demo Camera", "Demo Sun"}
    for img in bpy.data.images:
        if img.source == "GENERATED":
            assert img.generated_type != "BLANK", f"{img.name} was not packed"
    if "NORMAL_MAP" in built:
        baked = [i for i in bpy.data.images if i.packed_file is not None]
        assert baked, "the baked normal map is missing"
        px = np.array(baked[0].pixels[:], np.float32).reshape(-1, 4)
        assert px[:, 2].mean() > 0.7  # mostly facing up (b = (n_z + 1) / 2), not an empty image
    bad = subprocess.run([PY, os.path.join(ROOT, "tools", "make_demo_blend.py"), "-o", str(out),
                          "--techniques", "NOPE"], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "unknown technique" in bad.stderr
    again = subprocess.run([PY, os.path.join(ROOT, "tools", "make_demo_blend.py"), "-o", str(out),
                            "--techniques", "FLAT"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 1 and "refusing to overwrite" in again.stderr


# ---------------------------------------------------------------- docs

def test_cli_reference_lists_every_option():
    """docs/cli.md is generated from --help; every command and option of the parser must be in it."""
    import argparse

    from addon import cli

    with open(os.path.join(ROOT, "docs", "cli.md"), encoding="utf-8") as fh:
        doc = fh.read()
    parser = cli.build_parser()
    sub = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)][0]
    assert len(sub.choices) >= 4
    missing = []
    for name, p in sub.choices.items():
        if f"usage: bumpkit {name}" not in doc:
            missing.append(name)
        for action in p._actions:
            missing += [f"{name} {opt}" for opt in action.option_strings if opt not in doc]
    assert missing == [], "regenerate docs/cli.md: " + ", ".join(missing)


def test_user_guide_covers_the_workflow():
    with open(os.path.join(ROOT, "docs", "user_guide.md"), encoding="utf-8") as fh:
        guide = fh.read()
    for needed in ("Install", "Add > BumpKit", "Which technique when", "Esc", "cli.md", "Preferences"):
        assert needed in guide, needed
    # the measured table names every technique of the comparison
    for tech in ("flat", "bump", "normal_map", "parallax", "parallax_limited", "relief", "pom", "ppdm"):
        assert f"| {tech} |" in guide, tech


class _FakeOp:
    """The modal operator's methods on a plain object (Blender cannot make an operator
    instance outside a window), with report() recorded."""

    modal = jobs.BUMPKIT_OT_run_job.modal
    _finish = jobs.BUMPKIT_OT_run_job._finish
    _status = jobs.BUMPKIT_OT_run_job._status

    def __init__(self, run):
        self._run, self._timer, self.reports = run, None, []

    def report(self, level, message):
        self.reports.append((set(level), message))


def _event(kind, value="NOTHING"):
    from types import SimpleNamespace
    return SimpleNamespace(type=kind, value=value)


def test_modal_runs_to_the_end_and_reports(clean_blender):
    state = {"cleaned": False}

    @jobs.job("_test_modal", "Test")
    def _job(context, n=5):
        try:
            for i in range(n):
                yield i / n, "step"
            return [("INFO", "all done")]
        finally:
            state["cleaned"] = True

    try:
        op = _FakeOp(jobs.JobRun("_test_modal", bpy.context, {}))
        assert op.modal(bpy.context, _event("MOUSEMOVE")) == {"PASS_THROUGH"}
        result, ticks = {"RUNNING_MODAL"}, 0
        while result == {"RUNNING_MODAL"} and ticks < 100:
            result, ticks = op.modal(bpy.context, _event("TIMER")), ticks + 1
        assert result == {"FINISHED"} and op.reports == [({"INFO"}, "all done")] and state["cleaned"]

        state["cleaned"] = False
        op = _FakeOp(jobs.JobRun("_test_modal", bpy.context, {"n": 10 ** 9}))
        assert op.modal(bpy.context, _event("TIMER")) == {"RUNNING_MODAL"}
        assert op.modal(bpy.context, _event("ESC", "PRESS")) == {"CANCELLED"}
        assert state["cleaned"] and "cancelled" in op.reports[-1][1] and op.reports[-1][0] == {"WARNING"}
    finally:
        jobs.JOBS.pop("_test_modal", None)


def test_add_menu_lists_builders_and_groups(clean_blender, tmp_path):
    from types import SimpleNamespace

    layout = FakeLayout()
    menus.NODE_MT_bumpkit_add.draw(SimpleNamespace(layout=layout), bpy.context)
    kinds = [e for e in layout.log if e[0] == "operator"]
    assert [e[4]["kind"] for e in kinds] == [k for k, _l, _i, _d in menus.KINDS]
    assert all(e[1] == "bumpkit.add_node_group" for e in kinds)
    img = _height_image(tmp_path)
    menus.build_group("RELIEF", img)
    layout = FakeLayout()
    menus.NODE_MT_bumpkit_add.draw(SimpleNamespace(layout=layout), bpy.context)
    existing = [e[4]["group_name"] for e in layout.log if e[0] == "operator" and e[4].get("kind") == "EXISTING"]
    assert len(existing) == 1 and existing[0].startswith("BumpKit RELIEF v")  # not its inner step groups
    # only shader editors get the entry
    outer = FakeLayout()
    menus.draw_add_menu(SimpleNamespace(layout=outer), SimpleNamespace(space_data=SimpleNamespace(tree_type="GeometryNodeTree")))
    assert outer.log == []



CLI_INTRO = """# BumpKit command line reference

Every command runs headless, without opening Blender's window, in two ways:

- `python -m addon COMMAND ...` from the repository with the project's venv (`.venv/bin/python`,
  made by `make venv`; the real Blender runs inside it as the `bpy` module);
- `blender -b -c bumpkit COMMAND ...` with an installed BumpKit extension (the command is
  registered with `bpy.utils.register_cli_command` while the add-on is enabled).

Exit status, for every command: **0** everything succeeded, **1** any input failed (the others
are still processed; a summary closes the run), **2** usage error, **130** / **143** interrupted
by SIGINT / SIGTERM (see [Guarantees](#guarantees)). Progress goes to stderr.
Outputs are never overwritten unless `--overwrite` is given. The baking commands also run on
many processes or machines (`--workers`, `--scheduler`, `--resume`: [farm.md](farm.md)); there,
exit status 2 also means a cluster that cannot run the batch (nothing submitted). Conventions (height in [0, 1],
white is high, `t` grows upward, OpenGL normals, one height scale H in object units for every
technique) are those of the project's conventions page and [the user guide](user_guide.md).

The blocks below are the commands' own `--help` output. After changing an option, regenerate
this page with `.venv/bin/python tests/test_packaging.py --write-cli-doc`; a test checks that
every option of every command is here.
"""

CLI_COMMANDS = (("bake-normal", "Bake normal or hybrid maps"), ("bake-distance", "Bake distance-map atlases"),
                ("bake-height", "Integrate normal maps back into height maps"),
                ("bake-ao", "Bake ambient occlusion maps"),
                ("bake-curvature", "Bake curvature (cavity) maps"),
                ("tangents", "Tangent frames in a .blend"),
                ("compare", "Comparison renders against the Displace modifier"))

CLI_EXAMPLES = """## Examples

```sh
# normal map matching the Displace modifier on a 2 x 2 plane (512 px texture: texel = 2/512)
python -m addon bake-normal samples/bricks.png -o out/bricks_normal.png --height-scale 0.06 --texel-size 0.00390625 --bits 16
# hybrid maps for every sample, 16-bit TIFF
python -m addon bake-normal samples/*.png --out-dir out/maps --hybrid alpha --format tif --bits 16
# distance atlas with 16 slices
python -m addon bake-distance samples/rivets.png -o out/rivets_distance.png --slices 16
# the way back: the normal map integrated into the height (same options as the bake)
python -m addon bake-height out/bricks_normal.png -o out/bricks_height.png --height-scale 0.06 --texel-size 0.00390625
# ambient occlusion (as Cycles bakes it from the displaced mesh) and a two-scale cavity map
python -m addon bake-ao samples/bricks.png -o out/bricks_ao.png --height-scale 0.06 --texel-size 0.00390625 --radius 0.06
python -m addon bake-curvature samples/bricks.png -o out/bricks_cavity.png --height-scale 0.06 --texel-size 0.00390625 --blur 0,3
# tangents written into a new .blend
python -m addon tangents scene.blend --object Plane --method LENGYEL --space TEXTURE -o scene_tangents.blend
# small comparison, Cycles, three view angles
python -m addon compare samples/bricks.png --out out/compare --engine cycles --angles 70,45,25 --resolution 64 --samples 2
# 200 maps on two local worker processes; rerun with --resume after an interruption
python -m addon bake-normal library/*.png --out-dir out/library --bits 16 --workers 2
python -m addon bake-normal library/*.png --out-dir out/library --bits 16 --workers 2 --resume
# on a running Dask cluster whose workers see the same paths (docs/farm.md)
python -m addon bake-normal /mnt/library/*.png --out-dir /mnt/library/normal --scheduler tcp://10.0.0.5:8786
# the same from an installed Blender
blender -b -c bumpkit bake-normal height.png -o normal.png --strength 4
```
"""


CLI_GUARANTEES = """## Guarantees

What every command promises; the tests in `tests/hostile/` check each point.

- **Exit status.** 0: everything succeeded. 1: an input failed: an unreadable or invalid input,
  or a failure of the system (a full disk, no permission, a read-only file system, an output
  folder that cannot be created, a name too long for the file system, an output path that is a
  folder, a file name that is not valid UTF-8). The message names the path; the other inputs are
  still processed and the summary is printed. 2: an impossible command, refused before anything
  is read or written: bad options, `--out-dir` naming a file, or a run whose outputs would
  replace one of its own inputs (by path, symbolic link or hard link; for example a second
  `bake-normal maps/*.png --out-dir maps --overwrite`). 130 / 143: interrupted by SIGINT /
  SIGTERM. Never a traceback for bad input or a system failure, never 0 after a failure or an
  interrupt.
- **Outputs appear whole or not at all.** Each output is written to a temporary beside it,
  `.NAME.bumpkit-tmp-PID.EXT`, flushed to the disk and checked before it is renamed into place:
  an image is decoded back and compared with what was meant (whole up to 64 MiB of pixels, else
  its header and last row), a sidecar or text read back, a saved .blend read back (its blocks
  listed and the object found). A full disk is therefore an error even where the image library
  does not report it. With `--overwrite` the old file stays until its replacement was verified;
  without it, a file that appears meanwhile is never replaced. A distance atlas and its sidecar
  appear together. Temporaries left by a killed run (its PID dead) are removed by the next
  write into that folder.
- **Permissions.** New outputs get `0666` less the umask, as `cp` gives (0644 with the usual
  umask 022); `tangents --in-place` keeps the file's own mode.
- **Interrupts.** Ctrl-C (SIGINT) or SIGTERM stops the run after the current block of work; the
  output being written is discarded with its temporary, every finished output is whole. The
  summary on stdout says `COMMAND: interrupted: N of M done, F failed` and stderr
  `bumpkit COMMAND: interrupted: N of M done`; the exit status is 130 or 143.
- **Inputs are checked before they are read.** Refused with a message naming the file: missing,
  a folder, not a regular file (a FIFO, a device such as /dev/zero, a socket: they would never
  end), empty, an unsupported format, a header claiming more than 16384 x 16384 x 4 values,
  truncated or corrupt, NaN or infinite values. `tangents` refuses a file that is not a .blend
  (by its first bytes) or is truncated.
- **Alpha never enters a height.** Files are read with alpha unassociated (colour never
  multiplied by alpha), so grey+alpha, RGBA and palette PNGs with transparency bake exactly as
  the same file without alpha; alpha is the height only with `--channel A`.
- **Standard streams.** A reader that goes away (`| head`) or a closed stdout / stderr does not
  stop the run or change its exit status; bytes of a name that are not valid UTF-8 are printed
  as `\\xNN`.
- **.blend files run no code.** `tangents` opens the file with its scripts disabled whatever the
  preferences say (also under `blender -b -c bumpkit`). `--in-place` writes the real file behind
  a symbolic link (the link stays) and keeps its compression and mode.
- **Caches cannot go stale.** An atlas file stores the hash of the height and options it was
  made from (`source_hash`) and of its own values (`atlas_hash`); reading it refuses values that
  no longer match, and a sidecar that disagrees with the layout in the file. Atlas and cone-map
  images inside Blender are reused only for the same height pixels and options, rebaked in
  place when the height changed, and refused when their own pixels were edited (Overwrite
  rebakes them). Temporary folders are private to the user and the process (mode 0700).
"""


def cli_reference_text():
    """docs/cli.md, made from the commands' own ``--help`` (fixed width: COLUMNS=100)."""
    def helptext(args):
        env = dict(os.environ, COLUMNS="100")
        return subprocess.run([PY, "-m", "addon"] + args + ["--help"], capture_output=True, text=True,
                              env=env, cwd=ROOT).stdout.rstrip()

    parts = [CLI_INTRO, "## Commands\n\n```text\n" + helptext([]) + "\n```\n"]
    for name, title in CLI_COMMANDS:
        parts.append(f"## `{name}`: {title}\n\n```text\n" + helptext([name]) + "\n```\n")
    parts.append(CLI_GUARANTEES)
    parts.append(CLI_EXAMPLES)
    return "\n".join(parts)


if __name__ == "__main__" and "--write-cli-doc" in sys.argv:
    with open(os.path.join(ROOT, "docs", "cli.md"), "w", encoding="utf-8") as fh:
        fh.write(cli_reference_text())
    print("wrote docs/cli.md")
