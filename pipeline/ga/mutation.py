"""Mutation (paper, Sec. 3): each gene mutates with a fixed probability by a bounded amount.

A mutating gene moves by ``u * size`` with ``u`` uniform in [-1, 1]; `size`
(the largest mutation, set a priori) is in the genes' units, mm.
"""

from __future__ import annotations

import numpy as np


def uniform_mutation(genes: np.ndarray, rate: float, size: float,
                     rng: np.random.Generator) -> np.ndarray:
    """Mutated copy of ``genes`` ``(n, N)``; the input is not modified."""
    genes = np.asarray(genes, dtype=np.float64)
    hit = rng.random(genes.shape) < rate
    step = rng.uniform(-size, size, genes.shape)
    return np.where(hit, genes + step, genes)
