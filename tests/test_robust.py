"""The robust objective (issue 12): an evaluator wrapper, one random part per batch, common photons."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from ga_helpers import tiny_design
from pipeline.design import load_design
from pipeline.errors import InputError
from pipeline.ga.evaluate import LocalEvaluator
from pipeline.ga.robust import RobustEvaluator, as_built_scene, make_robust_evaluator
from pipeline.ga.run import optimize
from pipeline.ga.settings import grid_axes
from pipeline.surface_io import load_surface
from pipeline.tolerance.settings import ToleranceSettings
from pipeline.trace.kernel import trace_population
from pipeline.trace.scene import Scene

ROOT = Path(__file__).resolve().parents[1]
RESONANCE = Path(__file__).parent / "data" / "arapuca-parallel-resonance.npz"


def _robust(design, tolerance: ToleranceSettings, photons=2000, batches=10):
    design = design.replace(tolerance=tolerance, ga=dataclasses.replace(design.ga, photons=photons,
                                                                        batches=batches))
    x, y = grid_axes(design)
    return design, make_robust_evaluator(design, x, y)


def test_without_tolerances_each_batch_is_the_surface_on_its_own_photons():
    design = load_design(ROOT / "designs" / "arapuca-parallel.toml")
    none = ToleranceSettings(offset=0.0, tilt=0.0, warp=0.0, diffuse=0.0, reflectivity=1.0)
    design, ev = _robust(design, none, photons=1000, batches=5)
    z = np.full((2, ev.y.size, ev.x.size), 10.5)
    z[1] += np.linspace(0, 2, ev.x.size)[None, :]
    got = ev.samples(z, 77)
    from pipeline.ga.robust import KEY_PHOTONS, _seed

    for m in range(5):
        direct = trace_population(Scene.from_design(design), ev.x, ev.y, z, 200, _seed(77, KEY_PHOTONS, m))
        assert np.array_equal(got[:, m] * 200, direct.detected)


def test_common_parts_and_photons_and_the_same_seed_gives_the_same_fitness():
    design = load_design(ROOT / "designs" / "arapuca-parallel.toml")
    design, ev = _robust(design, ToleranceSettings(), photons=500, batches=5)
    box = design.box
    hf = load_surface(RESONANCE, box.width, box.depth, box.height)
    ev64 = RobustEvaluator(design, LocalEvaluator(as_built_scene(design, Scene.from_design(design)),
                                                  hf.x, hf.y, 100, 1), 5)
    zs = np.stack([hf.z, hf.z, hf.z + 0.2])
    a = ev64.samples(zs, 5, 500)
    assert np.array_equal(a[0], a[1])                      # one part per batch for everyone
    assert np.array_equal(a, ev64.samples(zs, 5, 500))     # a pure function of the seed
    assert not np.array_equal(a, ev64.samples(zs, 6, 500))
    parts = ev64.parts(5)
    assert len(parts) == 5 and len({p.offset for p in parts}) == 5
    assert all(p.layer == 0.0 for p in parts)              # layers only with robust_layers


def test_the_resonance_is_not_robust_and_a_plane_is():
    """The arapuca-parallel optimum (0.91 as designed) keeps little of it over parts mounted within
    +-0.3 mm and +-0.2 degrees and warped by up to 0.3 mm; a plane of the isotropic cell keeps it all."""
    finish_off = ToleranceSettings(diffuse=0.0, reflectivity=1.0)
    design = load_design(ROOT / "designs" / "arapuca-parallel.toml")
    box = design.box
    hf = load_surface(RESONANCE, box.width, box.depth, box.height)
    design, _ = _robust(design, finish_off)
    robust = RobustEvaluator(design, LocalEvaluator(Scene.from_design(design), hf.x, hf.y, 400, 1), 10)
    r = robust.samples(hf.z[None], 11, 4000)[0]
    nominal = trace_population(Scene.from_design(design), hf.x, hf.y, hf.z[None], 4000, 11).efficiency[0]
    assert nominal > 0.85 and r.mean() < nominal - 0.15     # measured: 0.91 -> 0.57 (parts 0.25 .. 0.82)
    iso = load_design(ROOT / "designs" / "arapuca-isotropic.toml").replace(tolerance=finish_off)
    plane = np.full((1, 16, 16), 12.0)
    x, y = np.linspace(0, box.width, 16), np.linspace(0, box.depth, 16)
    robust = RobustEvaluator(iso, LocalEvaluator(Scene.from_design(iso), x, y, 2000, 1), 10)
    r = robust.samples(plane, 11, 20_000)[0]
    flat = trace_population(Scene.from_design(iso), x, y, plane, 20_000, 12).efficiency[0]
    assert abs(r.mean() - flat) < 4 * r.std(ddof=1) / np.sqrt(r.size) + 0.01


def test_a_robust_run_ends_to_end_and_resumes_only_its_own_model(tmp_path):
    path = tiny_design(tmp_path, face="x0", evaluations=300)
    path.write_text(path.read_text().replace('optimizer = "portfolio"',
                                             'optimizer = "portfolio"\nobjective = "robust"'))
    design = load_design(path)
    assert design.ga.objective == "robust"
    res = optimize(design, tmp_path / "out")
    meta = json.loads((tmp_path / "out" / "surface.json").read_text())
    assert meta["made_by"]["ga"]["objective"] == "robust" and 0 <= res.efficiency <= 1
    other = design.replace(tolerance=ToleranceSettings(offset=0.5))
    with pytest.raises(InputError, match="other design"):
        optimize(other, tmp_path / "out", resume=True)
    nominal = design.replace(ga=dataclasses.replace(design.ga, objective="nominal"))
    with pytest.raises(InputError, match="other design"):
        optimize(nominal, tmp_path / "out", resume=True)


def test_the_portfolio_guide_requests_reach_the_tracer_with_the_moved_guide():
    """`[ga] guide`: `samples(..., guides)` hands each group its scene; the robust wrapper keeps the
    finish as built, passes that scene on, and keeps the perturbed parts above the moved guide."""
    from pipeline.ga.evaluate import Evaluator

    class Recorder(Evaluator):
        calls = []

        def detected(self, zs, seed, photons, scene=None, first=0):
            self.calls.append((zs.copy(), scene))
            return np.zeros((zs.shape[0], self.batches), dtype=np.int64)

    design = load_design(ROOT / "designs" / "xarapuca-cell.toml")
    design, _ = _robust(design, ToleranceSettings(offset=0.3), photons=200, batches=2)
    x = np.linspace(0, design.box.width, 8)
    y = np.linspace(0, design.box.depth, 8)
    inner = Recorder(as_built_scene(design, Scene.from_design(design)), x, y, 100, 1)
    ev = RobustEvaluator(design, inner, 2)
    g = design.guide
    low, high = g.bottom, g.bottom + 1.0
    zs = np.full((3, 8, 8), g.bottom + g.thickness + 0.01)      # a hair above the design's guide
    zs[2] += 1.0                                                # ... and above the moved one
    ev.samples(zs, 9, 200, guides=np.array([low, low, high]))
    for heights, scene in inner.calls:
        assert scene.r_reflector <= 0.98 and scene.diffuse_reflector >= 0.05   # the finish as built
        assert heights.min() > scene.guide.top                  # never inside its own guide
    moved = [s.guide.bottom for _, s in inner.calls]
    assert sorted(set(moved)) == [low, high] and len(inner.calls) == 4   # 2 guides x 2 parts
