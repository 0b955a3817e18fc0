"""The noise-robust parts of the GA: pooled elites, the one-sided sign test, the
Legendre chromosome, spheres focused on the detector, and the --set overrides."""


import numpy as np
import pytest

from pipeline.design import load_design
from pipeline.errors import InputError
from pipeline.ga import sign_test
from pipeline.ga.algorithm import GeneticAlgorithm
from pipeline.ga.chromosome import FourierChromosome, LegendreChromosome, make_chromosome
from pipeline.ga.population import detector_centre, focused_radii, focused_sections
from pipeline.ga.settings import GASettings, override_sections

from ga_helpers import tiny_design


# ---- the one-sided sign test -------------------------------------------------

def test_one_sided_sign_test_on_known_counts():
    a = np.arange(10.0)
    assert sign_test.sign_p_greater(a + 1, a) == pytest.approx(1 / 1024)
    nine = a + 1
    nine[0] = -1.0
    assert sign_test.sign_p_greater(nine, a) == pytest.approx(11 / 1024)
    assert sign_test.sign_p_greater(a, a + 1) == pytest.approx(1.0)
    tied = a.copy()
    tied[:5] += 1  # 5 wins, 5 ties: the ties drop out, 5 of 5 -> 1/32
    assert sign_test.sign_p_greater(tied, a) == pytest.approx(1 / 32)
    assert sign_test.sign_p_greater(a, a) == 1.0


# ---- pooled elites -------------------------------------------------------------

def _ga(P=6, G=3, **kw):
    settings = GASettings(population=P, elites=2, batches=10, **kw)
    genes = np.arange(P * G, dtype=float).reshape(P, G)
    return GeneticAlgorithm(genes, settings, 0.1, np.random.default_rng(0))


def _samples(levels, M=10, jitter=None):
    s = np.repeat(np.asarray(levels, dtype=float)[:, None], M, axis=1)
    return s if jitter is None else s + jitter


def test_elites_pool_their_samples_across_generations():
    ga = _ga()
    ga.tell(_samples([0.5, 0.9, 0.1, 0.8, 0.2, 0.3]))
    assert ga.elite_count == 2 and list(ga.elite_n) == [1, 1]
    first = ga.genes[:2].copy()
    # next generation: the elites (rows 0, 1) measure lower, no child is significantly better
    ga.tell(_samples([0.7, 0.6, 0.1, 0.1, 0.1, 0.1]))
    np.testing.assert_array_equal(ga.genes[:2], first)
    assert list(ga.elite_n) == [2, 2]
    np.testing.assert_allclose(ga.elite_sum, [0.9 + 0.7, 0.8 + 0.6])
    assert ga.best_fitness == pytest.approx(0.8)  # the pooled mean of the better elite


def test_a_child_displaces_only_the_weakest_elite_and_only_when_significant():
    ga = _ga()
    ga.tell(_samples([0.5, 0.9, 0.1, 0.8, 0.2, 0.3]))
    elites = ga.genes[:2].copy()
    # child 2 is better than both elites on average, but wins only 8 of 10 batches: p = 0.055
    s = _samples([0.90, 0.80, 0.95, 0.1, 0.1, 0.1])
    s[2, :2] = 0.70
    ga.tell(s)
    np.testing.assert_array_equal(ga.genes[:2], elites)
    # now it wins every batch: it takes the place of the weakest elite (row 1), not the best
    child = ga.genes[2].copy()
    s = _samples([0.90, 0.80, 0.95, 0.1, 0.1, 0.1])
    ga.genes[2] = child
    ga.tell(s)
    np.testing.assert_array_equal(ga.genes[0], elites[0])
    np.testing.assert_array_equal(ga.genes[1], child)
    assert list(ga.elite_n) == [3, 1]


def test_a_child_exactly_as_good_rarely_displaces_an_elite():
    # every individual draws from the same distribution: any displacement is noise.
    # Testing every child on the photons that ranked it displaced one in ~40 % of
    # generations; the challenger, tested once on new photons, in <= alpha.
    rng = np.random.default_rng(0)
    P = 20
    ga = GeneticAlgorithm(np.zeros((P, 3)), GASettings(population=P, elites=2, batches=10),
                          0.1, np.random.default_rng(1))
    for _ in range(400):
        ga.tell(rng.binomial(200, 0.3, (P, 10)) / 200)
    assert ga.displacements / 399 < 0.05


def test_without_pooling_the_elites_are_the_top_of_this_generation():
    ga = _ga(elite_pool=False)
    ga.tell(_samples([0.5, 0.9, 0.1, 0.8, 0.2, 0.3]))
    genes = ga.genes.copy()
    ga.tell(_samples([0.1, 0.2, 0.9, 0.8, 0.1, 0.1]))
    np.testing.assert_array_equal(ga.genes[:2], genes[[2, 3]])
    assert ga.best_fitness == pytest.approx(0.9)


def test_state_round_trip_keeps_the_pools():
    ga = _ga()
    ga.tell(_samples([0.5, 0.9, 0.1, 0.8, 0.2, 0.3]))
    arrays, meta = ga.state()
    back = GeneticAlgorithm.restore(arrays, meta, ga.settings)
    s = _samples([0.7, 0.6, 0.1, 0.1, 0.1, 0.2])
    assert ga.tell(s) == back.tell(s)
    np.testing.assert_array_equal(ga.genes, back.genes)
    np.testing.assert_array_equal(ga.elite_sum, back.elite_sum)


def test_too_few_batches_for_the_displacement_test_are_refused(tmp_path):
    problem = GASettings.validate_against(GASettings(batches=4, photons=2000), None)
    assert problem and problem[0] == "batches"
    assert GASettings.validate_against(GASettings(batches=4, photons=2000, elite_pool=False), None) is None


# ---- the Legendre chromosome -----------------------------------------------------

def test_legendre_represents_a_paraboloid_exactly():
    c = LegendreChromosome(33, 29, 3)
    assert c.size == 9
    x, y = np.linspace(0, 100, 33), np.linspace(0, 80, 29)
    X, Y = np.meshgrid(x, y)
    z = 40.0 - ((X - 50) ** 2 + (Y - 40) ** 2) / 160.0
    np.testing.assert_allclose(c.decode(c.encode(z)), z, atol=1e-10)
    # the band-limited FFT cannot: the periodic extension has a kink at the walls
    f = FourierChromosome(33, 29, 3)
    assert np.abs(f.decode(f.encode(z)) - z).max() > 1.0


def test_legendre_genes_are_amplitudes_and_ordered_low_to_high():
    c = LegendreChromosome(16, 12, 5)
    g = c.encode(np.full((12, 16), 7.0))
    assert g[0] == pytest.approx(7.0) and np.abs(g[1:]).max() < 1e-10
    assert np.all(np.diff(c.levels) >= 0) and c.levels.max() == 4
    batch = np.random.default_rng(0).normal(size=(3, c.size))
    np.testing.assert_allclose(c.encode(c.decode(batch)), batch, atol=1e-9)
    assert c.decode(np.eye(c.size)[0]).shape == (12, 16)


def test_the_surface_basis_setting_picks_the_chromosome(tmp_path):
    design = load_design(tiny_design(tmp_path, optimizer="ga"))
    s = design.surface
    assert s.resolved("ga") == ("fft", 4) and s.resolved("portfolio") == ("legendre", 4)
    assert isinstance(make_chromosome(*s.resolved("ga")[:1], s.nx, s.ny, 4), FourierChromosome)
    leg = override_sections(design, ["surface.basis='legendre'", "surface.modes=3"])
    assert isinstance(make_chromosome(leg.surface.basis, 16, 16, 3), LegendreChromosome)
    assert override_sections(design, ["surface.basis=legendre", "surface.modes=0"]).surface.resolved("ga")[1] == 6
    with pytest.raises(InputError, match="modes"):
        override_sections(design, ["surface.basis=legendre", "surface.modes=17"])
    with pytest.raises(InputError, match="basis"):   # the portfolio searches Legendre genes
        override_sections(design, ["surface.basis=fft", "ga.optimizer=portfolio"])
    with pytest.raises(InputError, match="ga.nope"):
        override_sections(design, ["ga.nope=1"])
    assert override_sections(design, ["ga.elite_pool=false"]).ga.elite_pool is False


# ---- spheres focused on the detector ---------------------------------------------------

def test_focused_spheres_put_their_paraxial_focus_on_the_detector(tmp_path):
    design = load_design(tiny_design(tmp_path))  # window sensor at (50, 40), 50 mm box
    x, y = np.linspace(0, 100, 101), np.linspace(0, 80, 81)
    radii = focused_radii(design, 8)
    z = focused_sections(design, x, y, radii, 1.0)
    assert z.min() >= 1.0 and z.max() <= 50.0
    s = detector_centre(design)
    for R, zi in zip(radii, z):
        if R / 2 <= 50.0:
            assert zi[40, 50] == pytest.approx(s[2] + R / 2)  # the vertex, R/2 above the sensor
            # near the axis it is the paraboloid focused on the sensor, f = R/2
            X, Y = np.meshgrid(x, y)
            rho2 = (X - 50) ** 2 + (Y - 40) ** 2
            near = rho2 < (0.15 * R) ** 2
            parab = R / 2 - rho2 / (2 * R)
            assert np.abs(zi - parab)[near].max() < 1e-3 * R


def test_focused_initial_population_beats_the_centred_one_on_the_antenna(tmp_path):
    from pipeline.ga.run import Problem
    from pipeline.trace.kernel import trace_population
    from pipeline.trace.scene import Scene

    design = load_design(tiny_design(tmp_path, optimizer="ga"))
    design = override_sections(design, ["surface.nx=32", "surface.ny=32", "surface.modes=0"])
    best = {}
    for initial in ("spheres", "focused"):
        d = override_sections(design, [f"ga.initial='{initial}'"])
        problem = Problem.from_design(d)
        res = trace_population(Scene.from_design(d), problem.x, problem.y,
                               problem.heights(problem.initial_genes(12)), 2000, 7)
        best[initial] = res.efficiency.max()
    assert best["focused"] > 3 * best["spheres"]
