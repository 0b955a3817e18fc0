"""The funnel over a window sensor (`pipeline/ga/funnel.py`): isotropic light, two more genes."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.design import design_from_dict
from pipeline.ga.funnel import FunnelGenes, has_funnel
from pipeline.ga.portfolio import FUNNEL_LEVELS, FUNNEL_PHOTONS, Portfolio
from pipeline.ga.run import optimize
from pipeline.surface_io import load_surface
from pipeline.trace.kernel import trace_population
from pipeline.trace.scene import Scene

#: A faint isotropic cell like zoo seed 8's isotropic-window-3: a 4.7 mm SiPM on the
#: window, 6 mm from a wall of a 90 x 88 x 20 mm box, the zoo's kind of reflectivities.
FAINT = {
    "name": "faint", "box": {"width": 90.0, "depth": 88.0, "height": 20.0},
    "sensor": {"face": "window", "center": [6.0, 45.0], "size": [4.7, 4.7]},
    "source": {"kind": "isotropic"},
    "optics": {"max_reflections": 50,
               "reflectivity": {"reflector": 0.999, "walls": 0.96, "window": 0.91}},
}


def _grid(design, n=64):
    return np.linspace(0, design.box.width, n), np.linspace(0, design.box.depth, n)


def _scan(opt):
    """Walk `opt` through its screen and plane scan (every surface scored alike) to its funnel scan."""
    for phase in ("screen", "planes", "planes"):
        assert opt.phase == phase
        req = opt.ask()
        opt.tell(np.full((len(req.heights), opt.batches), 0.02))
    return opt


def test_a_funnel_of_no_depth_is_no_dip_and_every_surface_is_embedded_exactly():
    design = design_from_dict(FAINT)
    x, y = _grid(design)
    funnel = FunnelGenes(design, x, y)
    assert np.all(funnel.dip(np.array([[0.0, 0.5], [-3.0, 1.0]])) == 0.0)
    opt = Portfolio(design, x, y, np.random.default_rng(1))
    genes = np.random.default_rng(2).normal(0.0, 1.0, (3, opt.fine.size))
    genes[:, 0] = 10.0
    plain = opt.limits.project(opt.fine.decode(genes))
    with_funnel = np.column_stack([genes, np.zeros((3, 2))])
    np.testing.assert_array_equal(opt.heights(with_funnel), plain)


def test_the_funnel_comes_down_to_the_sensor_and_every_scan_cell_is_buildable():
    design = design_from_dict(FAINT)
    x, y = _grid(design)
    opt = _scan(Portfolio(design, x, y, np.random.default_rng(1)))
    assert opt.phase == "funnel_scan"
    req = opt.ask()
    assert len(req.heights) == FUNNEL_LEVELS + 2            # the cells, the best plane, the best so far
    assert req.photons == FUNNEL_PHOTONS * opt.max_photons
    cells = req.heights[:FUNNEL_LEVELS]
    assert opt.limits.violation(cells).max() == 0.0         # all of them traced, none refused
    i, j = np.argmin(np.abs(y - 45.0)), np.argmin(np.abs(x - 6.0))
    caps = cells[:, -1, -1]                                 # the far corner: the flat cap
    assert np.all(cells[:, i, j] < caps)                    # the spout over the sensor
    assert np.median(caps - cells[:, i, j]) > 1.0           # (a shallow steep one is mostly rim)
    assert np.all(cells.max(axis=(1, 2)) == pytest.approx(caps))


def test_a_funnel_over_a_window_sensor_catches_more_isotropic_light_than_any_plane():
    # the physics the funnel genes exist for: under a flat ceiling shallow photons spread
    # sideways; a ceiling sloping down to the sensor turns them onto it (funnel.py)
    design = design_from_dict(FAINT)
    x, y = _grid(design)
    opt = Portfolio(design, x, y, np.random.default_rng(1))
    cells = opt._funnel_scan_genes()[:FUNNEL_LEVELS]
    planes = np.zeros((16, cells.shape[1]))
    planes[:, 0] = np.linspace(opt.limits.floor, design.box.height, 16)
    z = opt.heights(np.concatenate([cells, planes]), fine=False)
    e = trace_population(Scene.from_design(design), x, y, z, 20000, 3, batches=10).efficiency
    # measured: 0.041-0.044 against 0.020-0.023 on three photon seeds
    assert e[:FUNNEL_LEVELS].max() > 1.5 * e[FUNNEL_LEVELS:].max()


def test_the_funnel_scan_hands_its_best_cell_to_the_search():
    design = design_from_dict(FAINT)
    x, y = _grid(design)
    opt = _scan(Portfolio(design, x, y, np.random.default_rng(1)))
    req = opt.ask()
    fitness = np.full(len(req.heights), 0.02)
    fitness[7] = 0.04
    opt.tell(np.repeat(fitness[:, None], opt.batches, axis=1))
    assert opt.phase == "search" and opt.log[-1]["phase"] == "funnel scan"
    cell = opt._funnel_scan_genes()[7]
    np.testing.assert_array_equal(opt.best_genes, opt._to_fine(cell))
    assert opt.best_genes[opt.fine.size] > 0                 # the funnel's depth
    req = opt.ask()                                         # a wide run from it, funnel genes and all
    assert opt.es.n == opt.coarse.size + 2


@pytest.mark.parametrize("change", [{"source": {"kind": "parallel"}},
                                    {"sensor": {"face": "x0", "center": [40.0, 7.5], "size": [6.0, 6.0]}}])
def test_only_diffuse_light_on_a_window_sensor_gets_the_funnel(change):
    design = design_from_dict(FAINT | change)
    assert not has_funnel(design)
    opt = Portfolio(design, *_grid(design), np.random.default_rng(1))
    assert opt.funnel is None and opt.best_genes.size == opt.fine.size
    for kind in ("isotropic", "lambertian"):
        assert has_funnel(design_from_dict(FAINT | {"source": {"kind": kind}}))


@pytest.mark.slow
def test_the_default_with_the_funnel_catches_more_than_without_it(tmp_path, monkeypatch):
    import pipeline.ga.portfolio as portfolio

    design = design_from_dict(FAINT | {
        "surface": {"nx": 32, "ny": 32},
        "ga": {"evaluations": 500, "photons": 1000, "batches": 5, "retrace_photons": 20000}})
    optimize(design, tmp_path / "funnel")
    monkeypatch.setattr(portfolio, "FUNNEL_LEVELS", 0)
    optimize(design, tmp_path / "none")
    box = design.box
    a, b = (load_surface(tmp_path / k / "surface.npz", box.width, box.depth, box.height)
            for k in ("funnel", "none"))
    e = trace_population(Scene.from_design(design), a.x, a.y, np.stack([a.z, b.z]), 40000, 99).efficiency
    # measured: 0.0324 against 0.0221 on these common photons
    assert e[0] > 1.2 * e[1]


@pytest.mark.parametrize("phase", ["funnel_scan", "search"])
def test_a_portfolio_restored_in_or_after_its_funnel_scan_asks_exactly_what_the_original_asks(phase):
    from ga_helpers import assert_restored_portfolio_asks_the_same

    design = design_from_dict(FAINT)
    assert_restored_portfolio_asks_the_same(design, *_grid(design, 16), lambda o: o.phase == phase)
