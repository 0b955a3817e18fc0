"""Mating (Kubat 2017): survivors choose partners with probability proportional to fitness.

Each survivor in turn, best first (cycling when more pairs are needed),
picks a partner among the other survivors; a partner's chance is
proportional to its fitness, so a weak survivor still gets chosen
sometimes.  All-zero fitness falls back to uniform choice.
"""

from __future__ import annotations

import numpy as np


def partner_probabilities(fitness: np.ndarray, chooser: int) -> np.ndarray:
    """Probability of each survivor being `chooser`'s partner, ``(n,)`` (0 for itself)."""
    w = np.clip(np.asarray(fitness, dtype=np.float64), 0.0, None).copy()
    w[chooser] = 0.0
    if w.sum() <= 0.0:
        w = np.ones_like(w)
        w[chooser] = 0.0
    return w / w.sum()


def fitness_proportional_pairs(fitness: np.ndarray, n_pairs: int,
                               rng: np.random.Generator) -> np.ndarray:
    """Pairs of survivor positions, ``(n_pairs, 2)`` int: (chooser, partner).

    Parameters
    ----------
    fitness : (n,) float
        The survivors' fitness, best first (positions, not population indices).
    n_pairs : int
    rng : numpy Generator
    """
    fitness = np.asarray(fitness, dtype=np.float64)
    n = fitness.size
    if n < 2:
        raise ValueError(f"expected at least 2 survivors to mate, got {n}")
    pairs = np.empty((n_pairs, 2), dtype=np.intp)
    for k in range(n_pairs):
        chooser = k % n
        pairs[k] = chooser, rng.choice(n, p=partner_probabilities(fitness, chooser))
    return pairs
