"""`[ga] planes`: flat planes at every allowed height in the initial population."""

from __future__ import annotations

import numpy as np

from pipeline.design import design_from_dict
from pipeline.ga.run import Problem

CELL = {
    "name": "planes", "box": {"width": 100.0, "depth": 80.0, "height": 15.0},
    "sensor": {"face": "x0", "center": [40.0, 7.5], "size": [6.0, 6.0]},
    "source": {"kind": "isotropic"},
    "surface": {"nx": 16, "ny": 16, "basis": "legendre", "modes": 3},
}


def _problem(planes: float) -> Problem:
    return Problem.from_design(design_from_dict({**CELL, "ga": {"planes": planes}}))


def test_planes_replace_the_flattest_sections_and_span_the_allowed_heights():
    problem = _problem(0.25)
    z = problem.heights(problem.initial_genes(20))
    # flat away from the wall sensor (next to it the clearance skirt blends in)
    away = z[:, :, 2:]
    flat = [k for k in range(20) if np.ptp(away[k]) < 1e-6]
    assert len(flat) >= 5
    heights = sorted(float(away[k].mean()) for k in flat)
    # lowest: just over the sensor's top edge (7.5 + 3 = 10.5 mm); highest: the box top
    assert heights[0] == np.float64(10.5) or abs(heights[0] - 10.5) < 1e-6
    assert abs(heights[-1] - 15.0) < 1e-6
    # and the first individuals are still the paper's spherical sections
    assert np.ptp(z[0]) > 1.0


def test_no_planes_by_default():
    problem = _problem(0.0)
    z = problem.heights(problem.initial_genes(20))
    assert sum(np.ptp(z[k][:, 2:]) < 1e-6 for k in range(20)) <= 2  # only clipped flat tops
