"""Triangulating heightfields: the tracers' convention, surfaces and closed slabs.

Convention (shared with the tracers): cell (i, j) between x[i..i+1] and
y[j..j+1] is split along the diagonal from (x[i], y[j]) to (x[i+1], y[j+1]).
Vertex (i, j) has index ``j * nx + i``; ``z[j, i]`` is its height.
"""

from __future__ import annotations

import numpy as np

from pipeline.surface_io import Heightfield


def grid_faces(nx: int, ny: int, up: bool = True) -> np.ndarray:
    """Triangles of an nx x ny grid, (2 (nx-1)(ny-1), 3) int64.

    `up` orients them counter-clockwise seen from +z (normals up); otherwise
    normals point down.  Each cell gives (lower, upper) = ((i,j),(i+1,j),(i+1,j+1))
    and ((i,j),(i+1,j+1),(i,j+1)).
    """
    i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1))
    v00 = (j * nx + i).ravel()
    v10, v11, v01 = v00 + 1, v00 + nx + 1, v00 + nx
    tris = np.stack([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)], 1).reshape(-1, 3)
    return tris if up else tris[:, ::-1].copy()


def grid_vertices(x, y, z) -> np.ndarray:
    """(nx * ny, 3) float64 vertices of z (ny, nx) over x (nx,), y (ny,)."""
    X, Y = np.meshgrid(np.asarray(x, np.float64), np.asarray(y, np.float64))
    return np.column_stack([X.ravel(), Y.ravel(), np.asarray(z, np.float64).ravel()])


def heightfield_to_mesh(hf: Heightfield, facing: str = "down"):
    """The heightfield as an open trimesh surface in the box frame.

    Parameters
    ----------
    hf : Heightfield
    facing : "down" (the optical face, normals -z, the default) or "up"
    """
    import trimesh

    nx, ny = hf.x.size, hf.y.size
    return trimesh.Trimesh(grid_vertices(hf.x, hf.y, hf.z), grid_faces(nx, ny, up=(facing == "up")),
                           process=False)


def boundary_loop(nx: int, ny: int) -> np.ndarray:
    """Grid vertex indices around the boundary, counter-clockwise seen from +z."""
    bottom = np.arange(nx)                                  # j = 0, i up
    right = (np.arange(1, ny) * nx) + nx - 1                # i = nx-1, j up
    top = (ny - 1) * nx + np.arange(nx - 2, -1, -1)         # j = ny-1, i down
    left = np.arange(ny - 2, 0, -1) * nx                    # i = 0, j down
    return np.concatenate([bottom, right, top, left])


def slab(x, y, z_bottom, z_top) -> tuple[np.ndarray, np.ndarray]:
    """A closed solid between two heightfields over one grid.

    Parameters
    ----------
    x : (nx,) float, mm
    y : (ny,) float, mm
    z_bottom, z_top : (ny, nx) float, mm, with z_top > z_bottom everywhere

    Returns
    -------
    vertices : (2 nx ny, 3) float64
    faces : (m, 3) int64, outward oriented
    """
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    nx, ny = x.size, y.size
    n = nx * ny
    vb = grid_vertices(x, y, z_bottom)
    vt = grid_vertices(x, y, z_top)
    bottom = grid_faces(nx, ny, up=False)
    top = grid_faces(nx, ny, up=True) + n
    loop = boundary_loop(nx, ny)
    a, b = loop, np.roll(loop, -1)
    sides = np.concatenate([np.stack([a, b, b + n], 1), np.stack([a, b + n, a + n], 1)])
    return np.vstack([vb, vt]), np.vstack([bottom, top, sides])


def refine_axis(nodes, factor: int) -> np.ndarray:
    """Split each interval of `nodes` into `factor` equal parts (keeps the nodes)."""
    nodes = np.asarray(nodes, np.float64)
    if factor <= 1:
        return nodes.copy()
    t = np.arange(factor) / factor
    inner = nodes[:-1, None] + np.diff(nodes)[:, None] * t[None, :]
    return np.append(inner.ravel(), nodes[-1])


#: Barycentric sample points per triangle for the chord-error estimate.
_BARY = np.array([[1 / 3, 1 / 3, 1 / 3], [0.5, 0.5, 0], [0, 0.5, 0.5], [0.5, 0, 0.5],
                  [2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]])


def chord_error(f, x, y, z) -> float:
    """Largest |f - mesh| at sample points inside every triangle, mm.

    f : callable f(x, y) -> z, the surface meshed; z (ny, nx) its node values.
    """
    v = grid_vertices(x, y, z)
    tris = v[grid_faces(len(x), len(y))]                     # (m, 3, 3)
    pts = np.einsum("kc,mcd->mkd", _BARY, tris).reshape(-1, 3)
    return float(np.abs(f(pts[:, 0], pts[:, 1]) - pts[:, 2]).max())
