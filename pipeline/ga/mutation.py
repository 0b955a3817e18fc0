"""Mutation (paper, Sec. 3): each gene mutates with a fixed probability by a bounded amount.

A mutating gene moves by ``u * size`` with ``u`` uniform in [-1, 1]; `size`
(the largest mutation, set a priori) is in the genes' units, mm: one number,
or one per gene (`per_gene_size`: smaller for finer modes).
"""

from __future__ import annotations

import numpy as np

from pipeline import libm


def per_gene_size(size: float, levels: np.ndarray, decay: float) -> np.ndarray:
    """Largest mutation per gene: ``size / (1 + level)^decay`` (decay 0: the paper's one size).

    ``levels`` ``(N,)`` is each gene's frequency level, ``max(|ky|, kx)``.
    """
    return float(size) / libm.power(1.0 + np.asarray(levels, dtype=np.float64), float(decay))


def uniform_mutation(genes: np.ndarray, rate: float, size,
                     rng: np.random.Generator) -> np.ndarray:
    """Mutated copy of ``genes`` ``(n, N)``; the input is not modified.

    ``size`` is a float or ``(N,)`` per-gene bounds.
    """
    genes = np.asarray(genes, dtype=np.float64)
    size = np.broadcast_to(np.asarray(size, dtype=np.float64), genes.shape)
    hit = rng.random(genes.shape) < rate
    u = rng.random(genes.shape)[hit]
    # rng.uniform(-size, size) where a gene mutates, draw for draw and bit for bit
    # (numpy forms low + (high - low) * u), without its broadcasting path and only
    # at the hits: a paper population in 12-20 ms against 17-25
    # (benchmarks/ga_step_overhead.py)
    bound = size[hit]
    out = genes.copy()
    out[hit] += -bound + (bound - -bound) * u
    return out
