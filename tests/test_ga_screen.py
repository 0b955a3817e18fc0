"""Screened GA generations (`[ga] screen`, pipeline/ga/screen.py).

Every individual is traced on the first share of the generation's photons;
the carried elites and challenger and the best of the rest by that
screening on all of them.  What must hold: the finalists' samples are
exactly an unscreened generation's, the others' exactly its first photons',
the carried rows are always finalists, the GA never compares two
individuals on different photons, and the run spends the photons it says.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pipeline.design import load_design
from pipeline.ga import history, screen, sign_test
from pipeline.ga.algorithm import GeneticAlgorithm
from pipeline.ga.evaluate import LocalEvaluator
from pipeline.ga.run import fingerprint, optimize
from pipeline.ga.settings import grid_axes
from pipeline.trace.scene import Scene

from ga_helpers import run_files, tiny_design


class CountingEvaluator(LocalEvaluator):
    """The real local evaluator, counting the rows and the photons each it traces per call."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.calls = []

    def detected(self, zs, seed, photons, scene=None, first=0):
        self.calls.append((int(np.shape(zs)[0]), int(photons) - int(first)))
        return super().detected(zs, seed, photons, scene, first)


def _ga_design(tmp_path, **ga):
    design = load_design(tiny_design(tmp_path, kind="isotropic", face="x0", population=20,
                                     generations=4, photons=400))
    return design.replace(ga=dataclasses.replace(design.ga, optimizer="ga", **ga))


def _evaluator(design, cls=LocalEvaluator):
    x, y = grid_axes(design)
    return cls(Scene.from_design(design), x, y, design.ga.photons, design.ga.batches)


def _population(design, n, seed=3):
    """`n` random heightfields of the design's grid, well inside the box."""
    x, y = grid_axes(design)
    rng = np.random.default_rng(seed)
    h = design.box.height
    return rng.uniform(0.6 * h, h, size=(n, y.size, x.size))


def test_finalists_are_the_carried_rows_and_the_top_of_the_screening():
    rng = np.random.default_rng(0)
    screening = rng.uniform(0.0, 0.1, size=(12, 5))
    screening[3] += 1.0           # clearly the best of the uncarried rows
    screening[7] += 0.5           # clearly second
    screening[0] -= 1.0           # a carried row ranks last and is traced in full all the same
    full = screen.finalists(screening, carried=2, count=2)
    assert np.flatnonzero(full).tolist() == [0, 1, 3, 7]
    rest = np.arange(2, 12)
    top = rest[sign_test.rank(screening[rest])][:2]
    assert set(top) == {3, 7}


def test_finalist_count_is_a_share_of_the_population_and_at_least_one():
    assert screen.finalist_count(200, 0.05) == 10
    assert screen.finalist_count(20, 0.05) == 1
    assert screen.finalist_count(30, 0.1) == 3


def test_screened_samples_are_the_unscreened_ones_on_their_photons(tmp_path):
    design = _ga_design(tmp_path)
    zs = _population(design, 9)
    ev = _evaluator(design, CountingEvaluator)
    seed, photons, first = 1234, 400, 100
    whole = ev.samples(zs, seed, photons)
    head = ev.samples(zs, seed, first)
    ev.calls.clear()
    samples, full = screen.screened_samples(ev, zs, seed, photons, first, carried=2, count=3)
    assert full[:2].all() and full.sum() == 5
    np.testing.assert_array_equal(samples[full], whole[full])      # all photons, bit for bit
    np.testing.assert_array_equal(samples[~full], head[~full])     # the screening's first photons
    # the finalists' first photons are the screening's: traced once
    assert ev.calls == [(9, first), (5, photons - first)]
    # the finalists beyond the carried rows are the screening's best of the rest
    expected = screen.finalists(head, 2, 3)
    np.testing.assert_array_equal(full, expected)


def test_a_screened_tell_ranks_the_finalists_first_each_on_its_own_photons():
    rng = np.random.default_rng(1)
    genes = rng.normal(size=(8, 4))
    settings = _settings()
    ga = GeneticAlgorithm(genes, settings, 0.1, np.random.default_rng(2))
    samples = rng.uniform(0.0, 0.1, size=(8, 5))
    samples[6] += 5.0              # a screened row that is far better: still ranks after the finalists
    full = np.zeros(8, dtype=bool)
    full[[1, 4]] = True
    ga.tell(samples, full=full)
    # the elites (the first two places of the order) are the two finalists, best first
    elites = ga.genes[:2]
    expected = [1, 4] if sign_test.rank(samples[[1, 4]])[0] == 0 else [4, 1]
    np.testing.assert_array_equal(elites, genes[expected])


def test_a_screened_tell_refuses_a_carried_row_without_full_samples():
    genes = np.random.default_rng(1).normal(size=(8, 4))
    ga = GeneticAlgorithm(genes, _settings(), 0.1, np.random.default_rng(2))
    ga.tell(np.random.default_rng(3).uniform(size=(8, 5)))       # now 2 elites and a challenger
    assert ga.carried() == 3
    full = np.zeros(8, dtype=bool)
    full[:2] = True                                             # the challenger (row 2) left out
    with pytest.raises(ValueError, match="carried"):
        ga.tell(np.random.default_rng(4).uniform(size=(8, 5)), full=full)


def _settings():
    from pipeline.ga.settings import GASettings

    return GASettings(optimizer="ga", population=8, generations=3, batches=5, elites=2)


def test_a_screened_run_traces_its_share_and_the_finalists_and_is_reproducible(tmp_path):
    design = _ga_design(tmp_path, screen=0.25, finalists=0.1)
    ev = _evaluator(design, CountingEvaluator)
    optimize(design, tmp_path / "a", evaluator=ev)
    P, N = design.ga.population, design.ga.photons
    G = design.ga.generations
    # generation 0, which fills the elites, on every photon; then each generation the whole
    # population on a quarter of them and the 2 elites, the challenger and 2 finalists on the
    # other three quarters
    assert ev.calls[0] == (P, N)
    loop = ev.calls[1:1 + 2 * G]
    assert loop[0::2] == [(P, N // 4)] * G
    assert loop[1::2] == [(5, N - N // 4)] * G
    optimize(design, tmp_path / "b")
    assert run_files(tmp_path / "a") == run_files(tmp_path / "b")


def test_screening_changes_the_run_and_the_paper_setting_keeps_it(tmp_path):
    """screen = 1 is the unscreened GA bit for bit; a share below 1 is another run."""
    plain = _ga_design(tmp_path, screen=1.0)
    optimize(plain, tmp_path / "plain")
    optimize(plain.replace(ga=dataclasses.replace(plain.ga, screen=1.0, finalists=0.3)),
             tmp_path / "one")
    plain_files, one_files = run_files(tmp_path / "plain"), run_files(tmp_path / "one")
    for name in ("surface.npz", "initial.npz"):    # surface.json records the settings as well
        assert plain_files[name] == one_files[name]
    optimize(plain.replace(ga=dataclasses.replace(plain.ga, screen=0.25)), tmp_path / "screened")
    plain_means = [r["mean"] for r in history.read(tmp_path / "plain" / history.NAME)]
    screened_means = [r["mean"] for r in history.read(tmp_path / "screened" / history.NAME)]
    assert plain_means[0] == screened_means[0]      # generation 0 is traced in full either way
    assert plain_means[1:] != screened_means[1:]


def test_an_unscreened_fingerprint_does_not_name_the_screen(tmp_path):
    """So a checkpoint written before screening existed resumes with `screen = 1`."""
    plain = _ga_design(tmp_path, screen=1.0)
    assert "screen" not in fingerprint(plain)["ga"]
    screened = plain.replace(ga=dataclasses.replace(plain.ga, screen=0.5))
    assert fingerprint(screened)["ga"]["screen"] == 0.5
    # the portfolio does not screen, whatever the setting says
    folio = plain.replace(ga=dataclasses.replace(plain.ga, optimizer="portfolio", screen=0.5))
    assert "screen" not in fingerprint(folio)["ga"]


def test_the_screening_is_rounded_up_to_whole_batches():
    """Any share is accepted: the screening holds the same M batches as the full trace."""
    from pipeline.ga.settings import GASettings

    def first(**kw):
        return GASettings(optimizer="ga", **kw).screen_photons()

    assert first(photons=2000, batches=10, screen=0.1) == 200          # the default
    assert first(photons=2000, batches=10, screen=0.33) == 660
    assert first(photons=400, batches=5, screen=0.33) == 135           # 132 -> 27 a batch
    assert first(photons=400, batches=5, screen=0.001) == 5            # at least one a batch
    assert first(photons=400, batches=5, screen=0.99) == 400           # all: not screened
    assert not GASettings(optimizer="ga", photons=400, batches=5, screen=0.99).screened()
    assert GASettings(optimizer="ga", photons=400, batches=5, screen=0.33).screened()
    assert not GASettings(optimizer="cmaes", screen=0.1).screened()


def test_the_ga_screens_by_default_and_one_setting_gives_the_paper(tmp_path):
    """`--optimizer ga` alone screens (0.1 of the photons); `--set ga.screen=1` is the paper's GA."""
    from pipeline.cli.main import main

    path = tiny_design(tmp_path, optimizer="ga", population=20, generations=2, photons=400)
    design = load_design(path)
    assert design.ga.screen == 0.1 and design.ga.screen_photons() == 40
    ev = _evaluator(design, CountingEvaluator)
    optimize(design, tmp_path / "default", evaluator=ev)
    P, N = design.ga.population, design.ga.photons
    assert ev.calls[:5] == [(P, N), (P, N // 10), (4, N - N // 10), (P, N // 10), (4, N - N // 10)]
    paper = design.replace(ga=dataclasses.replace(design.ga, screen=1.0))
    ev = _evaluator(paper, CountingEvaluator)
    optimize(paper, tmp_path / "paper", evaluator=ev)
    assert ev.calls[:3] == [(P, N)] * 3
    # from the command line, an uneven share is rounded up and runs
    code = main(["optimize", str(path), "--out", str(tmp_path / "o"), "--set", "ga.screen=0.33",
                 "--quiet"])
    assert code == 0 and (tmp_path / "o" / "surface.npz").is_file()


def test_a_screened_run_resumed_after_a_crash_is_bit_identical(tmp_path):
    """The screening is stateless: the carried rows come from the checkpointed GA."""
    design = _ga_design(tmp_path, screen=0.25)
    optimize(design, tmp_path / "ref")

    class Boom(Exception):
        pass

    def crash(record, seconds):
        if record.generation == 2:
            raise Boom

    with pytest.raises(Boom):
        optimize(design, tmp_path / "run", on_generation=crash)
    optimize(design, tmp_path / "run", resume=True)
    assert run_files(tmp_path / "ref") == run_files(tmp_path / "run")


@pytest.mark.parametrize("first, traced", [(100, 300), (40, 360), (135, 400)])
def test_known_samples_are_not_traced_again_and_change_nothing(tmp_path, first, traced):
    """`samples(..., known=(first, head))`: only the photons after `first` are traced, the head's
    counts go to the batches that hold them, and the samples are the whole request's to the bit.
    A head whose batches straddle the request's (135 photons in 5 batches of 27, against 80) is
    traced again, whole."""
    design = _ga_design(tmp_path)
    assert design.ga.batches == 5
    zs = _population(design, 6, seed=5)
    ev = _evaluator(design, CountingEvaluator)
    whole = ev.samples(zs, 99, 400)
    head = ev.samples(zs, 99, first)
    ev.calls.clear()
    got = ev.samples(zs, 99, 400, known=(first, head))
    assert got.tobytes() == whole.tobytes()
    assert ev.calls == [(6, traced)]


def test_the_robust_objective_takes_known_samples_part_by_part(tmp_path):
    """Batch m is part m on its own stream: a shorter request's batch m is that part's first
    photons, so only the rest of each part is traced, and the samples are the whole request's."""
    from pipeline.ga.robust import RobustEvaluator, as_built_scene
    from pipeline.tolerance.settings import ToleranceSettings

    design = _ga_design(tmp_path).replace(tolerance=ToleranceSettings())
    x, y = grid_axes(design)
    inner = CountingEvaluator(as_built_scene(design, Scene.from_design(design)), x, y, 80, 1)
    ev = RobustEvaluator(design, inner, 5)          # what make_robust_evaluator builds, counting
    zs = _population(design, 4, seed=6)
    whole = ev.samples(zs, 7, 400)
    head = ev.samples(zs, 7, 100)
    ev.inner.calls.clear()
    got = ev.samples(zs, 7, 400, known=(100, head))
    assert got.tobytes() == whole.tobytes()
    assert ev.inner.calls == [(4, 80 - 20)] * 5          # each of the 5 parts: 20 known, 60 traced
