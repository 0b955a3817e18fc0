"""Screened evaluation of a GA generation: every individual on a share of the photons first.

A generation of the GA spends its photons on two decisions.  Survival
(`selection.truncation`) keeps the best third as the mating pool, and
mating is then nearly uniform among them (fitness-proportional on
efficiencies that differ by a few percent).  Once generation 0 has filled
them, the elites change only through the challenger: the best child,
carried into the next generation and tested there against the weakest
elite (`algorithm`).  So the photons that decide the result are the
carried rows' (elites and challenger: pooled fitness and the displacement
test) and the best children's (which of them becomes the challenger).  The rest of the population is only sorted into or out of the
mating pool, and on a converged population that sorting is mostly noise at
the full photon count too (docs/benchmarks.md, "ga_generation").
Generation 0, where every individual competes for an elite place, is not
screened (`pipeline.ga.run`): on 400 photons the best initial sphere can
rank below the top ten, and the run then starts from a worse one.

`screened_samples` therefore traces every individual on the first
``screen * photons`` photons of the generation's stream, then the carried
rows and the best ``finalists * P`` of the others, by the sign-test ranking
of that screening, on the rest of the ``photons``.  Both traces use the
generation's one seed, so the screening's photons are the first photons of
the full request: its counts are added to what the rest gives
(`Evaluator.samples`' ``known``), and a finalist's full samples are exactly
what an unscreened generation would have given it.  Every comparison the GA
makes is between samples on the same photons.  The GA ranks the finalists
on their full samples ahead of the rest on their screening
(`GeneticAlgorithm.tell`'s ``full``), which keeps the screening's own order
at the boundary, since the finalists are the top of it.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.ga import sign_test


def finalist_count(population: int, share: float) -> int:
    """How many uncarried individuals a generation traces on all its photons (at least 1)."""
    return max(1, math.ceil(share * population))


def finalists(screening: np.ndarray, carried: int, count: int) -> np.ndarray:
    """Rows traced on all photons: the first `carried` rows and the best `count` of the rest.

    Parameters
    ----------
    screening : (P, M) float
        Fitness on the screening photons' M batches.
    carried : int
        Rows ``0 .. carried-1`` are the elites and the challenger carried from
        the last generation: always traced in full.
    count : int
        Others to trace in full, best first by `sign_test.rank` of `screening`.

    Returns
    -------
    full : (P,) bool
    """
    screening = np.asarray(screening, dtype=np.float64)
    full = np.zeros(screening.shape[0], dtype=bool)
    full[:carried] = True
    rest = np.arange(carried, screening.shape[0])
    if rest.size:
        order = rest[sign_test.rank(screening[rest])]
        full[order[:count]] = True
    return full


def screened_samples(evaluator, heights: np.ndarray, seed: int, photons: int, screen_photons: int,
                     carried: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Fitness samples ``(P, M)`` of a generation traced with screening.

    Returns
    -------
    samples : (P, M) float
        The finalists' on all `photons`, the others' on the first `screen_photons`.
    full : (P,) bool
        Which rows hold samples on all `photons`.
    """
    heights = np.ascontiguousarray(heights, dtype=np.float64)
    samples = evaluator.samples(heights, seed, screen_photons)
    full = finalists(samples, carried, count)
    samples[full] = evaluator.samples(heights[full], seed, photons, known=(screen_photons, samples[full]))
    return samples, full
