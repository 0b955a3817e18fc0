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


def max_slope(z: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Largest |dz/dx| or |dz/dy| between neighbouring nodes of each grid ``(P, ny, nx)``, ``(P,)``."""
    z = np.asarray(z, dtype=np.float64)
    if z.ndim == 2:
        z = z[None]
    n = len(z)
    gx = np.abs(np.diff(z, axis=2) / np.diff(x)).reshape(n, -1)
    gy = np.abs(np.diff(z, axis=1) / np.diff(y)[:, None]).reshape(n, -1)
    out = np.zeros(n)
    if gx.shape[1]:
        out = np.maximum(out, gx.max(axis=1))
    if gy.shape[1]:
        out = np.maximum(out, gy.max(axis=1))
    return out


def max_curvature(z: np.ndarray, x: np.ndarray, y: np.ndarray, lower, upper: float) -> np.ndarray:
    """Largest normal curvature along x and y of each grid ``(P, ny, nx)``, 1/mm.

    Second differences at interior nodes whose three-node stencil lies
    strictly between `lower` (a height or ``(ny, nx)`` heights) and `upper`.
    """
    z = np.asarray(z, dtype=np.float64)
    if z.ndim == 2:
        z = z[None]
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    free = (z > np.asarray(lower) + 1e-9) & (z < upper - 1e-9)
    hx, hy = np.diff(x), np.diff(y)
    n = len(z)
    out = np.zeros(n)
    if x.size >= 3:
        dxx = 2.0 * ((z[:, :, 2:] - z[:, :, 1:-1]) / hx[1:] - (z[:, :, 1:-1] - z[:, :, :-2]) / hx[:-1]) \
            / (hx[1:] + hx[:-1])
        dx = (z[:, :, 2:] - z[:, :, :-2]) / (hx[1:] + hx[:-1])
        kx = np.abs(dxx) / (1.0 + dx**2) ** 1.5
        okx = free[:, :, 2:] & free[:, :, 1:-1] & free[:, :, :-2]
        out = np.maximum(out, np.where(okx, kx, 0.0).reshape(n, -1).max(axis=1))
    if y.size >= 3:
        dyy = 2.0 * ((z[:, 2:] - z[:, 1:-1]) / hy[1:, None] - (z[:, 1:-1] - z[:, :-2]) / hy[:-1, None]) \
            / (hy[1:] + hy[:-1])[:, None]
        dy = (z[:, 2:] - z[:, :-2]) / (hy[1:] + hy[:-1])[:, None]
        ky = np.abs(dyy) / (1.0 + dy**2) ** 1.5
        oky = free[:, 2:] & free[:, 1:-1] & free[:, :-2]
        out = np.maximum(out, np.where(oky, ky, 0.0).reshape(n, -1).max(axis=1))
    return out
