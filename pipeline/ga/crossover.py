"""Recombination: the one-point blend crossover of Toledo et al. 2014 (paper, Sec. 3).

For parents ``m`` and ``d`` of N genes, a point ``alpha`` (uniform in
``0..N-1``) and ``beta`` uniform in [0, 1]::

    child1 = m[:alpha] + [m_a - beta (m_a - d_a)] + d[alpha+1:]
    child2 = d[:alpha] + [d_a + beta (m_a - d_a)] + m[alpha+1:]

Outside alpha the two children hold exactly the parents' genes; at alpha
both lie between the parents (and sum to ``m_a + d_a``).
"""

from __future__ import annotations

import numpy as np


def blend_crossover(m: np.ndarray, d: np.ndarray, alpha: int, beta: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The two children of parents ``m, d`` ``(N,)`` for a given alpha and beta."""
    m = np.asarray(m, dtype=np.float64)
    d = np.asarray(d, dtype=np.float64)
    if m.shape != d.shape or m.ndim != 1:
        raise ValueError(f"expected two parents of shape (N,), got {m.shape} and {d.shape}")
    c1 = np.concatenate([m[:alpha], [m[alpha] - beta * (m[alpha] - d[alpha])], d[alpha + 1:]])
    c2 = np.concatenate([d[:alpha], [d[alpha] + beta * (m[alpha] - d[alpha])], m[alpha + 1:]])
    return c1, c2


def toledo_crossover(parents_a: np.ndarray, parents_b: np.ndarray,
                     rng: np.random.Generator) -> np.ndarray:
    """Children of each pair: ``(n, N)`` and ``(n, N)`` parents -> ``(2n, N)``.

    Row ``2k`` and ``2k+1`` are the two children of pair ``k``.
    """
    a = np.asarray(parents_a, dtype=np.float64)
    b = np.asarray(parents_b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"expected parents of shape (n, N), got {a.shape} and {b.shape}")
    n, genes = a.shape
    out = np.empty((2 * n, genes))
    for k in range(n):
        alpha = int(rng.integers(genes))
        beta = float(rng.random())
        out[2 * k], out[2 * k + 1] = blend_crossover(a[k], b[k], alpha, beta)
    return out
