"""The grid a result is written on (`pipeline.ga.settings.output_axes`): twice as fine as the
optimiser's for a parallel beam on a wall sensor, the same surface between its nodes."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from pipeline.design import design_from_dict
from pipeline.ga import checkpoint
from pipeline.ga.fabrication import FabricationLimits
from pipeline.ga.radial import radial_basis
from pipeline.ga.run import _restore, optimize
from pipeline.ga.settings import grid_axes, grid_nodes, output_axes, output_refine, override_sections
from pipeline.surface_io import Heightfield, load_surface
from pipeline.trace.kernel import trace_heightfield, trace_population
from pipeline.trace.scene import Scene

CELL = {
    "name": "cell", "box": {"width": 100.0, "depth": 80.0, "height": 15.0},
    "sensor": {"face": "x0", "center": [40.0, 7.5], "size": [6.0, 6.0]},
    "source": {"kind": "parallel"},
}


def test_only_a_directed_beam_on_a_wall_sensor_on_its_default_grid_is_written_finer():
    parallel = design_from_dict(CELL, "cell")
    assert output_refine(parallel) == 2
    x, y = grid_axes(parallel)
    xo, yo = output_axes(parallel)
    assert (xo.size, yo.size) == (2 * 128 - 1, 2 * 103 - 1)
    assert np.array_equal(xo[::2], x) and np.array_equal(yo[::2], y)     # the optimiser's nodes among them
    others = [override_sections(parallel, [s]) for s in
              ("surface.nx=128", "surface.ny=103", "ga.optimizer='ga'", "ga.optimizer='cmaes'")]
    others += [parallel.replace(source=dataclasses.replace(parallel.source, kind=kind))
               for kind in ("isotropic", "lambertian")]
    for other in others:
        assert output_refine(other) == 1
        assert all(np.array_equal(a, b) for a, b in zip(output_axes(other), grid_axes(other)))
    window = dataclasses.replace(parallel.sensor, face="window", center=(50.0, 40.0))
    assert output_refine(parallel.replace(sensors=(window,))) == 1


def test_a_radial_profile_written_twice_as_fine_keeps_light_the_optimisers_facets_lose():
    # The tall zoo box of docs/optimizer.md (seed 2's parallel-wall-1, a 3.9 mm SiPM under an
    # 82 mm high ceiling): the same profile on the optimiser's 128 x 78 nodes and on the
    # 255 x 155 of its output.  The facets' slightly turned normals send grazing paths past
    # the SiPM; halved, they send fewer.
    design = design_from_dict({
        "name": "tall", "box": {"width": 97.5, "depth": 59.3, "height": 81.7},
        "sensor": {"face": "y1", "center": [67.66, 37.48], "size": [3.9, 3.9]},
        "source": {"kind": "parallel"}}, "tall")
    profile = np.array([39.2, -0.48, 27.44, -1.29])         # z0, c1, c2, c3 (mm)
    scene = Scene.from_design(design)
    eff = {}
    for x, y in (grid_axes(design), output_axes(design)):
        z = np.einsum("k,kij->ij", profile, radial_basis(design, design.sensor, x, y))
        z = FabricationLimits.from_design(design, x, y).project(z[None])[0]
        eff[x.size] = trace_heightfield(scene, Heightfield(x, y, z), 50_000, 3).efficiency
    assert grid_nodes(design) == (128, 78)
    assert eff[255] > eff[128] + 0.02, eff             # measured: 0.9625 against 0.9335


def test_the_written_result_is_the_optimisers_surface_sampled_finer_and_its_claim_is_that_surface(tmp_path):
    table = dict(CELL, ga={"evaluations": 300, "photons": 200, "batches": 5, "retrace_photons": 4000})
    design = design_from_dict(table, "cell")
    res = optimize(design, tmp_path / "out")
    hf = load_surface(tmp_path / "out" / "surface.npz", 100.0, 80.0, 15.0)
    xo, yo = output_axes(design)
    assert np.array_equal(hf.x, xo) and np.array_equal(hf.y, yo)
    # between the optimiser's nodes the same surface: at them, its heights (exactly, but where a
    # sensor's skirt blends in: the blend's width comes from the grid's finite-difference slopes,
    # and moves a node there by a few micrometres)
    arrays, meta = checkpoint.load_checkpoint(tmp_path / "out" / "checkpoint.npz")
    opt = _restore(design, arrays, meta)
    x, y = grid_axes(design)
    on_grid = opt.heights(opt.result()[0]).reshape(y.size, x.size)
    assert np.abs(hf.z[::2, ::2] - on_grid).max() < 0.005
    assert np.mean(np.abs(hf.z[::2, ::2] - on_grid) < 1e-12) > 0.95
    summary = json.loads((tmp_path / "out" / "surface.json").read_text())
    assert summary["made_by"]["grid"] == [128, 103] and summary["made_by"]["output_grid"] == [255, 205]
    # the claim is the written surface's, traced on the re-trace photons
    again = trace_population(Scene.from_design(design), hf.x, hf.y, hf.z[None], 4000, summary["seed"])
    assert summary["efficiency"] == res.efficiency == again.detected[0] / 4000
    # the initial best stays on the optimiser's grid (what the optimiser traced)
    assert load_surface(tmp_path / "out" / "initial.npz", 100.0, 80.0, 15.0).z.shape == (103, 128)


def _two_grid_cell():
    """CELL with 2,000 evaluations on a 16 x 16 grid, its output grid 31 x 31, and a stand-in
    tracer whose light depends on the grid: on the optimiser's, the best surface is a 9 mm plane;
    on the output grid, the plane at the sensor's top edge (10.5 mm)."""
    design = design_from_dict(CELL, "cell")
    design = design.replace(ga=dataclasses.replace(design.ga, evaluations=2000))
    x, y = np.linspace(0.0, 100.0, 16), np.linspace(0.0, 80.0, 16)
    xo, yo = np.linspace(0.0, 100.0, 31), np.linspace(0.0, 80.0, 31)
    asked = []

    def tell(o, req):
        asked.append((o.phase, req.grid, req.heights.shape[1:]))
        best = 10.5 if req.grid == "output" else 9.0
        score = 0.5 - np.mean((req.heights - best) ** 2, axis=(1, 2)) / 100.0
        o.tell(np.repeat(score[:, None], design.ga.batches, axis=1))
    return design, (x, y), (xo, yo), tell, asked


def test_the_final_race_ranks_the_candidates_on_the_output_grid_and_nothing_else_does():
    # what is written, shaped and verified is the surface on the output grid, where a directed
    # beam's resonance can sit elsewhere than on the optimiser's facets (zoo seed 18's
    # parallel-wall-1: a scan cell 0.9331 on the optimiser's grid, 0.9615 on the output grid,
    # beside a refined profile 0.9398 and 0.9494): the final race traces there, every phase
    # before it on the optimiser's grid
    from pipeline.ga.portfolio import Portfolio

    design, (x, y), (xo, yo), tell, asked = _two_grid_cell()
    results = {}
    for output in (None, (xo, yo)):
        opt = Portfolio(design, x, y, np.random.default_rng(4), output)
        asked.clear()
        while not opt.stop():
            tell(opt, opt.ask())
        genes, fitness = opt.result()
        results[output is None] = float(np.median(opt.heights(genes)))
        final = [a for a in asked if a[0] == "final"]
        before = [a for a in asked if a[0] != "final"]
        assert final and before
        assert all(g == "search" and shape == (16, 16) for _, g, shape in before)
        if output is None:
            assert all(g == "search" and shape == (16, 16) for _, g, shape in final)
        else:
            assert all(g == "output" and shape == (31, 31) for _, g, shape in final)
            assert fitness == pytest.approx(0.5, abs=1e-6)        # its estimate is the output grid's
    assert results[True] == pytest.approx(9.0, abs=0.3)             # the optimiser's grid's best
    assert results[False] == pytest.approx(10.5, abs=1e-6)          # the output grid's: the top-edge plane


def test_a_portfolio_restored_in_its_final_race_asks_on_the_output_grid_as_the_original():
    from ga_helpers import assert_restored_portfolio_asks_the_same

    design, (x, y), output, tell, _ = _two_grid_cell()
    assert_restored_portfolio_asks_the_same(design, x, y, lambda o: o.phase == "final", rng_seed=4,
                                            steps=1, tell=tell, output=output)


def test_an_evaluator_on_the_output_grid_traces_as_one_built_there_and_so_does_the_robust_one():
    from pipeline.ga.evaluate import make_evaluator
    from pipeline.ga.robust import make_robust_evaluator

    design = design_from_dict(CELL, "cell")
    (x, y), (xo, yo) = grid_axes(design), output_axes(design)
    z = FabricationLimits.from_design(design, xo, yo).project(np.full((2, yo.size, xo.size), 12.0))
    z[1] -= 0.01 * xo[None, :]
    scene = Scene.from_design(design)
    with make_evaluator(scene, x, y, 400, 5) as ev:
        twin = ev.on_grid(xo, yo)
        assert (ev.x.size, twin.x.size) == (128, 255)
        with make_evaluator(scene, xo, yo, 400, 5) as there:
            assert np.array_equal(twin.samples(z, 7), there.samples(z, 7))
    with make_robust_evaluator(design, x, y) as ev:
        twin = ev.on_grid(xo, yo)
        with make_robust_evaluator(design, xo, yo) as there:
            assert np.array_equal(twin.samples(z, 7, 2000), there.samples(z, 7, 2000))
