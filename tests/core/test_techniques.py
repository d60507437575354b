# SPDX-License-Identifier: GPL-3.0-or-later
"""The technique table is the one list of techniques, and every row points at real code.

* No source file of ``addon/``, ``tools/`` or ``bench/`` but ``addon/techniques.py``
  spells a technique list: a tuple,
  list, set or dict-key literal holding two or more technique ids (either
  case) is a list that can drift from the table.
* Every row's ``reference`` (a numpy function in ``addon/core``) imports and
  is callable; every ``node_builder`` names a function defined in its module
  under ``addon/blender/nodes`` (read from the source: those modules need bpy).
* The OSL shaders' ``#define`` constants are those of ``addon/core/constants.py``.
"""

import ast
import importlib
import os
import re

import pytest

from addon import spec as spec_module
from addon import techniques
from addon.core import constants
from addon.core.errors import BumpKitError

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
#: The product, its tools and its benchmarks. Tests are not scanned: a test picks the techniques
#: it exercises (a parametrize list is a choice, not a copy of the table).
SCANNED = ("addon", "tools", "bench")
TABLE_FILE = os.path.join("addon", "techniques.py")
#: Files allowed to spell a technique list, each with its reason.
#: Files allowed to spell a technique list, with the reason (none today).
ALLOWED = {}
IDS = {t.id for t in techniques.TABLE} | {t.key for t in techniques.TABLE}


def _sources():
    for top in SCANNED:
        for folder, dirs, files in os.walk(os.path.join(ROOT, top)):
            dirs[:] = [d for d in dirs if d not in ("__pycache__",) and not d.startswith(".")]
            for name in files:
                if name.endswith(".py"):
                    path = os.path.join(folder, name)
                    yield os.path.relpath(path, ROOT), path


def technique_lists(source):
    """(line, ids) of every literal in ``source`` that holds two or more technique ids."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
            items = node.elts
        elif isinstance(node, ast.Dict):
            items = [k for k in node.keys if k is not None]
        else:
            continue
        names = [e.value for e in items if isinstance(e, ast.Constant) and isinstance(e.value, str)
                 and e.value in IDS]
        if len(set(names)) >= 2:
            found.append((node.lineno, names))
    return found


def test_the_scan_finds_a_list():
    assert technique_lists('X = ("POM", "RELIEF")\n') == [(1, ["POM", "RELIEF"])]
    assert technique_lists('X = {"pom": 1, "cone": 2}\n') == [(1, ["pom", "cone"])]
    assert technique_lists('X = ("POM", "HARD")\nY = ["none", "soft"]\n') == []


def test_no_module_but_the_table_spells_a_technique_list():
    offenders = []
    for rel, path in _sources():
        if rel == TABLE_FILE or rel in ALLOWED:
            continue
        with open(path, encoding="utf-8") as f:
            for line, names in technique_lists(f.read()):
                offenders.append(f"{rel}:{line}: {', '.join(names)}")
    assert not offenders, "technique lists outside addon/techniques.py:\n" + "\n".join(offenders)


def test_allowed_files_still_need_it():
    """An allow-list entry that no longer spells a list is stale: remove it."""
    for rel in ALLOWED:
        path = os.path.join(ROOT, rel)
        if os.path.isfile(path):
            with open(path, encoding="utf-8") as f:
                assert technique_lists(f.read()), f"{rel} is allowed but spells no technique list"


@pytest.mark.parametrize("row", [t for t in techniques.TABLE if t.reference], ids=lambda t: t.id)
def test_references_are_numpy_functions(row):
    module, name = row.reference.split(":")
    fn = getattr(importlib.import_module(f"addon.core.{module}"), name)
    assert callable(fn)


@pytest.mark.parametrize("row", [t for t in techniques.TABLE if t.node_builder], ids=lambda t: t.id)
def test_node_builders_exist(row):
    module, name = row.node_builder.split(":")
    path = os.path.join(ROOT, "addon", "blender", "nodes", module + ".py")
    with open(path, encoding="utf-8") as f:
        tree = ast.parse(f.read())
    defined = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert name in defined, f"{row.id}: {row.node_builder} is not a function of {path}"


def test_rows_are_consistent():
    for t in techniques.TABLE:
        assert t.id == t.id.upper() and t.label and t.description
        assert t.family in (techniques.SHADING, techniques.PARALLAX, techniques.DISTANCE, techniques.GEOMETRY)
        if t.has_osl:
            assert os.path.isfile(os.path.join(ROOT, "shaders", t.osl_shader + ".osl")), t.id
        if t.marches:
            assert t.reference and t.node_builder, t.id
        assert not (t.needs_distance_map and t.needs_cone_map)
    # one code per technique within a shader
    for shader in {t.osl_shader for t in techniques.TABLE if t.has_osl}:
        codes = list(techniques.osl_codes(shader).values())
        assert sorted(codes) == list(range(len(codes))), shader
    assert techniques.get("pom").id == "POM"
    with pytest.raises(KeyError, match="unknown technique"):
        techniques.get("NOPE")


def test_osl_defines_match_the_constants():
    seen = 0
    for name in sorted(os.listdir(os.path.join(ROOT, "shaders"))):
        if not name.endswith(".osl"):
            continue
        with open(os.path.join(ROOT, "shaders", name), encoding="utf-8") as f:
            for key, value in re.findall(r"^#define\s+(\w+)\s+(\S+)", f.read(), re.M):
                assert hasattr(constants, key), f"{name}: #define {key} has no entry in addon/core/constants.py"
                assert float(value) == pytest.approx(getattr(constants, key), rel=0, abs=0), (name, key)
                seen += 1
    assert seen >= 4


def test_core_uses_the_shared_constants():
    from addon.core import image, metrics, raymarch

    assert raymarch.MIN_VZ == constants.MIN_VZ and raymarch.SHADOW_BIAS == constants.SHADOW_BIAS
    assert tuple(image.REC709) == constants.REC709 and tuple(metrics.REC709) == constants.REC709
    assert raymarch.TECHNIQUES == techniques.ids(family=techniques.PARALLAX)


# -- the material spec (bpy-free) ------------------------------------------------
S = spec_module


def _spec(**kw):
    return S.MaterialSpec("POM", object(), **kw)


def test_spec_checks_everything():
    _spec().check()
    for bad, match in ((dict(height_scale=float("inf")), "height scale"),
                       (dict(height_scale=float("nan")), "height scale"),
                       (dict(midlevel=float("nan")), "midlevel"),
                       (dict(wrap="MIRROR"), "wrap"),
                       (dict(march=S.March(steps=0)), "steps"),
                       (dict(march=S.March(refine_steps=65)), "refine steps"),
                       (dict(march=S.March(sampling="CUBIC")), "sampling"),
                       (dict(shadow=S.Shadow("HARD", direction=(0.0, 0.0, 0.0))), "zero"),
                       (dict(shadow=S.Shadow("HARD", direction=(0.0, float("inf"), 1.0))), "light direction"),
                       (dict(shadow=S.Shadow("HARD", softness=0.0)), "softness"),
                       (dict(shadow=S.Shadow("FUZZY")), "shadow mode"),
                       (dict(normal=S.NormalSource(tangent_source="UV")), "tangent source")):
        with pytest.raises(BumpKitError, match=match):
            _spec(**bad).check()
    with pytest.raises(BumpKitError, match="no height image"):
        S.MaterialSpec("POM").check()
    with pytest.raises(BumpKitError, match="unknown technique"):
        S.MaterialSpec("CONE_STEP", object()).check()


def test_spec_refuses_what_the_technique_does_not_have():
    img = object()
    with pytest.raises(BumpKitError, match="OSL offers"):
        S.MaterialSpec("NORMAL_MAP", img, march=S.March(engine="OSL")).check()
    S.MaterialSpec("CONE", img, march=S.March(engine="OSL")).check()
    with pytest.raises(BumpKitError, match="no self-shadowing"):
        S.MaterialSpec("CONE", img, shadow=S.Shadow("HARD")).check()
    with pytest.raises(BumpKitError, match="normal"):
        S.MaterialSpec("CONE", img, normal=S.NormalSource(normal_image=object())).check()
    with pytest.raises(BumpKitError, match="normal"):
        S.MaterialSpec("POM", img, march=S.March(engine="OSL"), normal=S.NormalSource(normal_image=img)).check()
    S.MaterialSpec("PPDM", img, march=S.March(engine="OSL"), shadow=S.Shadow("SOFT")).check()
    S.MaterialSpec("EXACT", img, march=S.March(search_steps=8)).check()
    with pytest.raises(BumpKitError, match="no search"):
        S.MaterialSpec("POM", img, march=S.March(search_steps=8)).check()
    with pytest.raises(BumpKitError, match="search runs in the node groups"):
        S.MaterialSpec("EXACT", img, march=S.March(search_steps=8, engine="OSL")).check()
    with pytest.raises(BumpKitError, match="search steps"):
        S.MaterialSpec("EXACT", img, march=S.March(search_steps=-1)).check()
    with pytest.raises(BumpKitError, match="more than 1024 cells to walk"):
        S.MaterialSpec("EXACT", img, march=S.March(steps=1024, search_steps=1)).check()
    S.MaterialSpec("EXACT", img, march=S.March(steps=1024, search_steps=2)).check()


def test_spec_normal_source_and_frozen():
    n = S.NormalSource(hybrid_image=object(), hybrid_channel="BLUE")
    assert n.source == "HYBRID_BLUE" and S.NormalSource().source == "HEIGHT"
    s = _spec()
    with pytest.raises(Exception):
        s.height_scale = 1.0
    assert s.with_(height_scale=0.2).height_scale == 0.2 and s.height_scale == 0.05
