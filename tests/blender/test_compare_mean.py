# SPDX-License-Identifier: GPL-3.0-or-later
"""``psnr_inside_mean``: a technique's distance from the Displace plane's converged render.

The comparison estimates it from the reference's two seeds at the comparison's own (low) samples
(core/metrics.mse_from_mean); here it is checked against the Displace plane rendered with 64 times
as many samples in a second comparison of the same scene, on a generated map no parameter was
tuned on.
"""

import os

import numpy as np
import pytest

from addon import compare
from addon.core import metrics
from addon.io import imageio

from relief_maps import terraces

SAMPLES, CONVERGED = 4, 256


def _options(height, out, samples, techniques):
    return compare.CompareOptions(height_path=height, out_dir=str(out), engines=("cycles",), angles=(45,),
                                  techniques=techniques, height_scale=0.08, midlevel=1.0, resolution=40,
                                  samples=samples)


def _render(out, tech):
    return compare.read_rgba(os.path.join(str(out), compare.render_name("cycles", 45, tech)))


def test_distance_from_the_converged_reference(tmp_path):
    height = str(tmp_path / "terraces.png")
    imageio.write_image(height, terraces(64, 11), bits=16)
    low = compare.run_comparison(_options(height, tmp_path / "low", SAMPLES, ("pom", "exact")))
    high = compare.run_comparison(_options(height, tmp_path / "high", CONVERGED, ("flat",)))
    truth = _render(tmp_path / "high", "displace")
    # What is left of the converged render's own noise (its floor is two such noises).
    left = 0.5 * 10.0 ** (-high.noise_floor["cycles", 45] / 10.0)
    ref = _render(tmp_path / "low", "displace")
    rows = {r["technique"]: r for r in low.document["results"]}
    for tech in ("pom", "exact", "cycles_displacement", "displace"):
        test = _render(tmp_path / "low", tech)
        inside = compare.scoring.inside_mask(test, ref) & compare.scoring.inside_mask(truth, ref)
        a, t = metrics.over_black(test), metrics.over_black(truth)
        mse = float(np.mean(((a - t) ** 2)[inside])) - left
        measured = 10.0 * np.log10(1.0 / mse)
        estimated = rows[tech]["psnr_inside_mean"]
        assert estimated == pytest.approx(measured, abs=0.6), tech
        if tech in ("exact", "cycles_displacement"):
            # At 4 samples the plain score is another number: the shared seed flatters it.
            assert float(rows[tech]["psnr_inside"]) > measured + 1.0, tech
    # The reference's own entry is its noise: the floor + 3.01 dB.
    assert rows["displace"]["psnr_inside_mean"] == pytest.approx(low.noise_floor["cycles", 45] + 3.0103, abs=1e-3)
    md = open(os.path.join(str(tmp_path / "low"), "metrics.md"), encoding="utf-8").read()
    assert "inside vs mean dB" in md and "Inside vs mean:" in md
