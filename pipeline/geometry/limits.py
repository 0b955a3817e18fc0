"""What a printer or a mill can make of a heightfield: its steepest slope and tightest curve.

Measured on the grid by finite differences, for a batch of grids at once.
The optimiser scores its candidates with them (`pipeline.ga.fabrication`),
and the geometry stage uses them to tell a surface that is already smooth
enough to build (fit it exactly) from a rough one (smooth it).  Nodes on a
clip plane (the floor, the box top) or a lower bound are left out of the
curvature: there the part is cut by a plane, an edge the geometry stage
makes exactly, not a curve it must follow.  Lengths in mm.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


def max_slope(z: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Largest |dz/dx| or |dz/dy| between neighbouring nodes of each grid ``(P, ny, nx)``, ``(P,)``."""
    z, x, y = _stack(z, x, y)
    out = np.zeros(len(z))
    _fill_max_slope(z, x, y, out)
    return out


def max_curvature(z: np.ndarray, x: np.ndarray, y: np.ndarray, lower, upper: float) -> np.ndarray:
    """Largest normal curvature along x and y of each grid ``(P, ny, nx)``, 1/mm.

    Second differences at interior nodes whose three-node stencil lies
    strictly between `lower` (a height, ``(ny, nx)`` heights, or one height
    per grid as ``(P, 1, 1)``) and `upper`.
    """
    z, x, y = _stack(z, x, y)
    free = np.ascontiguousarray((z > np.asarray(lower) + 1e-9) & (z < upper - 1e-9))
    out = np.zeros(len(z))
    _fill_max_curvature(z, x, y, free, out)
    return out


def _stack(z, x, y):
    z = np.asarray(z, dtype=np.float64)
    if z.ndim == 2:
        z = z[None]
    return (np.ascontiguousarray(z), np.ascontiguousarray(x, dtype=np.float64),
            np.ascontiguousarray(y, dtype=np.float64))


# The optimiser measures every candidate (a population per step): as numpy
# expressions these two took about a tenth of a wall-sensor design's
# default run (`python benchmarks/optimize_profile.py`, docs/benchmarks.md).
# Loops, one grid per core, with numpy's arithmetic operation for operation
# (no fastmath; tests/test_prepare_loops.py).

@njit(cache=True, parallel=True)
def _fill_max_slope(z, x, y, out):
    n, ny, nx = z.shape
    for p in prange(n):
        m = 0.0
        for j in range(ny):
            for i in range(nx - 1):
                m = max(m, abs((z[p, j, i + 1] - z[p, j, i]) / (x[i + 1] - x[i])))
        for j in range(ny - 1):
            hy = y[j + 1] - y[j]
            for i in range(nx):
                m = max(m, abs((z[p, j + 1, i] - z[p, j, i]) / hy))
        out[p] = m


@njit(cache=True, parallel=True)
def _fill_max_curvature(z, x, y, free, out):
    n, ny, nx = z.shape
    for p in prange(n):
        m = 0.0
        for j in range(ny):
            for i in range(1, nx - 1):
                if free[p, j, i - 1] and free[p, j, i] and free[p, j, i + 1]:
                    m = _curvature(z[p, j, i - 1], z[p, j, i], z[p, j, i + 1],
                                   x[i] - x[i - 1], x[i + 1] - x[i], m)
        for j in range(1, ny - 1):
            h0 = y[j] - y[j - 1]
            h1 = y[j + 1] - y[j]
            for i in range(nx):
                if free[p, j - 1, i] and free[p, j, i] and free[p, j + 1, i]:
                    m = _curvature(z[p, j - 1, i], z[p, j, i], z[p, j + 1, i], h0, h1, m)
        out[p] = m


@njit(cache=True, inline="always")
def _curvature(z0, z1, z2, h0, h1, m):
    """max(m, |z''| / (1 + z'^2)^1.5) on three nodes spaced h0, h1.

    The curvature is at most |z''| (its divisor is >= 1, in floating point
    too), so the power, most of the cost, is skipped where |z''| <= m: the
    maximum is the same to the bit.
    """
    second = abs(2.0 * ((z2 - z1) / h1 - (z1 - z0) / h0) / (h1 + h0))
    if second <= m:
        return m
    first = (z2 - z0) / (h1 + h0)
    return max(m, second / (1.0 + first * first) ** 1.5)
