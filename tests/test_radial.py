"""Radial profiles about a wall sensor's foot (`pipeline.ga.radial`) and the portfolio's radial runs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pipeline.design import design_from_dict, load_design
from pipeline.ga.fabrication import FabricationLimits
from pipeline.ga.portfolio import RADIAL_SHARE, Portfolio
from pipeline.ga.radial import SCAN_CUBIC, SCAN_QUADRATIC, foot_point, radial_basis, radial_scan
from pipeline.ga.run import optimize
from pipeline.ga.settings import grid_nodes
from pipeline.surface_io import Heightfield
from pipeline.trace.kernel import trace_heightfield, trace_paths
from pipeline.trace.scene import Scene

from ga_helpers import assert_restored_portfolio_asks_the_same, standin_tell, tiny_design

CELL = {
    "name": "cell", "box": {"width": 100.0, "depth": 80.0, "height": 15.0},
    "sensor": {"face": "x0", "center": [40.0, 7.5], "size": [6.0, 6.0]},
    "source": {"kind": "parallel"},
}


def _grid(design, nx=64, ny=64):
    return np.linspace(0, design.box.width, nx), np.linspace(0, design.box.depth, ny)


def _off_plane(path: np.ndarray, foot) -> float:
    """Largest distance (mm) of a path's points from the vertical plane through its start and `foot`."""
    start = path[0, :2]
    u = start - np.asarray(foot)
    n = np.array([-u[1], u[0]]) / np.linalg.norm(u)
    return float(np.max(np.abs((path[:, :2] - start) @ n)))


def test_the_default_grid_keeps_light_a_radial_profile_loses_to_the_facets_of_64_x_64_nodes():
    # The kernel traces two flat triangles per cell, and a resonance is about +-1 mm wide: on a
    # 97 x 59 mm window 64 x 64 nodes make facets 1.5 mm long whose turned normals send grazing
    # paths past a 3.9 mm SiPM.  The same profile (a zoo design's, seed 2 parallel-wall-1) on
    # the default grid of a parallel beam on a wall sensor (128 along the longer side) keeps it.
    design = design_from_dict({
        "name": "tall", "box": {"width": 97.5, "depth": 59.3, "height": 81.7},
        "sensor": {"face": "y1", "center": [67.66, 37.48], "size": [3.9, 3.9]},
        "source": {"kind": "parallel"}})
    profile = np.array([39.2, -0.48, 27.44, -1.29])         # z0, c1, c2, c3 (mm)
    scene = Scene.from_design(design)
    eff = {}
    for nx, ny in ((64, 64), grid_nodes(design)):
        x, y = _grid(design, nx, ny)
        z = np.einsum("k,kij->ij", profile, radial_basis(design, design.sensor, x, y))
        z = FabricationLimits.from_design(design, x, y).project(z[None])[0]
        eff[nx, ny] = trace_heightfield(scene, Heightfield(x, y, z), 50_000, 3).efficiency
    assert grid_nodes(design) == (128, 78)
    assert eff[128, 78] > eff[64, 64] + 0.01, eff             # measured: 0.934 against 0.918


def test_a_radial_ceiling_keeps_every_photon_of_a_vertical_beam_in_its_plane_through_the_foot():
    # the physics the family rests on: a ceiling symmetric about the vertical axis through
    # the sensor's foot (0, 40) and the mirror window keep each photon's angular momentum
    # about that axis (zero), so its path stays in the vertical plane through its start and
    # the foot until a wall breaks the symmetry; a paraboloid with two different curvatures
    # does not
    design = design_from_dict(CELL, "cell")
    x, y = _grid(design, 201, 161)
    foot = foot_point(design.box, design.sensors[0])
    assert foot == (0.0, 40.0)
    basis = radial_basis(design, design.sensors[0], x, y)
    scene = Scene.from_design(design)

    def worst(z):
        paths = trace_paths(scene, Heightfield(x, y, z), 60, seed=5)
        offs = []
        for path, _ in paths:
            # the points before the first wall hit
            on_wall = np.any((path[:, :2] < 1e-6) | (path[:, :2] > np.array([100.0, 80.0]) - 1e-6), axis=1)
            stop = int(np.argmax(on_wall)) if on_wall.any() else len(path)
            if stop >= 3:
                offs.append(_off_plane(path[:stop], foot))
        assert len(offs) >= 30
        return max(offs)

    radial = np.tensordot(np.array([13.0, 0.0, 8.0, -2.0]), basis, axes=1)
    assert worst(radial) < 0.5           # facets of 0.5 mm, over a dozen bounces (0.17 measured)
    X, Y = np.meshgrid(x, y)
    lopsided = 13.0 - X ** 2 / 1600.0 - (Y - 40.0) ** 2 / 400.0
    assert worst(lopsided) > 10.0        # 47 mm measured


def test_a_scan_cell_puts_the_vertex_at_the_sensors_top_edge_and_lifts_exactly():
    design = design_from_dict(CELL, "cell")
    x, y = _grid(design, 65, 65)         # a node at y = 40, below the sensor
    sensor = design.sensors[0]
    genes = radial_scan(design, sensor, floor=0.3, levels=11)[6 * 11 + 5]    # falling 70 % of the way
    assert genes == pytest.approx([10.5, 0.0, 0.7 * 10.2, 0.0])
    basis = radial_basis(design, sensor, x, y)
    z = np.tensordot(genes, basis, axes=1)
    j = np.argmin(np.abs(y - 40.0))
    assert z[j, 0] == pytest.approx(10.5)                  # the vertex, on the wall at the foot
    assert z.min() == pytest.approx(10.5 - 0.7 * 10.2)     # the farthest corner
    # a smooth profile (no cone term) is held by the fine chromosome almost exactly
    opt = Portfolio(design, x, y, np.random.default_rng(1))
    lifted = opt.fine.decode(genes @ opt.radial_lifts[0])      # what a radial run traces
    assert np.sqrt(np.mean((lifted - z) ** 2)) < 0.01


@pytest.mark.parametrize("source, face, runs", [("parallel", "x0", 1), ("isotropic", "x0", 0),
                                                ("parallel", "window", 0)])
def test_only_a_directed_beam_on_a_wall_sensor_gets_radial_runs(source, face, runs):
    table = CELL | {"source": {"kind": source}}
    if face == "window":
        table = table | {"sensor": {"face": "window", "center": [50.0, 40.0], "size": [6.0, 6.0]}}
    design = design_from_dict(table, "cell")
    opt = Portfolio(design, *_grid(design), np.random.default_rng(1))
    assert len(opt.radial_sensors) == runs


def test_the_radial_fit_finds_the_screened_symmetric_paraboloid_over_the_sensor():
    design = design_from_dict(CELL, "cell")
    x, y = _grid(design)
    opt = Portfolio(design, x, y, np.random.default_rng(1))
    X, Y = np.meshgrid(x, y)
    reach = np.hypot(100.0, 40.0)
    f = 300.0
    symmetric = 13.0 - (X ** 2 + (Y - 40.0) ** 2) / (4 * f)
    lopsided = 13.0 - X ** 2 / 1600.0 - (Y - 40.0) ** 2 / 100.0
    opt.screen_genes = opt.coarse.encode(np.stack([lopsided, symmetric, np.full_like(X, 9.0)]))
    opt.screen_fitness = np.array([0.9, 0.5, 0.1])       # the lopsided one is no profile
    genes, fitness = opt._radial_fit(0)
    assert genes == pytest.approx([13.0, 0.0, reach ** 2 / (4 * f), 0.0], abs=1e-6) and fitness == 0.5
    opt.screen_fitness = np.array([0.9, 0.0, 0.0])       # no profile was traced: none
    assert opt._radial_fit(0) is None


def test_with_many_wall_sensors_the_radial_runs_take_those_whose_screened_profiles_did_best():
    # four wall sensors: the radial share split eight ways left each run 72-80 evaluations;
    # the runs go to the two sensors whose best screened radial profile traced most
    from pipeline.ga.portfolio import RADIAL_SENSORS

    sensors = [{"face": f, "center": [c, 7.5], "size": [6.0, 6.0]}
               for f, c in (("x0", 20.0), ("x0", 60.0), ("x1", 40.0), ("y0", 50.0))]
    table = CELL | {"sensor": sensors}
    design = design_from_dict(table, "cell")
    x, y = _grid(design)
    opt = Portfolio(design, x, y, np.random.default_rng(1))
    assert len(opt.radial_sensors) == 4 and RADIAL_SENSORS == 2
    X, Y = np.meshgrid(x, y)
    about = [13.0 - ((X - fx) ** 2 + (Y - fy) ** 2) / 1200.0
             for fx, fy in ((0.0, 20.0), (0.0, 60.0), (100.0, 40.0), (50.0, 0.0))]
    opt.screen_genes = opt.coarse.encode(np.stack(about))
    opt.screen_fitness = np.array([0.3, 0.1, 0.6, 0.2])
    assert opt._radial_sensors_first() == [2, 0]


def test_the_radial_scan_holds_the_top_edge_vertex_over_a_grid_of_the_two_shape_terms():
    design = design_from_dict(CELL, "cell")
    genes = radial_scan(design, design.sensors[0], floor=0.3, levels=5)
    drop = 10.5 - 0.3
    assert genes.shape == (25, 4)
    assert np.all(genes[:, 0] == 10.5) and np.all(genes[:, 1] == 0.0)     # no cone: a smooth crown
    assert np.unique(genes[:, 2]) == pytest.approx(np.linspace(*SCAN_QUADRATIC, 5) * drop)
    assert np.unique(genes[:, 3]) == pytest.approx(np.linspace(*SCAN_CUBIC, 5) * drop)
    assert genes[6, 2:] == pytest.approx([0.0, -0.5 * drop])              # quadratic major
    # the straight fall to the floor at the farthest corner is a cell
    assert any(r[2] == pytest.approx(drop) and r[3] == pytest.approx(0.0) for r in genes)


def test_the_radial_runs_start_from_the_best_scan_cells_on_distinct_ridges():
    design = design_from_dict(CELL, "cell")
    design = design.replace(ga=dataclasses.replace(design.ga, evaluations=4000))
    x, y = _grid(design, 16, 16)
    opt = Portfolio(design, x, y, np.random.default_rng(1))
    opt.screen_genes, opt.screen_fitness = np.zeros((200, opt.coarse.size)), np.zeros(200)
    opt.radial_order = [0]
    n = opt._radial_scan_levels()
    assert n == 23                     # 25 x 25 would take more than half of the radial share
    fitness = np.zeros(n * n)
    for rank, (a, b) in enumerate([(10, 10), (10, 11), (20, 5), (12, 12), (3, 3), (0, 20)]):
        fitness[a * n + b] = 0.9 - 0.1 * rank          # (10, 11) and (12, 12): the first ridge again
    opt._tell_radial_scan(np.zeros((n * n, opt.fine.size)), fitness, None)
    cells = radial_scan(design, design.sensors[0], float(opt.limits.floor), n)
    assert [k for k, *_ in opt.radial_starts] == [0, 0, 0]         # no screened profile: no fit run
    assert [g for _, g, *_ in opt.radial_starts] == [cells[10 * n + 10].tolist(), cells[20 * n + 5].tolist(),
                                                     cells[3 * n + 3].tolist()]
    assert [o for _, _, o, _ in opt.radial_starts] == ["scan cell 1", "scan cell 2", "scan cell 3"]
    # a screened symmetric paraboloid over the foot (its vertex free) goes first, its own step
    from pipeline.ga.portfolio import RADIAL_FIT_STEP, RADIAL_LOCAL_STEP

    X, Y = np.meshgrid(x, y)
    opt.screen_genes = opt.coarse.encode((13.0 - (X ** 2 + (Y - 40.0) ** 2) / 1200.0)[None])
    opt.screen_fitness = np.array([0.4])
    opt.radial_starts, opt.radial_scanned = [], 0
    opt._tell_radial_scan(np.zeros((n * n, opt.fine.size)), fitness, None)
    assert [(o, step) for _, _, o, step in opt.radial_starts] == [
        ("the best screened", RADIAL_FIT_STEP), ("scan cell 1", RADIAL_LOCAL_STEP),
        ("scan cell 2", RADIAL_LOCAL_STEP), ("scan cell 3", RADIAL_LOCAL_STEP)]
    assert opt.radial_starts[0][1] == pytest.approx(opt._radial_fit(0)[0].tolist())
    assert opt.phase == "search" and opt.log[-1]["starts"] == pytest.approx([0.9, 0.7, 0.5])


def _resonance_cell(width=0.1, lifted=False):
    """(Portfolio, target heights, tell) of CELL with 4,000 evaluations on a 16 x 16 grid and a
    stand-in resonance: light only within `width` mm RMS of one radial scan cell, nothing elsewhere
    (`lifted`: of the cell as the portfolio traces it, its least-squares image in the fine
    chromosome)."""
    design = design_from_dict(CELL, "cell")
    design = design.replace(ga=dataclasses.replace(design.ga, evaluations=4000))
    x, y = _grid(design, 16, 16)
    opt = Portfolio(design, x, y, np.random.default_rng(2))
    cells = radial_scan(design, design.sensors[0], float(opt.limits.floor), 23)
    if lifted:
        target = opt.heights((cells[4 * 23 + 19] @ opt.radial_lifts[0])[None])[0]
    else:
        target = np.tensordot(cells[4 * 23 + 19], radial_basis(design, design.sensors[0], x, y), axes=1)

    def tell(o, req):
        msd = np.mean((req.heights - target) ** 2, axis=(1, 2))
        o.tell(np.repeat((0.9 * np.maximum(1.0 - msd / width ** 2, 0.0))[:, None], design.ga.batches, axis=1))
    return opt, target, tell


def test_the_radial_scan_lands_on_a_narrow_resonance_and_the_result_keeps_it(tmp_path):
    # a stand-in resonance: light only within 0.1 mm RMS of one profile (one of the scan's
    # cells, rising from the top edge before it falls: far from a straight fall), nothing anywhere
    # else, so no run from one start sees a slope; the scan lands on it, and the result is
    # that profile
    opt, target, tell = _resonance_cell()
    while not opt.stop():
        tell(opt, opt.ask())
    scan = next(e for e in opt.log if e["phase"] == "radial scan")
    assert scan["levels"] == 23 and scan["best_noisy"] > 0.85
    genes, fitness = opt.result()
    assert fitness > 0.85
    assert np.sqrt(np.mean((opt.heights(genes)[0] - target) ** 2)) < 0.05


def test_a_scan_cell_on_a_ridge_narrower_than_a_runs_first_step_is_the_result_itself():
    # light only within 0.01 mm RMS of one scan cell: every radial run from it steps off at its
    # first generation (RADIAL_LOCAL_STEP, 0.3 mm here), so its mean and best see no light, nor
    # does the refine from them; the cell, raced in the final race, keeps the resonance the scan
    # found (and not in the first race: where the refine starts is the runs' to say)
    opt, target, tell = _resonance_cell(width=0.01, lifted=True)
    while not opt.stop():
        tell(opt, opt.ask())
    first, final = (e for e in opt.log if e["run"] == "race")
    assert not any(lab.startswith("radial scan") for lab in first["estimates"])
    assert [lab for lab in final["estimates"] if lab.startswith("radial scan")] == [
        "radial scan about wall sensor 0: scan cell 1"]
    assert final["winner"] == "radial scan about wall sensor 0: scan cell 1"
    runs = [e for e in opt.log if e["run"].startswith("radial profile about wall sensor 0, from scan")]
    assert runs and all(e["best_noisy"] < 0.5 for e in runs)       # no run held the ridge
    genes, fitness = opt.result()
    assert fitness > 0.85
    assert np.sqrt(np.mean((opt.heights(genes)[0] - target) ** 2)) < 1e-9


def test_a_refine_run_that_never_reaches_its_starts_fitness_leaves_the_start_to_the_next():
    # light only within 0.1 mm RMS of one scan cell: the first race's winner is on the ridge
    # (0.90), the radial refine's 3 % step falls off it (its best 0.08) and its mean is 0.8 mm
    # away.  Handed on, that mean started every later run off the ridge (each saw no light);
    # kept, every refine run starts on the ridge, a fine run that kept its start halves the
    # step and hands over to a radial one
    from pipeline.ga.portfolio import REFINE_STEP

    opt, target, tell = _resonance_cell(width=0.1, lifted=True)
    starts = []
    while not opt.stop():
        if opt.phase == "refine" and opt.es is None:
            starts.append(float(np.sqrt(np.mean((opt.heights(opt.refine_start)[0] - target) ** 2))))
        tell(opt, opt.ask())
    refine = [e for e in opt.log if e["phase"] == "refine"]
    assert refine[0]["run"] == "refine 1: radial profile about wall sensor 0"
    assert refine[0]["best_noisy"] < 0.5 and refine[0]["kept_start"]
    assert len(starts) == len(refine) >= 3 and max(starts) < 0.01, starts
    fine_kept = [k for k, e in enumerate(refine[:-1]) if e.get("kept_start") and ": radial" not in e["run"]]
    assert fine_kept and all(": radial profile" in refine[k + 1]["run"] for k in fine_kept)
    assert opt.refine_step < REFINE_STEP
    genes, fitness = opt.result()
    assert fitness > 0.85


def test_coarse_runs_far_below_a_directed_beams_leader_end_and_the_refine_takes_their_budget():
    # the radial scan finds the resonance (0.9); the coarse runs after the radial ones (wide
    # runs from the best, population 18) see no light at all: each ends after
    # DOMINATED_GENERATIONS generations, the search ends after DOMINATED_RUNS of them, and the
    # refine gets what the search phase would have spent (without the rule the coarse runs
    # fill the search phase, to 0.67 of the budget, and the refine keeps a quarter of it)
    from pipeline.ga.portfolio import DOMINATED_GENERATIONS, DOMINATED_RUNS

    opt, _, tell = _resonance_cell()
    while not opt.stop():
        tell(opt, opt.ask())
    search = [e for e in opt.log if e["phase"] == "search"]
    coarse = [e for e in search if not e["run"].startswith("radial")]
    assert [e["ended"] for e in coarse] == ["dominated"] * DOMINATED_RUNS
    assert all(e["evaluations"] == DOMINATED_GENERATIONS * 18 for e in coarse)
    refine = sum(e["evaluations"] for e in opt.log if e["phase"] == "refine")
    assert refine > 0.4 * (4000 - 200), refine


def test_the_radial_scan_and_runs_come_first_and_keep_to_their_share(tmp_path):
    from pipeline.ga.portfolio import RADIAL_SCAN_STARTS

    design = load_design(tiny_design(tmp_path, face="x0", evaluations=1200, photons=400))
    log = optimize(design, tmp_path / "out").summary["made_by"]["log"]
    assert [e["phase"] for e in log[:2]] == ["planes", "radial scan"]
    scan = log[1]
    share = RADIAL_SHARE * (1200 - 200)
    assert scan["levels"] == 12 and len(scan["starts"]) == RADIAL_SCAN_STARTS    # 144 <= half the share
    search = [e for e in log if e.get("phase") == "search"]
    radial = [e for e in search if e["run"].startswith("radial")]
    assert [e["run"] for e in radial] == ["radial profile about wall sensor 0, from the best screened"] + [
        f"radial profile about wall sensor 0, from scan cell {k}" for k in (1, 2, 3)]
    assert search[:4] == radial
    assert any(e["run"].startswith("from ") for e in search)      # the coarse runs still run
    assert 12 * 12 + sum(e["evaluations"] for e in radial) <= share + 16
    # the refine runs give up only RADIAL_FROM_REFINE of it: about a quarter of the budget is
    # theirs, less the first race's evaluations (with all of it from them: about 50)
    refine = [e for e in log if e.get("phase") == "refine"]
    assert sum(e["evaluations"] for e in refine) > 0.15 * (1200 - 200)


def test_no_radial_scan_when_the_screen_and_plane_scan_spent_its_share(tmp_path):
    # 250 evaluations: the radial share is 15, the plane scan alone takes 34
    design = load_design(tiny_design(tmp_path, face="x0", evaluations=250, photons=400))
    log = optimize(design, tmp_path / "out").summary["made_by"]["log"]
    assert not any(e["phase"] == "radial scan" or e["run"].startswith("radial") for e in log)


def test_with_two_radial_sensors_each_scan_takes_half_the_cells(tmp_path):
    sensors = [{"face": "x0", "center": [20.0, 7.5], "size": [6.0, 6.0]},
               {"face": "x1", "center": [40.0, 7.5], "size": [6.0, 6.0]}]
    design = design_from_dict(CELL | {"sensor": sensors}, "cell")
    design = design.replace(ga=dataclasses.replace(design.ga, evaluations=5000))
    opt = Portfolio(design, *_grid(design, 16, 16), np.random.default_rng(1))
    opt.screen_fitness = np.zeros(200)
    opt.radial_order = [1, 0]
    assert opt._radial_scan_levels() == 17         # 2 x 17^2 = 578: about one sensor's 25^2


def test_a_portfolio_restored_between_two_radial_scans_asks_exactly_what_the_original_asks():
    sensors = [{"face": "x0", "center": [20.0, 7.5], "size": [6.0, 6.0]},
               {"face": "x1", "center": [40.0, 7.5], "size": [6.0, 6.0]}]
    design = design_from_dict(CELL | {"sensor": sensors}, "cell")
    design = design.replace(ga=dataclasses.replace(design.ga, evaluations=1200))
    assert_restored_portfolio_asks_the_same(
        design, *_grid(design, 16, 16), lambda o: o.phase == "radial_scan" and o.radial_scanned == 1)


@pytest.mark.slow
def test_the_default_catches_98_percent_of_the_papers_parallel_beam_on_a_wall_sensor(tmp_path):
    # designs/arapuca-parallel.toml with every default: the radial run's profile is what
    # gets there (without the radial runs: 0.951, docs/optimizer.md)
    res = optimize(load_design("designs/arapuca-parallel.toml"), tmp_path / "out")
    assert res.efficiency > 0.97
    assert "radial" in res.summary["made_by"]["log"][-1]["winner"]


def test_a_portfolio_restored_in_a_radial_run_asks_exactly_what_the_original_asks():
    # a radial run lives in run_meta (its sensor and share) and the CMA-ES state
    design = design_from_dict(CELL, "cell")
    design = design.replace(ga=dataclasses.replace(design.ga, evaluations=1200))
    assert_restored_portfolio_asks_the_same(
        design, *_grid(design, 16, 16),
        lambda o: o.es is not None and o.run_meta["kind"] == "radial" and o.es.generation >= 2)



def _refine_cell(target):
    """CELL with 4,000 evaluations on a 16 x 16 grid, its Portfolio, and a stand-in best at `target`.

    `target`: radial profile genes about the sensor, or heights (ny, nx).
    """
    design = design_from_dict(CELL, "cell")
    design = design.replace(ga=dataclasses.replace(design.ga, evaluations=4000))
    x, y = _grid(design, 16, 16)
    z = np.asarray(target, float)
    if z.ndim == 1:
        z = np.tensordot(z, radial_basis(design, design.sensors[0], x, y), axes=1)
    return design, x, y, Portfolio(design, x, y, np.random.default_rng(2)), standin_tell(design, z, 10.0, 0.9)


#: A profile with a cubic term no coarse quadric holds: a radial run wins the first race.
CUBIC = [12.0, 0.0, -2.0, 6.0]


def test_a_refine_start_is_a_radial_profile_only_when_it_is_one():
    design = design_from_dict(CELL, "cell")
    opt = Portfolio(design, *_grid(design), np.random.default_rng(1))
    profile = np.array([12.0, 0.5, 3.0, -1.0])
    opt.refine_start = profile @ opt.radial_lifts[0]
    sensor, genes = opt._start_profile()
    assert sensor == 0 and genes == pytest.approx(profile, abs=1e-9)
    # a paraboloid with two curvatures is no profile about the foot
    X, Y = np.meshgrid(*_grid(design))
    opt.refine_start = opt.fine.encode((13.0 - X ** 2 / 1600.0 - (Y - 40.0) ** 2 / 100.0)[None])[0]
    assert opt._start_profile() is None


def test_a_radial_winner_is_refined_first_in_its_profile_genes_within_its_share():
    # the target has a cubic term no coarse quadric holds, so a radial run wins the first
    # race; the first refine run goes on in the profile's four genes, for at most
    # RADIAL_REFINE_SHARE of the refine budget, and the fine runs start from its mean
    from pipeline.ga.portfolio import RADIAL_REFINE_SHARE, REFINE_SHARE, SEARCH_SHARE

    design, x, y, opt, tell = _refine_cell(CUBIC)
    refine_end = None
    while not opt.stop():
        tell(opt, opt.ask())
        if opt.phase == "refine" and refine_end is None:
            refine_end = opt._phase_end(SEARCH_SHARE + REFINE_SHARE) - opt.evaluations
    log = opt.log
    race = next(e for e in log if e["run"] == "race")
    assert race["winner"].startswith("radial profile about wall sensor 0")
    refine = [e for e in log if e["phase"] == "refine"]
    assert refine[0]["run"] == "refine 1: radial profile about wall sensor 0"
    assert refine[0]["evaluations"] <= RADIAL_REFINE_SHARE * refine_end + 16
    assert refine[1]["run"] == "refine 2"
    # it keeps the radial runs' result (on this smooth stand-in the runs from the scan's cells
    # already reach its peak; a fine run's first step would lose a real resonance)
    assert refine[0]["best_noisy"] >= race["estimates"][race["winner"]] - 1e-3


def test_without_a_radial_winner_the_refine_runs_are_fine_from_the_start():
    X, Y = np.meshgrid(*_grid(design_from_dict(CELL, "cell"), 16, 16))
    lopsided = 12.0 - X ** 2 / 1600.0 - (Y - 40.0) ** 2 / 100.0     # a coarse quadric, no profile
    design, x, y, opt, tell = _refine_cell(lopsided)
    while not opt.stop():
        tell(opt, opt.ask())
    refine = [e["run"] for e in opt.log if e["phase"] == "refine"]
    assert refine and refine[0] == "refine 1"


def test_a_portfolio_restored_in_a_radial_refine_run_asks_exactly_what_the_original_asks():
    design, x, y, _, tell = _refine_cell(CUBIC)
    assert_restored_portfolio_asks_the_same(
        design, x, y,
        lambda o: o.phase == "refine" and o.es is not None and o.run_meta["kind"] == "radial"
        and o.es.generation >= 2, rng_seed=2, tell=tell)
