# SPDX-License-Identifier: GPL-3.0-or-later
"""Shading normals (and UVs) of the marching groups on transformed objects, in both engines.

A ramp h = s on the harness plane (2 x 2 object units, UVs 0..1, texture-space
attributes S = (2, 0, 0), T = (0, 2, 0)): the relief P + (h - m) H N has the
object-space normal (S + H N) x T ~ (-2H, 0, 4), whatever the object's
transform; in world space it is normalize(M^-T n_obj) for the object matrix M
(analytic; this is also what Cycles renders). Objects: rotated, rotated and
non-uniformly scaled (2, 1, 0.5), and mirrored (a negative scale).

Measured before the skeleton built the inverse transpose by hand (bpy 5.0.1):
POM on the (2, 1, 0.5) ramp gave (-0.019, 0, 1.000) in Cycles but
(-0.288, 0, 0.957) in Eevee, 15.7 degrees off: Eevee's Vector Transform of
type NORMAL applies M, not M^-T.
Bounds: Cycles 2e-4 (float32 arithmetic and the frame solve), Eevee 2e-3 (its
half-float render output, as the other Eevee normal tests).
"""

import math

import bpy
import numpy as np
import pytest
from mathutils import Matrix

import parallax_harness as ph
from specs import group_spec

from addon.blender.nodes import cone, parallax as px, ppdm
from addon.io import distance_maps

H = 0.05
W = 32
TRANSFORMS = {
    "rotated": Matrix.Rotation(0.4, 4, "Z") @ Matrix.Rotation(0.25, 4, "X"),
    "scaled": Matrix.Rotation(0.4, 4, "Z") @ Matrix.Rotation(0.25, 4, "X") @ Matrix.Diagonal((2.0, 1.0, 0.5, 1.0)),
    "mirrored": Matrix.Rotation(0.3, 4, "Z") @ Matrix.Diagonal((-1.5, 1.0, 1.0, 1.0)),
}


def _ramp():
    return np.tile((np.arange(W) + 0.5) / W, (W, 1)).astype(np.float32)


def _expected(matrix):
    n_obj = np.array([-2.0 * H, 0.0, 4.0])
    m3 = np.array(matrix.to_3x3())
    n = np.linalg.inv(m3).T @ n_obj
    return n / np.linalg.norm(n)


def _render(sc, group, engine, tmp_path, tag, output):
    mat = bpy.data.materials.new(tag)
    nt = mat.node_tree
    nt.nodes.clear()
    uvn = nt.nodes.new("ShaderNodeUVMap")
    uvn.uv_map = "UVMap"
    node = nt.nodes.new("ShaderNodeGroup")
    node.node_tree = group
    nt.links.new(uvn.outputs["UV"], node.inputs["UV"])
    node.inputs["Height Scale"].default_value = H
    node.inputs["Midlevel"].default_value = 1.0
    if output == "UV":
        return ph.render_emission(sc, mat, node.outputs["UV"], engine, tmp_path / f"{tag}.exr")
    # Eevee clamps negative emission to 0: render (n + 1) / 2 and decode.
    enc = nt.nodes.new("ShaderNodeVectorMath")
    enc.operation = "MULTIPLY_ADD"
    enc.inputs[1].default_value = (0.5, 0.5, 0.5)
    enc.inputs[2].default_value = (0.5, 0.5, 0.5)
    nt.links.new(node.outputs["Normal"], enc.inputs[0])
    out = ph.render_emission(sc, mat, enc.outputs["Vector"], engine, tmp_path / f"{tag}.exr")
    out[..., :3] = out[..., :3] * 2.0 - 1.0
    return out


def _inside(normal, uv):
    return (normal[..., 3] > 0.999) & np.all((uv[..., :2] > 2.0 / W) & (uv[..., :2] < 1 - 2.0 / W), axis=-1)


def _scene(name):
    return ph.build_plane_scene(elevation_deg=60.0, resolution=(32, 32), obj_matrix=np.array(TRANSFORMS[name]))


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
@pytest.mark.parametrize("name", sorted(TRANSFORMS))
def test_pom_normal_and_uv_on_transformed_objects(clean_blender, tmp_path, no_aniso, name, engine):
    sc = _scene(name)
    img, _ = ph.height_image(_ramp(), tmp_path)
    eng = "CYCLES" if engine == "CYCLES" else ph.eevee_engine()
    g = px.ensure_parallax_group(group_spec("POM", img, wrap="CLAMP", tangent_source="ATTRIBUTE", steps=32,
                                            sampling="LINEAR" if engine == "CYCLES" else "EXACT"))
    normal = _render(sc, g, eng, tmp_path, "n", "Normal")
    uv = _render(sc, g, eng, tmp_path, "uv", "UV")
    inside = _inside(normal, uv)
    assert inside.sum() > 100
    err = np.abs(normal[..., :3][inside] - _expected(TRANSFORMS[name]))
    assert np.max(err) < (2e-4 if engine == "CYCLES" else 2e-3), (name, engine, np.max(err, axis=0))
    # the UVs too: the reference marches the same camera rays in object space
    ref = ph.reference(sc, "POM", _ramp(), H, 1.0, steps=32, min_steps=8, wrap="clamp")
    ref.valid &= uv[..., 3] > 0.999
    st = ph.compare_uv(uv, ref)
    assert st["valid"] > 100 and st["median"] < (1e-4 if engine == "CYCLES" else 1e-3), st


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
@pytest.mark.parametrize("name", sorted(TRANSFORMS))
@pytest.mark.parametrize("technique", ["PPDM", "CONE"])
def test_distance_family_normal_on_transformed_objects(clean_blender, tmp_path, no_aniso, technique, name, engine):
    """PPDM and CONE share the skeleton's normal stage: both engines equal the analytic normal
    on rotated, non-uniformly scaled and mirrored objects."""
    sc = _scene(name)
    img, _ = ph.height_image(_ramp(), tmp_path)
    spec = group_spec(technique, img, tangent_source="ATTRIBUTE", steps=16)
    if technique == "PPDM":
        atlas, layout = distance_maps.ensure_distance_atlas(img)
        g = ppdm.ensure_ppdm_group(spec, atlas, layout)
    else:
        cone_map, layout = distance_maps.ensure_cone_map(img)
        g = cone.ensure_cone_group(spec, cone_map, layout)
    eng = "CYCLES" if engine == "CYCLES" else ph.eevee_engine()
    normal = _render(sc, g, eng, tmp_path, "n", "Normal")
    uv = _render(sc, g, eng, tmp_path, "uv", "UV")
    inside = _inside(normal, uv)
    assert inside.sum() > 100
    # CONE reads its height Linear (Eevee filters it): a little more slack than the exact reads
    bound = 2e-3 if technique == "PPDM" else 5e-3
    err = np.abs(normal[..., :3][inside] - _expected(TRANSFORMS[name]))
    assert np.percentile(err, 99) < bound, (technique, name, engine, np.max(err, axis=0))
    n = _expected(TRANSFORMS[name])
    median = np.median(normal[..., :3][inside], axis=0)
    cos = float(np.dot(median / np.linalg.norm(median), n))
    assert math.degrees(math.acos(min(1.0, cos))) < 0.2
