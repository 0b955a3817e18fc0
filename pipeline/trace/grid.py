"""The heightfield as the kernel reads it: planes, cell and block bounds, lookups.

Preparation done once per surface, before tracing; the numba bounce loop in
`pipeline.trace.kernel` only indexes these arrays.  The planes and block
bounds are numba loops too: the optimiser prepares every candidate it
traces, and as numpy expressions that took a seventh of a run.
"""

from __future__ import annotations

import threading

import numpy as np
from numba import njit, prange

from pipeline.surface_io import Heightfield


class PlaneScratch(threading.local):
    """Output arrays of `heightfield_planes`, kept by each thread for its next call.

    A population's planes take 64 bytes a cell: 51 MB for 200 heightfields of
    64 x 64 nodes.  Fresh arrays that size are handed over by the system page
    by page as they are first written, which can cost more than the filling
    itself, every generation (for that population 7.6-12.7 ms fresh against
    5.7-6.1 ms refilled, three runs of `python benchmarks/ga_step_overhead.py`).  So `trace_population`, which drops the
    planes once traced, fills these instead.  What `heightfield_planes`
    returns with a scratch is valid until the same thread's next call with it.
    """

    def __init__(self):
        self.arrays = None

    def take(self, n: int, cells: tuple[int, int]):
        """(planes, cell_min, cell_max) for `n` heightfields of `cells` = (ny-1, nx-1)."""
        held = self.arrays
        if held is None or held[0].shape[0] < n or held[0].shape[1:3] != cells:
            held = self.arrays = (np.empty((n,) + cells + (2, 4)), np.empty((n,) + cells),
                                  np.empty((n,) + cells))
        return tuple(a[:n] for a in held)


def heightfield_planes(x: np.ndarray, y: np.ndarray, z: np.ndarray,
                       scratch: PlaneScratch | None = None):
    """Per-cell triangle planes and z-ranges of a heightfield.

    Parameters
    ----------
    x : (nx,) float, mm
    y : (ny,) float, mm
    z : (..., ny, nx) float, mm
    scratch : PlaneScratch, optional
        Fill its arrays rather than new ones (valid until its next use).

    Returns
    -------
    planes : (..., ny-1, nx-1, 2, 4) float64
        (a, b, c, 1 / sqrt(a^2 + b^2 + 1)) of ``z = a x + b y + c`` for
        triangles 0 and 1 of each cell; the last entry normalises the
        downward normal (a, b, -1).
    cell_min, cell_max : (..., ny-1, nx-1) float64
    """
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    lead, (ny, nx) = z.shape[:-2], z.shape[-2:]
    flat = np.ascontiguousarray(z.reshape((-1, ny, nx)))
    n = flat.shape[0]
    if scratch is None:
        planes = np.empty((n, ny - 1, nx - 1, 2, 4))
        cmin = np.empty((n, ny - 1, nx - 1))
        cmax = np.empty((n, ny - 1, nx - 1))
    else:
        planes, cmin, cmax = scratch.take(n, (ny - 1, nx - 1))
    if n and ny > 1 and nx > 1:
        _fill_planes(x, y, flat, planes, cmin, cmax)
    cells = (ny - 1, nx - 1)
    return (planes.reshape(lead + cells + (2, 4)), cmin.reshape(lead + cells),
            cmax.reshape(lead + cells))


@njit(cache=True, parallel=True)
def _fill_planes(x, y, z, planes, cmin, cmax):
    """`heightfield_planes` of a (P, ny, nx) stack, row by row on every core.

    The optimiser prepares every candidate it traces: as numpy expressions,
    with their temporaries, this took about a seventh of a wall-sensor
    design's default run (`python benchmarks/optimize_profile.py`,
    docs/benchmarks.md).  The arithmetic is numpy's, operation for operation
    (no fastmath), so the planes are the same to the bit
    (tests/test_prepare_loops.py).
    """
    n, ny, nx = z.shape
    rows = ny - 1
    for r in prange(n * rows):
        p = r // rows
        j = r - p * rows
        hy = y[j + 1] - y[j]
        yj = y[j]
        for i in range(nx - 1):
            hx = x[i + 1] - x[i]
            xi = x[i]
            z00 = z[p, j, i]
            z10 = z[p, j, i + 1]   # x + 1
            z01 = z[p, j + 1, i]   # y + 1
            z11 = z[p, j + 1, i + 1]
            cell = planes[p, j, i]
            _set_plane(cell[0], (z10 - z00) / hx, (z11 - z10) / hy, z00, xi, yj)
            _set_plane(cell[1], (z11 - z01) / hx, (z01 - z00) / hy, z00, xi, yj)
            cmin[p, j, i] = min(min(z00, z10), min(z01, z11))
            cmax[p, j, i] = max(max(z00, z10), max(z01, z11))


@njit(cache=True, inline="always")
def _set_plane(out, a, b, z00, xi, yj):
    """(a, b, c, 1 / sqrt(a^2 + b^2 + 1)) of the plane of slopes a, b through (xi, yj, z00)."""
    out[0] = a
    out[1] = b
    out[2] = z00 - a * xi - b * yj
    out[3] = 1.0 / np.sqrt(a * a + b * b + 1.0)


#: Cells per side of the coarse blocks the search skips over.
BLOCK_CELLS = 8


def block_bounds(cell_min: np.ndarray, cell_max: np.ndarray):
    """Min and max height of each BLOCK_CELLS x BLOCK_CELLS block of cells.

    Parameters
    ----------
    cell_min, cell_max : (..., ny-1, nx-1)

    Returns
    -------
    block_min, block_max : (..., nby, nbx) with nbx = ceil((nx-1) / BLOCK_CELLS)
    """
    cell_min = np.asarray(cell_min, dtype=np.float64)
    lead, (cy, cx) = cell_min.shape[:-2], cell_min.shape[-2:]
    nby, nbx = -(-cy // BLOCK_CELLS), -(-cx // BLOCK_CELLS)
    lo = np.ascontiguousarray(cell_min.reshape((-1, cy, cx)))
    hi = np.ascontiguousarray(np.asarray(cell_max, dtype=np.float64).reshape((-1, cy, cx)))
    bmin = np.empty((lo.shape[0], nby, nbx))
    bmax = np.empty((lo.shape[0], nby, nbx))
    _fill_blocks(lo, hi, bmin, bmax)
    return bmin.reshape(lead + (nby, nbx)), bmax.reshape(lead + (nby, nbx))


@njit(cache=True)
def _fill_blocks(cmin, cmax, bmin, bmax):
    """`block_bounds` of a (P, cy, cx) stack: one pass over the cells."""
    n, cy, cx = cmin.shape
    bmin[:] = np.inf
    bmax[:] = -np.inf
    for p in range(n):
        for j in range(cy):
            bj = j // BLOCK_CELLS
            for i in range(cx):
                bi = i // BLOCK_CELLS
                bmin[p, bj, bi] = min(bmin[p, bj, bi], cmin[p, j, i])
                bmax[p, bj, bi] = max(bmax[p, bj, bi], cmax[p, j, i])


def block_widths(nodes: np.ndarray) -> np.ndarray:
    """Width (mm) of each coarse block along one axis."""
    edges = np.append(np.arange(0, nodes.size - 1, BLOCK_CELLS), nodes.size - 1)
    return np.ascontiguousarray(np.diff(nodes[edges]))


def cell_lookup(nodes: np.ndarray) -> np.ndarray:
    """A bucket table that finds a point's interval without a binary search.

    Bucket b covers ``[nodes[0] + b * w, nodes[0] + (b + 1) * w)`` with
    ``w = span / (4 * intervals)``; it stores the interval holding the bucket's
    start, so `_locate` steps forward at most a few intervals (exactly zero or
    one on a uniform grid).  Binary search costs ~50 ns here from branch
    mispredictions; this costs a few.
    """
    nodes = np.asarray(nodes, dtype=np.float64)
    n_buckets = 4 * (nodes.size - 1)
    starts = nodes[0] + (nodes[-1] - nodes[0]) * np.arange(n_buckets) / n_buckets
    idx = np.searchsorted(nodes, starts, side="right") - 1
    return np.clip(idx, 0, nodes.size - 2).astype(np.int64)


def grid_arrays(x, y) -> tuple:
    """The grid arrays every kernel entry takes: (xs, ys, lx, ly, wx, wy, bwx, bwy)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    return (x, y, cell_lookup(x), cell_lookup(y), np.diff(x), np.diff(y),
            block_widths(x), block_widths(y))


def prepare(hf: Heightfield):
    """Grid arrays, planes, cell bounds and z-range of one heightfield."""
    grid = grid_arrays(hf.x, hf.y)
    z = np.ascontiguousarray(hf.z, dtype=np.float64)
    if z.shape != (grid[1].size, grid[0].size):
        raise ValueError(f"expected z of shape (ny, nx) = ({grid[1].size}, {grid[0].size}), "
                         f"got {z.shape}")
    planes, cmin, cmax = heightfield_planes(grid[0], grid[1], z)
    return grid + (planes, cmin, cmax) + block_bounds(cmin, cmax) + (float(z.min()), float(z.max()))
