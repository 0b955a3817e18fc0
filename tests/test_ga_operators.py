"""Each GA operator on its own: crossover, mating, truncation, mutation, sign test."""

from collections import Counter

import numpy as np
import pytest

from pipeline.ga import crossover, mating, mutation, selection, sign_test

from helpers import benchmark_module


def test_blend_crossover_swaps_tails_and_blends_alpha():
    m = np.arange(10.0)
    d = 100.0 + np.arange(10.0)
    c1, c2 = crossover.blend_crossover(m, d, alpha=4, beta=0.25)
    np.testing.assert_array_equal(c1[:4], m[:4])
    np.testing.assert_array_equal(c1[5:], d[5:])
    np.testing.assert_array_equal(c2[:4], d[:4])
    np.testing.assert_array_equal(c2[5:], m[5:])
    assert c1[4] == pytest.approx(m[4] - 0.25 * (m[4] - d[4]))
    assert c2[4] == pytest.approx(d[4] + 0.25 * (m[4] - d[4]))


def test_toledo_crossover_keeps_gene_multiset_outside_alpha_and_blend_between_parents():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(50, 12))
    b = rng.normal(size=(50, 12))
    kids = crossover.toledo_crossover(a, b, rng)
    assert kids.shape == (100, 12)
    for k in range(50):
        c1, c2 = kids[2 * k], kids[2 * k + 1]
        # exactly one position differs from both parents' gene pair: alpha
        pair = np.stack([a[k], b[k]])
        blended = [i for i in range(12) if not (
            sorted((c1[i], c2[i])) == sorted(pair[:, i].tolist()))]
        assert len(blended) <= 1
        for i in range(12):
            if i in blended:
                lo, hi = sorted(pair[:, i])
                assert lo - 1e-12 <= c1[i] <= hi + 1e-12 and lo - 1e-12 <= c2[i] <= hi + 1e-12
                assert c1[i] + c2[i] == pytest.approx(a[k, i] + b[k, i])
            else:  # the multiset {c1_i, c2_i} is the parents' {m_i, d_i}
                assert Counter((c1[i], c2[i])) == Counter((a[k, i], b[k, i]))


def test_toledo_crossover_is_deterministic_for_a_seed():
    a, b = np.zeros((5, 8)), np.ones((5, 8))
    k1 = crossover.toledo_crossover(a, b, np.random.default_rng(7))
    k2 = crossover.toledo_crossover(a, b, np.random.default_rng(7))
    np.testing.assert_array_equal(k1, k2)


def test_mating_partner_frequencies_follow_fitness():
    fitness = np.array([0.4, 0.3, 0.2, 0.1])
    rng = np.random.default_rng(0)
    pairs = mating.fitness_proportional_pairs(fitness, 40000, rng)
    assert np.all(pairs[:, 0] != pairs[:, 1])
    # choosers cycle through the survivors, best first
    np.testing.assert_array_equal(pairs[:8, 0], [0, 1, 2, 3, 0, 1, 2, 3])
    for chooser in range(4):
        partners = pairs[pairs[:, 0] == chooser, 1]
        expected = mating.partner_probabilities(fitness, chooser)
        observed = np.bincount(partners, minlength=4) / partners.size
        np.testing.assert_allclose(observed, expected, atol=0.015)
    assert mating.partner_probabilities(fitness, 0)[1] == pytest.approx(0.3 / 0.6)


def test_mating_zero_fitness_is_uniform():
    p = mating.partner_probabilities(np.zeros(4), 2)
    np.testing.assert_allclose(p, [1 / 3, 1 / 3, 0, 1 / 3])


def test_truncation_keeps_the_top_fraction():
    order = np.array([5, 2, 9, 0, 1, 3, 4, 6, 7, 8])
    np.testing.assert_array_equal(selection.truncation(order, 0.3), [5, 2, 9])
    np.testing.assert_array_equal(selection.truncation(order, 1.0), order)
    assert selection.truncation(order, 0.01).size == 2  # always a pair to mate
    assert selection.survivors_count(200, 0.3) == 60


def test_mutation_rate_and_bound():
    rng = np.random.default_rng(1)
    genes = np.zeros((200, 100))
    out = mutation.uniform_mutation(genes, 0.1, 0.5, rng)
    assert np.all(genes == 0)  # input untouched
    changed = out != 0
    assert changed.mean() == pytest.approx(0.1, abs=0.01)
    assert np.abs(out).max() <= 0.5
    assert np.all(mutation.uniform_mutation(genes, 0.0, 0.5, rng) == 0)


def test_sign_statistic_on_known_distributions():
    a = np.array([3.0, 2.0, 5.0, 1.0])
    b = np.array([1.0, 2.0, 4.0, 2.0])
    assert sign_test.sign_statistic(a, b) == pytest.approx((1 + 0 + 1 - 1) / 4)
    rng = np.random.default_rng(2)
    x = rng.normal(0.0, 1.0, 4000)
    assert abs(sign_test.sign_statistic(x + 0.0, rng.normal(0.0, 1.0, 4000))) < 4.5 / np.sqrt(4000)  # 4.5 sigma
    # a shift of 1 sigma of the difference: P(Z > 0) = Phi(1/sqrt2)... T = 2 P - 1
    y = rng.normal(0.0, 1.0, 4000)
    t = sign_test.sign_statistic(x + np.sqrt(2.0), y)
    assert t == pytest.approx(2 * 0.8413 - 1, abs=0.04)
    assert sign_test.sign_p_value(np.ones(10), np.zeros(10)) == pytest.approx(2 / 1024)
    assert sign_test.sign_p_value(a, a) == 1.0


def test_rank_uses_paired_signs_over_means():
    # individual 0 has the higher mean (one lucky batch) but loses 4 of 5 pairs
    samples = np.array([[0.9, 0.1, 0.1, 0.1, 0.1],
                        [0.2, 0.2, 0.2, 0.2, 0.2],
                        [0.0, 0.0, 0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(sign_test.rank(samples), [1, 0, 2])
    ties = np.array([[0.5, 0.5], [0.5, 0.5], [0.7, 0.7]])
    np.testing.assert_array_equal(sign_test.rank(ties), [2, 0, 1])


def test_per_gene_mutation_size_decays_with_frequency():
    levels = np.array([0, 1, 1, 3])
    np.testing.assert_allclose(mutation.per_gene_size(1.0, levels, 0.0), 1.0)
    np.testing.assert_allclose(mutation.per_gene_size(1.0, levels, 2.0), [1, 0.25, 0.25, 1 / 16])
    rng = np.random.default_rng(0)
    out = mutation.uniform_mutation(np.zeros((500, 4)), 1.0, [1.0, 0.5, 0.5, 0.1], rng)
    np.testing.assert_array_less(np.abs(out).max(axis=0), [1.0, 0.5, 0.5, 0.1])
    assert np.abs(out[:, 3]).max() > 0.09


@pytest.mark.parametrize("size", [0.5, [1.0, 0.5, 0.25, 0.1]])
def test_mutation_steps_are_rng_uniforms_draw_for_draw(size):
    # The steps are formed without rng.uniform's broadcasting path; a run's
    # bytes depend on them being its numbers exactly, in its order of draws.
    first_form = benchmark_module("ga_step_overhead").rng_uniform_mutation
    genes = np.random.default_rng(3).normal(size=(300, 4))
    out = mutation.uniform_mutation(genes, 0.3, size, np.random.default_rng(7))
    assert out.tobytes() == first_form(genes, 0.3, size, np.random.default_rng(7)).tobytes()
