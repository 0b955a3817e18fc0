"""Survival: truncation selection (paper, Sec. 3): the top fraction survives."""

from __future__ import annotations

import math

import numpy as np


def survivors_count(population: int, fraction: float) -> int:
    """How many survive: ``ceil(fraction * population)``, at least 2 (a pair to mate)."""
    return int(min(population, max(2, math.ceil(fraction * population - 1e-9))))


def truncation(order: np.ndarray, fraction: float) -> np.ndarray:
    """The survivors: the first ``survivors_count`` indices of `order` (best first)."""
    order = np.asarray(order, dtype=np.intp)
    return order[:survivors_count(order.size, fraction)].copy()
