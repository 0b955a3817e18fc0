"""A part's optical face read back from its mesh, and the part-fidelity benchmark's measurements.

`pipeline.verify.face` samples a part's face by vertical rays and measures
it against the fabrication limits (the zoo compares parts within them);
benchmarks/part_fidelity.py splits "the part catches more than its surface"
into the part's shape and the engines, with paired standard errors
(`_paired`), against the kernel's triangles (`triangles_at`).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipeline.design import design_from_dict
from pipeline.surface_io import Heightfield
from pipeline.verify.face import face_limits, optical_face

from helpers import benchmark_module


@pytest.fixture(scope="module")
def fidelity():
    return benchmark_module("part_fidelity")


def test_the_optical_face_is_the_lowest_face_over_every_node_up_to_the_walls(tmp_path):
    # a slab from z = 4 to 9 over the window, a step down to z = 2 where x > 32
    W, D = 50.0, 40.0
    slab = trimesh.creation.box(bounds=[[0.0, 0.0, 4.0], [W, D, 9.0]])
    step = trimesh.creation.box(bounds=[[32.0, 0.0, 2.0], [W, D, 4.0]])
    stl = tmp_path / "part.stl"
    trimesh.util.concatenate([slab, step]).export(stl)
    face = optical_face(trimesh.load(stl), W, D, 11)
    assert face.x[[0, -1]].tolist() == [0.0, W] and face.y[[0, -1]].tolist() == [0.0, D]
    expected = np.where(face.x[None, :] > 32.0, 2.0, 4.0) * np.ones((11, 1))
    np.testing.assert_allclose(face.z, expected, atol=1e-5)


def test_a_part_that_misses_part_of_the_window_is_refused(tmp_path):
    stl = tmp_path / "half.stl"
    trimesh.creation.box(bounds=[[0.0, 0.0, 4.0], [20.0, 40.0, 9.0]]).export(stl)
    with pytest.raises(ValueError, match="miss the part"):
        optical_face(trimesh.load(stl), 50.0, 40.0, 11)


def test_the_paired_error_is_the_spread_of_the_photons_differences(fidelity):
    rng = np.random.default_rng(3)
    a = rng.random(100_000) < 0.1
    same = fidelity._paired(a, a.copy())
    assert same == {"rel": 0.0, "rel_se": 0.0}            # the same photons, the same fates: no noise
    b = a.copy()
    flip = rng.choice(a.size, 1000, replace=False)
    b[flip] = ~b[flip]                                     # 1 % of the photons end differently
    d = fidelity._paired(a, b)
    assert d["rel"] == pytest.approx((b.mean() - a.mean()) / a.mean())
    # sqrt(1000) / 100,000 photons over a = 0.1, far below the unpaired error sqrt(2 * 0.09 / 1e5) / 0.1
    assert d["rel_se"] == pytest.approx(np.sqrt(1000) / a.size / a.mean(), rel=0.01)


def test_the_kernels_triangles_are_cut_along_the_cells_rising_diagonal(fidelity):
    # one cell, 0 at three corners and 1 at (x1, y0): the diagonal (x0, y0) -> (x1, y1) splits
    # it into the triangle below (v <= u), which holds the raised corner, and the flat one above
    hf = Heightfield(np.array([0.0, 2.0]), np.array([0.0, 4.0]), np.array([[0.0, 1.0], [0.0, 0.0]]))
    z = fidelity.triangles_at(hf, np.array([0.0, 1.0, 1.5, 2.0]), np.array([0.0, 1.0, 3.0]))
    # (1.5, 1.0): u = 0.75, v = 0.25, below: 0.75 - 0.25;  (1.0, 3.0): u = 0.5, v = 0.75, above: 0
    np.testing.assert_allclose(z[1], [0.0, 0.25, 0.5, 0.75])
    np.testing.assert_allclose(z[2], [0.0, 0.0, 0.0, 0.25])
    np.testing.assert_allclose(z[0], [0.0, 0.5, 0.75, 1.0])


def _design(min_radius=2.0):
    return design_from_dict({"name": "face", "box": {"width": 60.0, "depth": 60.0, "height": 20.0},
                             "sensor": {"face": "window", "center": [30.0, 30.0], "size": [6.0, 6.0]},
                             "source": {"kind": "isotropic"}, "optics": {},
                             "geometry": {"max_slope": 50.0, "min_radius": min_radius}}, "face")


def _face(z_of):
    x = y = np.linspace(0.0, 60.0, 61)
    X, Y = np.meshgrid(x, y)
    return Heightfield(x, y, z_of(X, Y))


def test_face_limits_measure_the_slope_and_the_radius_of_a_known_face():
    # a cap of a sphere of radius 40 mm meeting the floor at r = 30 mm, where it is steepest:
    # atan(30 / sqrt(40^2 - 30^2)) = 48.6 degrees; its sections along x are circles of radius
    # sqrt(40^2 - dy^2), down to 26.5 mm at the rim
    cap = _face(lambda X, Y: (np.sqrt(np.maximum(40.0**2 - (X - 30) ** 2 - (Y - 30) ** 2, 0.0))
                              - np.sqrt(40.0**2 - 30.0**2) + 0.4).clip(0.4, 20.0))
    got = face_limits(_design(), cap)
    assert got["violation"] == 0.0
    assert 44.0 < got["max_slope_deg"] < 48.6
    assert 26.0 < got["min_radius_mm"] < 40.0
    # a steep ridge breaks the slope limit (70 degrees), a 1 mm-radius groove the radius
    ridge = _face(lambda X, Y: np.clip(10.0 + np.tan(np.radians(70.0)) * (X - 30.0), 0.4, 20.0))
    assert face_limits(_design(), ridge)["max_slope_deg"] == pytest.approx(70.0, abs=0.1)
    assert face_limits(_design(), ridge)["violation"] > 0
    groove = _face(lambda X, Y: 10.0 + 0.5 * np.cos(2 * np.pi * X / 6.0))    # radius 1.8 mm at its bottom
    assert face_limits(_design(), groove)["min_radius_mm"] == pytest.approx(1 / (0.5 * (2 * np.pi / 6) ** 2), rel=0.2)
    assert face_limits(_design(), groove)["violation"] > 0
    assert face_limits(_design(min_radius=1.0), groove)["violation"] == 0.0


def test_a_node_a_few_micrometres_off_a_clip_plane_is_on_it():
    # a float32 mesh gives the floor back up to a few um high, node by node: the crease where a
    # 45-degree flank meets it must not count as a curve of radius (1 + 0.5^2)^1.5 = 1.4 mm
    # (nodes 1 mm apart)
    face = _face(lambda X, Y: np.clip(0.4 + 1.0 * np.maximum(X - 30.0, 0.0), 0.4, 20.0))
    floor = face.z <= 0.4
    face.z[floor] += np.random.default_rng(5).uniform(0.0, 4e-6, int(floor.sum()))
    assert face_limits(_design(), face)["violation"] == 0.0
