# SPDX-License-Identifier: GPL-3.0-or-later
"""``compare --tangents``: each tangent method's normal-mapped surface against the Displace
modifier's normals, on the meshes where the methods differ (made here: a sheared-UV plane and
mirrored UV islands; the sphere is left to the documented run for time).

Expected from the geometry, not tuned on a run: texture-space frames (LENGYEL) hold the
shear exactly, an orthonormal frame cannot (the cross term of the sheared UVs is lost); CHEAT
ignores the UVs and has no handedness, so the mirrored half shades wrong; every UV-aware method
splits the mirror seam.
"""

import json
import os

import numpy as np
import pytest

from addon.cli import main
from addon.io.imageio import write_image


def _height(path, n=64):
    s = (np.arange(n) + 0.5) / n
    S, T = np.meshgrid(s, s)
    h = 0.5 + 0.2 * np.sin(2 * np.pi * 2 * S) * np.cos(2 * np.pi * 3 * T)
    h += 0.15 * np.sin(2 * np.pi * (3 * S + T))
    write_image(str(path), ((h - h.min()) / np.ptp(h)).astype(np.float32), bits=16, overwrite=True)


def _run(tmp_path, extra=()):
    src = tmp_path / "h.png"
    _height(src)
    out = tmp_path / "out"
    from addon.compare import tangents
    opts = tangents.TangentOptions(str(src), str(out), methods=("LENGYEL", "CHEAT", "MIKKTSPACE"),
                                   meshes=("sheared", "mirrored"), resolution=48)
    return src, out, opts, tangents


def test_tangent_methods_against_displace(clean_blender, tmp_path):
    src, out, opts, tangents = _run(tmp_path)
    results = tangents.run_tangent_comparison(opts)
    got = {(r["mesh"], r["method"], r["space"]): r for r in results}
    assert len(results) == 2 * (1 + 3 * 2)
    for name in tangents.output_names(opts):
        assert os.path.isfile(out / name), name
    doc = json.loads((out / "tangents.json").read_text())
    assert len(doc["results"]) == len(results)
    assert "| sheared | LENGYEL | TEXTURE |" in (out / "tangents.md").read_text()
    none = {k: got[k, "NONE", "-"]["median_deg"] for k in ("sheared", "mirrored")}
    # the relief is visible: ignoring it costs degrees
    assert min(none.values()) > 2.0
    # texture space holds the shear; the orthonormal frame cannot
    assert got["sheared", "LENGYEL", "TEXTURE"]["median_deg"] < 0.2
    assert got["sheared", "LENGYEL", "TANGENT"]["median_deg"] > 0.5
    # mirrored islands: UV-aware frames split the seam and match; CHEAT does not
    assert got["mirrored", "LENGYEL", "TANGENT"]["p95_deg"] < 0.3
    assert got["mirrored", "MIKKTSPACE", "TEXTURE"]["p95_deg"] < 0.3
    assert got["mirrored", "CHEAT", "TANGENT"]["median_deg"] > 0.5 * none["mirrored"]
    # and nothing is replaced unless asked
    from addon.core.errors import OutputExistsError
    with pytest.raises(OutputExistsError):
        tangents.run_tangent_comparison(opts)


def test_cli_refuses_an_unknown_method(tmp_path):
    src = tmp_path / "h.png"
    _height(src, 16)
    assert main(["compare", str(src), "--out", str(tmp_path / "o"), "--tangents", "LENGYEL,NOPE"]) == 1
    assert not (tmp_path / "o").exists()
