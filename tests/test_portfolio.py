"""The default optimiser's parts, each alone: CMA-ES, races, fabrication limits, families,
and the portfolio's promises (at least the best plane, at least its initial best, better
than the paper's GA at the same budget)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from pipeline.design import design_from_dict, load_design
from pipeline.ga.cma_search import CMASearch
from pipeline.ga.fabrication import FabricationLimits, soft_max
from pipeline.ga.families import paraboloid_family, starting_surfaces
from pipeline.ga.race import Race, paired_difference
from pipeline.ga.run import optimize

from ga_helpers import assert_restored_portfolio_asks_the_same, tiny_design

CELL = {
    "name": "cell", "box": {"width": 100.0, "depth": 80.0, "height": 15.0},
    "sensor": {"face": "x0", "center": [40.0, 7.5], "size": [6.0, 6.0]},
    "source": {"kind": "parallel"},
}


def _grid(design, n=64):
    return np.linspace(0, design.box.width, n), np.linspace(0, design.box.depth, n)


# ---- CMA-ES -------------------------------------------------------------------------

def test_cma_search_converges_on_a_quadratic():
    rng = np.random.default_rng(3)
    target = np.linspace(-2, 3, 10)
    es = CMASearch(np.zeros(10), 1.0)
    for _ in range(400):
        X = es.ask(rng)
        es.tell(X, -np.sum((X - target) ** 2 * np.arange(1, 11), axis=1))   # ill-conditioned
    assert np.abs(es.mean - target).max() < 1e-5


def test_cma_search_state_round_trip_is_bit_identical():
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    a = CMASearch(np.ones(4), 0.5, scales=[1, 1, 0.5, 0.25])
    for _ in range(3):
        X = a.ask(rng_a)
        a.tell(X, -np.sum(X**2, axis=1))
        rng_b.standard_normal((a.popsize, 4))       # keep the twin's stream in step
    b = CMASearch.from_state(a.state("p_"), "p_")
    for _ in range(3):
        Xa, Xb = a.ask(rng_a), b.ask(rng_b)
        np.testing.assert_array_equal(Xa, Xb)
        a.tell(Xa, -np.sum(Xa**2, axis=1))
        b.tell(Xb, -np.sum(Xb**2, axis=1))
    np.testing.assert_array_equal(a.C, b.C)


# ---- races ----------------------------------------------------------------------------

def test_a_race_drops_the_clearly_worse_and_keeps_the_equal():
    rng = np.random.default_rng(0)
    race = Race(3)
    for _ in range(4):
        n = int(race.alive.sum())
        base = rng.binomial(1000, 0.5, 10) / 1000            # shared photons: the pairs move together
        levels = np.array([0.0, 0.0, -0.05])[race.alive]
        race.add_round(base[None, :] + levels[:, None] + rng.normal(0, 0.002, (n, 10)))
    assert list(race.alive) == [True, True, False]
    assert race.leader() in (0, 1)


def test_paired_difference_uses_the_spread_of_the_pairs():
    a = np.array([0.50, 0.52, 0.49, 0.51] * 10)
    out = paired_difference(a + 0.01, a)
    assert out["difference"] == pytest.approx(0.01) and out["stderr"] == pytest.approx(0.0, abs=1e-12)
    assert out["p_value"] == 0.0
    noisy = paired_difference(a, a[::-1])
    assert abs(noisy["z"]) < 1 and 0.2 < noisy["p_value"] < 0.8


# ---- fabrication limits -----------------------------------------------------------------

def test_soft_max_is_the_max_away_from_a_tie_and_smooth_at_it():
    a = np.linspace(-5, 5, 1001)
    m = soft_max(a, 0.0, 2.0)
    assert np.all(m >= np.maximum(a, 0.0))
    np.testing.assert_array_equal(m[np.abs(a) >= 2.0], np.maximum(a, 0.0)[np.abs(a) >= 2.0])
    assert np.abs(np.diff(m, 2)).max() < 2e-3          # no kink (a kink would jump by 1e-2 here)


def test_the_sensor_skirt_keeps_a_wall_sensor_uncovered_and_is_itself_buildable():
    design = design_from_dict(CELL)
    x, y = _grid(design)
    limits = FabricationLimits.from_design(design, x, y)
    floor = limits.project(np.full((1, y.size, x.size), 0.0))[0]      # the lowest surface there is
    span = (y >= 37) & (y <= 43)
    assert np.all(floor[span, 0] >= 10.5 - 1e-9)                      # the sensor's top edge
    assert np.all(floor[:, x > 20] == pytest.approx(limits.floor))    # the floor, away from it
    assert limits.violation(floor[None])[0] == 0.0                    # no slot, no crease


def test_steep_and_tight_surfaces_are_scored_unbuildable():
    design = design_from_dict(CELL)
    x, y = _grid(design)
    limits = FabricationLimits.from_design(design, x, y)
    X, Y = np.meshgrid(x, y)
    ramp = limits.project(np.clip(60 - 1.5 * X, 0, 15)[None])          # 56 degrees
    bump = limits.project((12 - 2.0 * np.exp(-((X - 60) ** 2 + (Y - 40) ** 2) / 2.0))[None])
    gentle = limits.project((12 - 0.02 * (X - 50) ** 2 / 10)[None])
    v = limits.violation(np.concatenate([ramp, bump, gentle]))
    assert v[0] > 0 and v[1] > 0 and v[2] == 0


# ---- families -------------------------------------------------------------------------------

def test_the_focused_paraboloids_focus_a_parallel_beam_on_a_window_sensor():
    from pipeline.trace.kernel import trace_population
    from pipeline.trace.scene import Scene

    design = design_from_dict({**CELL, "box": {"width": 60.0, "depth": 50.0, "height": 40.0},
                               "sensor": {"face": "window", "center": [20.0, 30.0], "size": [4.0, 4.0]}})
    x, y = _grid(design)
    fam = paraboloid_family(design, x, y, n_vertex=2, n_focal=3)
    focused = [k for k, n in enumerate(fam.names) if n.startswith("focused")]
    assert len(focused) == 12
    zs = FabricationLimits.from_design(design, x, y).project(fam.z[focused])
    eff = trace_population(Scene.from_design(design), x, y, zs, 4000, 1).efficiency
    assert eff.max() > 0.95                 # an off-centre sensor: the focus, not the centre


def test_wall_sensor_paraboloids_stand_on_the_sensor_wall():
    design = design_from_dict(CELL)
    x, y = _grid(design, 65)
    fam = paraboloid_family(design, x, y, n_vertex=2, n_focal=2)
    for z in fam.z:
        j, i = np.unravel_index(np.argmax(z), z.shape)
        assert i == 0 and abs(y[j] - 40.0) < 1.3       # the vertex: on x0, below the sensor
    names = starting_surfaces(design, x, y, 0.3).names
    assert any(n.startswith("plane 10.5") for n in names)      # a plane at the sensor's top edge
    assert any(n.startswith("wedge") for n in names)


# ---- the portfolio's promises ---------------------------------------------------------------

def test_the_default_keeps_at_least_its_initial_best_and_the_best_plane(tmp_path):
    design = load_design(tiny_design(tmp_path, kind="isotropic", face="x0", evaluations=400, photons=400))
    res = optimize(design, tmp_path / "out")
    s = res.summary
    assert s["initial"]["z"] > -2            # the screened best races to the end
    assert s["versus_best_plane"]["verdict"] != "worse than the best plane"


@pytest.mark.slow
def test_the_default_beats_the_papers_ga_at_the_same_budget(tmp_path):
    design = load_design(tiny_design(tmp_path, face="x0", evaluations=1200, photons=400))
    ours = optimize(design, tmp_path / "ours")
    ga = design.replace(ga=dataclasses.replace(design.ga, optimizer="ga", population=40, generations=29))
    paper = optimize(ga, tmp_path / "ga")
    assert paper.evaluations == 1200
    assert ours.efficiency > paper.efficiency + 0.1


def test_run_reports_the_initial_best_on_fresh_photons(tmp_path):
    from pipeline.chain import initial_best
    from pipeline.ga import history

    design = load_design(tiny_design(tmp_path, evaluations=300))
    optimize(design, tmp_path / "out")
    meta = json.loads((tmp_path / "out" / "surface.json").read_text())
    first = history.read(tmp_path / "out" / "history.csv")[0]["best"]
    assert initial_best(tmp_path / "out") == meta["initial"]["efficiency"]
    assert initial_best(tmp_path / "out") != first      # not the argmax on the photons that chose it


def test_pycma_returns_its_distribution_mean_not_its_luckiest_draw():
    from pipeline.ga.cmaes import CMAES
    from pipeline.ga.settings import GASettings

    rng = np.random.default_rng(2)
    opt = CMAES(rng.normal(size=(8, 4)), GASettings(population=8, cma_noise=False), 0.5, 3)
    for _ in range(6):
        X = opt.ask()
        # noisy fitness around a quadratic: the best draw is luck as much as merit
        f = -np.sum(X**2, axis=1) + rng.normal(0, 0.5, len(X))
        opt.tell(np.repeat(f[:, None], 10, axis=1))
    genes, fitness = opt.result()
    np.testing.assert_array_equal(genes, opt.es.result.xfavorite)
    assert fitness is None                               # the mean was never traced
    assert not np.array_equal(genes, opt.best_genes)


# ---- [ga] guide: the light guide's height as a gene (issue 9 item 6) --------------------

GUIDED = {
    "name": "guided", "box": {"width": 40.0, "depth": 30.0, "height": 10.0},
    # the SiPM sees only a guide whose edge faces it: z in [5, 7] on the wall x0
    "sensor": {"face": "x0", "center": [15.0, 6.0], "size": [10.0, 2.0]},
    "source": {"kind": "guide"},
    "guide": {"bottom": 1.0, "thickness": 2.0, "index": 1.58},
    "surface": {"nx": 16, "ny": 16, "modes": 4},
    "ga": {"guide": True, "evaluations": 400, "photons": 400, "batches": 5, "retrace_photons": 4000},
}


def test_the_guide_gene_moves_the_guide_to_face_the_sensor(tmp_path):
    design = design_from_dict(GUIDED)
    res = optimize(design, tmp_path / "out")
    bottom = res.summary["guide"]["bottom"]
    assert 4.0 <= bottom <= 6.0                   # its edge (bottom .. bottom + 2) faces z 5..7
    # the design's own guide, 1..3 mm, faces no SiPM: far less light
    fixed = optimize(design_from_dict({**GUIDED, "ga": {**GUIDED["ga"], "guide": False}}), tmp_path / "f")
    assert res.efficiency > 2 * fixed.efficiency


def test_the_guide_gene_needs_a_guide_and_the_portfolio():
    from pipeline.errors import DesignError

    with pytest.raises(DesignError, match="ga.guide"):
        design_from_dict({**CELL, "ga": {"guide": True}})
    with pytest.raises(DesignError, match="ga.guide"):
        design_from_dict({**GUIDED, "ga": {"guide": True, "optimizer": "ga"}})


def test_the_final_race_holds_the_plane_at_each_wall_sensors_top_edge():
    # near its best height a plane's efficiency is flat within the scan's noise: the
    # lowest plane that leaves the sensor uncovered races beside the scan's best
    from pipeline.ga.portfolio import Portfolio

    design = design_from_dict(CELL | {"source": {"kind": "isotropic"}}, "cell")
    opt = Portfolio(design, *_grid(design), np.random.default_rng(1))
    opt.plane_genes = opt.plane_genes.copy()
    opt.plane_genes[0] = 12.3
    genes, labels = opt._final_planes()
    assert labels[0] == "best plane" and labels[1].startswith("plane at sensor top")
    z = opt.heights(genes)
    assert np.allclose(z[0], 12.3) and np.allclose(z[1], 10.5, atol=0.01)    # planes (the skirt softened)
    assert np.all(opt.limits.violation(z) == 0)


@pytest.mark.parametrize("kind", ["parallel", "isotropic"])
def test_diffuse_light_searches_wide_and_directed_light_restarts_small(tmp_path, kind):
    # diffuse light has broad optima and heavy noise: every search run is wide and the
    # refine starts larger; a parallel beam's resonances want small-step restarts
    from pipeline.ga.portfolio import DIFFUSE_REFINE_STEP, REFINE_STEP

    design = load_design(tiny_design(tmp_path, kind=kind, face="x0", evaluations=600, photons=400))
    log = optimize(design, tmp_path / "out").summary["made_by"]["log"]
    runs = [e["run"] for e in log if e.get("phase") == "search"]
    assert runs
    if kind == "isotropic":
        assert all(r.startswith("wide") for r in runs)
    else:
        assert any(r.startswith("from ") for r in runs)
    from pipeline.ga.portfolio import Portfolio
    opt = Portfolio(design, *_grid(design), np.random.default_rng(1))
    assert opt.refine_step == (DIFFUSE_REFINE_STEP if kind == "isotropic" else REFINE_STEP)


@pytest.mark.parametrize("kind", ["parallel", "isotropic"])
def test_diffuse_light_refines_first_in_the_middle_chromosome(tmp_path, kind):
    # diffuse light: the first refine run searches degree < 4 per axis (16 genes) from the
    # race's winner, the fine chromosome's higher terms held; a parallel beam refines in
    # the fine chromosome at once
    from pipeline.ga.portfolio import MIDDLE_MODES, Portfolio

    design = design_from_dict(CELL | {"source": {"kind": kind}}, "cell")
    opt = Portfolio(design, *_grid(design), np.random.default_rng(1))
    start = np.zeros(opt.fine.size)
    start[0] = 10.0
    start[1] = 0.5       # a tilt: no radial profile about the sensor (a plane is one, refined as such)
    opt.phase, opt.refine_start = "refine", start
    opt.ask()
    lifted = opt._pending["genes"]                      # what is traced, fine genes
    level = opt.fine.degrees.max(axis=1)
    moved = np.abs(lifted - start).max(axis=0) > 1e-9
    if kind == "isotropic":
        assert opt.es.mean.size == MIDDLE_MODES ** 2 and "middle" in opt.run_meta["label"]
        assert moved[level == MIDDLE_MODES - 1].all() and not moved[level >= MIDDLE_MODES].any()
    else:
        assert opt.es.mean.size == opt.fine.size and moved[level >= MIDDLE_MODES].any()

    # the whole run: the middle run comes first and leaves budget to the fine runs after it
    if kind == "isotropic":
        path = tiny_design(tmp_path, kind=kind, face="x0", evaluations=800, photons=400)
        log = optimize(load_design(path), tmp_path / "out").summary["made_by"]["log"]
        refine = [e["run"] for e in log if e.get("phase") == "refine"]
        assert len(refine) >= 2 and "middle" in refine[0] and "middle" not in refine[1]


@pytest.mark.parametrize("kind, efficiency, grows", [("isotropic", 0.02, True), ("isotropic", 0.3, False),
                                                     ("lambertian", 0.0, True), ("parallel", 0.02, False)])
def test_a_faint_cells_plane_scan_traces_each_plane_on_enough_photons(kind, efficiency, grows):
    # on a faint cell 8 x photons leave a plane's efficiency 5-10 % noisy and the scan's
    # argmax fell on planes up to 10 % below the best one: for diffuse light both passes trace
    # each plane on as many photons as bring the best screened plane to PLANE_REL_NOISE;
    # a parallel beam's planes are never its result and keep the scan's photons
    from pipeline.ga.portfolio import PLANE_MAX_PHOTONS, PLANE_PHOTONS, PLANE_REL_NOISE, Portfolio

    design = design_from_dict(CELL | {"source": {"kind": kind}}, "cell")
    opt = Portfolio(design, *_grid(design, 16), np.random.default_rng(1))
    screen = opt.ask()
    fitness = np.full(len(screen.heights), 0.9 * efficiency)
    flat = np.flatnonzero(np.all(np.abs(opt._pending["genes"][:, 1:opt.coarse.size]) < 1e-9, axis=1))
    fitness[flat[2]] = efficiency                         # the best screened plane
    fitness[~np.isin(np.arange(fitness.size), flat)] = 1.0   # curved surfaces do not count
    opt.tell(np.repeat(fitness[:, None], opt.batches, axis=1))
    assert opt.phase == "planes"
    base = PLANE_PHOTONS * opt.max_photons
    if not grows:
        wanted = base
    elif efficiency == 0:
        wanted = PLANE_MAX_PHOTONS * opt.max_photons
    else:
        wanted = (1 - efficiency) / (efficiency * PLANE_REL_NOISE**2)
    for _ in range(2):                                    # both passes
        req = opt.ask()
        assert req.photons == pytest.approx(wanted, abs=opt.batches)
        opt.tell(np.full((len(req.heights), opt.batches), efficiency))
    # a parallel beam on CELL's wall sensor scans its radial profile next
    assert opt.phase == ("radial_scan" if kind == "parallel" else "search")
    assert opt.log[-1]["photons"] == req.photons


def _final_race_of_a_tilt_and_two_planes():
    """A portfolio in its final race: a tilted refine result at 9 mm, the scan's best plane
    (10.7 mm) and the plane at the wall sensor's top edge (10.5 mm), nothing traced yet."""
    from pipeline.ga.portfolio import Portfolio
    from pipeline.ga.race import Race

    design = design_from_dict(CELL | {"source": {"kind": "isotropic"}}, "cell")
    opt = Portfolio(design, *_grid(design), np.random.default_rng(1))
    opt.plane_genes = opt.plane_genes.copy()
    opt.plane_genes[0] = 10.7
    planes, labels = opt._final_planes()
    refined = planes[:1].copy()
    refined[0, 0], refined[0, 1] = 9.0, 0.5
    opt.phase = "final"
    opt.cand_genes, opt.cand_labels = np.concatenate([refined, planes]), ["refine 1: mean"] + labels
    opt.race = Race(3)
    return opt


@pytest.mark.parametrize("scan_gain, expect", [(0.001, 10.5), (0.02, 10.7)])
def test_the_final_race_keeps_the_sensor_top_plane_unless_a_plane_beats_it(scan_gain, expect):
    # planes a few tenths of a mm apart differ by less than the race resolves: the plane at
    # the wall sensor's top (10.5 mm here) is the incumbent, and the scan's best plane
    # (10.7 mm) must beat it like any challenger
    opt = _final_race_of_a_tilt_and_two_planes()
    assert opt.cand_labels[1:] == ["best plane", "plane at sensor top 10.50 mm"]
    rng = np.random.default_rng(4)
    common = rng.normal(0.0, 0.004, 40)                  # paired: the same photons for all three
    own = rng.normal(0.0, 0.004, (3, 40))               # a 0.001 gain is about 1 paired SE
    opt.race.add_round(np.array([0.100, 0.1225 + scan_gain, 0.1225])[:, None] + common + own)
    opt._finish_race()
    while opt.phase == "final":                          # undecided: the two race on alone, level
        opt.ask()
        opt.tell((0.1225 + rng.normal(0.0, 0.004, (1, 40)) + rng.normal(0.0, 0.004, (2, 40)))
                 [:int(opt.race.alive.sum())])
    assert opt.phase == "done" and opt.best_genes[0] == pytest.approx(expect)


@pytest.mark.parametrize("duel_gain, expect", [(0.002, 9.0), (0.0, 10.5)])
def test_an_undecided_final_race_lets_its_leader_race_the_plane_alone(duel_gain, expect):
    # after its four rounds a dozen candidates can leave the leader short of the corrected
    # level against the plane although it is ahead: the two race on alone (more photons
    # each round) and the leader wins once it is clear, else the plane stays the result
    from pipeline.ga.portfolio import FINAL_DUEL_ROUNDS, RACE_ROUNDS
    from pipeline.ga.race import paired_difference

    opt = _final_race_of_a_tilt_and_two_planes()
    opt.race_photons = 4000
    rng = np.random.default_rng(11)

    def round_of(gain, alive):
        common = rng.normal(0.0, 0.004, 10)
        means = np.array([0.1225 + gain, 0.1125, 0.1225])        # leader, best plane, sensor-top plane
        return (means[:, None] + common + rng.normal(0.0, 0.003, (3, 10)))[alive]

    for _ in range(RACE_ROUNDS):
        opt._race_round(round_of(0.0012, opt.race.alive.copy()))
    z = paired_difference(opt.race.batches[0], opt.race.batches[2])["z"]
    assert 0 < z < 2.24 and opt.phase == "final"          # ahead, not beyond norm.isf(0.025 / 2)
    assert list(np.flatnonzero(opt.race.alive)) == [0, 2]  # the leader and the incumbent, alone
    for _ in range(FINAL_DUEL_ROUNDS):
        if opt.phase != "final":
            break
        req = opt.ask()
        assert len(req.heights) == 2 and req.photons > 4000
        opt.tell(round_of(duel_gain, opt.race.alive.copy()))
    assert opt.phase == "done" and opt.best_genes[0] == pytest.approx(expect)
    assert opt.log[-1]["rounds"] <= RACE_ROUNDS + FINAL_DUEL_ROUNDS


def test_a_portfolio_restored_in_its_middle_run_asks_exactly_what_the_original_asks():
    # the middle run lives in run_meta (its lift) and the CMA-ES state: a checkpoint taken
    # inside it must resume bit for bit
    design = design_from_dict(CELL | {"source": {"kind": "isotropic"}}, "cell")
    design = design.replace(ga=dataclasses.replace(design.ga, evaluations=1200))
    assert_restored_portfolio_asks_the_same(
        design, *_grid(design, 16),
        lambda o: o.phase == "refine" and o.es is not None and o.run_meta["kind"] == "middle"
        and o.es.generation >= 2)
