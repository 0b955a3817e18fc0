"""The heightfield as the kernel reads it: planes, cell and block bounds, lookups.

Pure numpy preparation done once per surface, before tracing; the numba
bounce loop in `pipeline.trace.kernel` only indexes these arrays.
"""

from __future__ import annotations

import numpy as np

from pipeline.surface_io import Heightfield


def heightfield_planes(x: np.ndarray, y: np.ndarray, z: np.ndarray):
    """Per-cell triangle planes and z-ranges of a heightfield.

    Parameters
    ----------
    x : (nx,) float, mm
    y : (ny,) float, mm
    z : (..., ny, nx) float, mm

    Returns
    -------
    planes : (..., ny-1, nx-1, 2, 4) float64
        (a, b, c, 1 / sqrt(a^2 + b^2 + 1)) of ``z = a x + b y + c`` for
        triangles 0 and 1 of each cell; the last entry normalises the
        downward normal (a, b, -1).
    cell_min, cell_max : (..., ny-1, nx-1) float64
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    z00 = z[..., :-1, :-1]
    z10 = z[..., :-1, 1:]   # x + 1
    z01 = z[..., 1:, :-1]   # y + 1
    z11 = z[..., 1:, 1:]
    hx = np.diff(x)[None, :]
    hy = np.diff(y)[:, None]
    xi = x[:-1][None, :]
    yj = y[:-1][:, None]
    planes = np.empty(z00.shape + (2, 4))
    for k, (a, b) in enumerate((((z10 - z00) / hx, (z11 - z10) / hy),
                                ((z11 - z01) / hx, (z01 - z00) / hy))):
        planes[..., k, 0] = a
        planes[..., k, 1] = b
        planes[..., k, 2] = z00 - a * xi - b * yj
        planes[..., k, 3] = 1.0 / np.sqrt(a * a + b * b + 1.0)
    corners = np.stack([z00, z10, z01, z11])
    return (np.ascontiguousarray(planes), np.ascontiguousarray(corners.min(axis=0)),
            np.ascontiguousarray(corners.max(axis=0)))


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
    starts_y = np.arange(0, cell_min.shape[-2], BLOCK_CELLS)
    starts_x = np.arange(0, cell_min.shape[-1], BLOCK_CELLS)
    bmin = np.minimum.reduceat(np.minimum.reduceat(cell_min, starts_y, axis=-2), starts_x, axis=-1)
    bmax = np.maximum.reduceat(np.maximum.reduceat(cell_max, starts_y, axis=-2), starts_x, axis=-1)
    return np.ascontiguousarray(bmin), np.ascontiguousarray(bmax)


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
