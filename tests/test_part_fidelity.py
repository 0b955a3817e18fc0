"""The part-fidelity benchmark's two measurements (benchmarks/part_fidelity.py).

It splits "the part catches more than its surface" into the part's shape
(`optical_face`, the part sampled by vertical rays) and the engines, and
gives each difference its paired standard error (`_paired`).  Both must be
right for that split to mean anything.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import trimesh

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fidelity():
    spec = importlib.util.spec_from_file_location("part_fidelity", ROOT / "benchmarks" / "part_fidelity.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_optical_face_is_the_lowest_face_over_every_node_up_to_the_walls(fidelity, tmp_path):
    # a slab from z = 4 to 9 over the window, a step down to z = 2 where x > 32
    W, D = 50.0, 40.0
    slab = trimesh.creation.box(bounds=[[0.0, 0.0, 4.0], [W, D, 9.0]])
    step = trimesh.creation.box(bounds=[[32.0, 0.0, 2.0], [W, D, 4.0]])
    stl = tmp_path / "part.stl"
    trimesh.util.concatenate([slab, step]).export(stl)
    face = fidelity.optical_face(stl, W, D, 11)
    assert face.x[[0, -1]].tolist() == [0.0, W] and face.y[[0, -1]].tolist() == [0.0, D]
    expected = np.where(face.x[None, :] > 32.0, 2.0, 4.0) * np.ones((11, 1))
    np.testing.assert_allclose(face.z, expected, atol=1e-5)


def test_a_part_that_misses_part_of_the_window_is_refused(fidelity, tmp_path):
    stl = tmp_path / "half.stl"
    trimesh.creation.box(bounds=[[0.0, 0.0, 4.0], [20.0, 40.0, 9.0]]).export(stl)
    with pytest.raises(ValueError, match="miss the part"):
        fidelity.optical_face(stl, 50.0, 40.0, 11)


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
    from pipeline.surface_io import Heightfield

    # one cell, 0 at three corners and 1 at (x1, y0): the diagonal (x0, y0) -> (x1, y1) splits
    # it into the triangle below (v <= u), which holds the raised corner, and the flat one above
    hf = Heightfield(np.array([0.0, 2.0]), np.array([0.0, 4.0]), np.array([[0.0, 1.0], [0.0, 0.0]]))
    z = fidelity.triangles_at(hf, np.array([0.0, 1.0, 1.5, 2.0]), np.array([0.0, 1.0, 3.0]))
    # (1.5, 1.0): u = 0.75, v = 0.25, below: 0.75 - 0.25;  (1.0, 3.0): u = 0.5, v = 0.75, above: 0
    np.testing.assert_allclose(z[1], [0.0, 0.25, 0.5, 0.75])
    np.testing.assert_allclose(z[2], [0.0, 0.0, 0.0, 0.25])
    np.testing.assert_allclose(z[0], [0.0, 0.5, 0.75, 1.0])
