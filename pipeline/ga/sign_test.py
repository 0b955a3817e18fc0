"""The sign test for noisy fitness (paper, Sec. 3; Zhai 1996).

Each individual is evaluated on M photon batches; with common random numbers
the l-th batch of every individual of a generation uses the same photons, so
``Z_l = f_a^(l) - f_b^(l)`` are paired samples.  ``T = mean(sgn(Z_l))`` in
[-1, 1]: T > 0 says a is better.  `rank` orders a population best first with
T as the comparison and the mean fitness only to break ties (T = 0).
"""

from __future__ import annotations

import functools
import math

import numpy as np


def sign_statistic(a: np.ndarray, b: np.ndarray) -> float:
    """T = (1/M) sum sgn(a_l - b_l) for paired samples ``a, b`` of shape ``(M,)``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1 or a.size == 0:
        raise ValueError(f"expected two paired (M,) samples, got {a.shape} and {b.shape}")
    return float(np.mean(np.sign(a - b)))


def sign_p_value(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sided exact p-value of the sign test (ties dropped) for paired samples."""
    d = np.sign(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))
    n = int(np.count_nonzero(d))
    if n == 0:
        return 1.0
    k = int(min(np.sum(d > 0), np.sum(d < 0)))
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0 ** n
    return min(1.0, 2.0 * tail)


def sign_p_greater(a: np.ndarray, b: np.ndarray) -> float:
    """One-sided exact p-value of the sign test for "a is better than b" (ties dropped).

    ``P(K >= k)`` for ``K ~ Binomial(n, 1/2)``, with k the batches where a > b
    among the n non-tied ones; 1 when every pair ties.  With M = 10 batches
    and no ties, p < 0.05 needs a > b in at least 9 of them.
    """
    d = np.sign(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))
    n = int(np.count_nonzero(d))
    if n == 0:
        return 1.0
    k = int(np.sum(d > 0))
    return sum(math.comb(n, i) for i in range(k, n + 1)) / 2.0 ** n


def rank(samples: np.ndarray) -> np.ndarray:
    """Indices of a population, best first, by the sign test over paired samples.

    Parameters
    ----------
    samples : (P, M) float
        Fitness of each individual on each of the M common photon batches.

    Returns
    -------
    order : (P,) int
        ``a`` before ``b`` when T(a, b) > 0; when T = 0, the higher mean first,
        then the lower index (so the order is deterministic).
    """
    s = np.asarray(samples, dtype=np.float64)
    if s.ndim != 2:
        raise ValueError(f"expected samples of shape (P, M), got {s.shape}")
    means = s.mean(axis=1)

    def compare(i: int, j: int) -> int:
        t = float(np.mean(np.sign(s[i] - s[j])))
        if t != 0.0:
            return -1 if t > 0 else 1
        if means[i] != means[j]:
            return -1 if means[i] > means[j] else 1
        return -1 if i < j else (1 if i > j else 0)

    # Start from the order by mean so the (not always transitive) comparison
    # only reorders close individuals.
    start = sorted(range(s.shape[0]), key=lambda i: (-means[i], i))
    return np.array(sorted(start, key=functools.cmp_to_key(compare)), dtype=np.intp)
