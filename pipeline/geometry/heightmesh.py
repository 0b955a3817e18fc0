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


# -- adaptive meshing of the optical face ---------------------------------------

def cell_chord_errors(surface, x, y, cells, factor: int) -> np.ndarray:
    """Largest chord error in each of `cells` split uniformly by `factor`, mm: (k,).

    surface : SmoothSurface-like (``raw(x, y)`` the meshed node heights,
        ``clip(z)`` what the solid's booleans do, ``__call__`` = clip(raw)).
    cells : (k, 2) int (i, j) base cells of the grid x (nx,), y (ny,).
    The error is |clip(PL) - f| at 7 points per triangle of the tracers'
    diagonal split of every sub-cell.
    """
    cells = np.asarray(cells, np.int64).reshape(-1, 2)
    if not len(cells):
        return np.zeros(0)
    t = np.arange(factor + 1) / factor
    i, j = cells[:, 0], cells[:, 1]
    xs = x[i, None] + np.diff(x)[i, None] * t[None, :]            # (k, f+1)
    ys = y[j, None] + np.diff(y)[j, None] * t[None, :]
    X = np.broadcast_to(xs[:, None, :], (len(cells), factor + 1, factor + 1))
    Y = np.broadcast_to(ys[:, :, None], (len(cells), factor + 1, factor + 1))
    Z = surface.raw(X, Y)                                          # (k, f+1 [y], f+1 [x])
    P = np.stack([X, Y, Z], -1)
    v00, v10 = P[:, :-1, :-1], P[:, :-1, 1:]
    v01, v11 = P[:, 1:, :-1], P[:, 1:, 1:]
    tris = np.stack([np.stack([v00, v10, v11], -2), np.stack([v00, v11, v01], -2)], 3)
    pts = np.einsum("sc,...cd->...sd", _BARY, tris)                 # (k, f, f, 2, 7, 3)
    err = np.abs(surface(pts[..., 0], pts[..., 1]) - surface.clip(pts[..., 2]))
    return err.reshape(len(cells), -1).max(axis=1)


#: Where a clip plane creases the face inside a triangle, the chord error peaks on the
#: crease, wherever the plane cuts the triangle, and the 7 points can miss it by a quarter
#: of the tolerance (a zoo part's valley on the floor: 0.0508 mm between points that read
#: under 0.04).  Such triangles are sampled on the barycentric lattice of this many steps
#: per side instead (45 points).
CREASE_STEPS = 8
_BARY_CREASE = np.array([[i, j, CREASE_STEPS - i - j] for i in range(CREASE_STEPS + 1)
                         for j in range(CREASE_STEPS + 1 - i)], dtype=np.float64) / CREASE_STEPS


def triangle_chord_errors(surface, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """|clip(PL) - f| at 7 points per triangle (45 where a clip plane may crease it), mm: (m,)."""
    tris = vertices[faces]
    pts = np.einsum("kc,mcd->mkd", _BARY, tris)
    raw = surface.raw(pts[..., 0], pts[..., 1])
    err = np.abs(surface.clip(raw) - surface.clip(pts[..., 2])).max(axis=1)
    # creased: the spline reaches a clip plane at a sample point or a vertex
    lo, hi = surface.z_lo, surface.z_hi
    creased = (((raw <= lo) | (raw >= hi)).any(axis=1)
               | ((tris[..., 2] <= lo) | (tris[..., 2] >= hi)).any(axis=1))
    if creased.any():
        dense = np.einsum("kc,mcd->mkd", _BARY_CREASE, tris[creased])
        err[creased] = np.maximum(err[creased], np.abs(
            surface(dense[..., 0], dense[..., 1]) - surface.clip(dense[..., 2])).max(axis=1))
    return err


def adaptive_triangulation(nx: int, ny: int, factors: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """A conforming triangulation of the grid with cell (i, j) split `factors[j, i]` times.

    factors : (ny - 1, nx - 1) int, powers of two.  Sub-cells with no finer
    neighbour are split along the tracers' diagonal; a sub-cell that borders
    a finer cell takes its neighbour's nodes on that edge and is fanned from
    its centre, so no node hangs.

    Returns
    -------
    lattice : (n, 2) int64 (I, J) node indices on the grid refined by fmax
    faces : (m, 3) int64 into lattice, counter-clockwise seen from +z
    fmax : int, the largest factor
    """
    factors = np.asarray(factors, np.int64)
    fmax = int(factors.max())
    NX = (nx - 1) * fmax + 1
    pad = np.zeros((ny + 1, nx + 1), np.int64)          # neighbour factors; 0 outside the grid
    pad[1:-1, 1:-1] = factors
    out = []
    fans = []
    for f in np.unique(factors):
        f = int(f)
        s = fmax // f
        jj, ii = np.nonzero(factors == f)
        a, b = np.meshgrid(np.arange(f), np.arange(f))
        I0 = (ii[:, None] * fmax + a.ravel()[None, :] * s).ravel()
        J0 = (jj[:, None] * fmax + b.ravel()[None, :] * s).ravel()
        A = np.broadcast_to(a.ravel()[None, :], (len(ii), f * f)).ravel()
        Bb = np.broadcast_to(b.ravel()[None, :], (len(ii), f * f)).ravel()
        ci = np.repeat(ii, f * f)
        cj = np.repeat(jj, f * f)
        # neighbour factor on each side, where the sub-cell touches that side
        left = np.where(A == 0, pad[cj + 1, ci], 0)
        right = np.where(A == f - 1, pad[cj + 1, ci + 2], 0)
        down = np.where(Bb == 0, pad[cj, ci + 1], 0)
        up = np.where(Bb == f - 1, pad[cj + 2, ci + 1], 0)
        finer = (left > f) | (right > f) | (down > f) | (up > f)
        reg = ~finer
        v00 = J0[reg] * NX + I0[reg]
        v10, v01, v11 = v00 + s, v00 + s * NX, v00 + s * NX + s
        out.append(np.stack([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)], 1).reshape(-1, 3))
        for k in np.nonzero(finer)[0]:
            steps = [s // max(1, n // f) if n > f else s for n in (down[k], right[k], up[k], left[k])]
            fans.append((int(I0[k]), int(J0[k]), s, steps))
    for I0, J0, s, (sd, sr, su, sl) in fans:
        ring = ([(I0 + d, J0) for d in range(0, s, sd)] + [(I0 + s, J0 + d) for d in range(0, s, sr)]
                + [(I0 + s - d, J0 + s) for d in range(0, s, su)] + [(I0, J0 + s - d) for d in range(0, s, sl)])
        ring = np.array([J * NX + I for I, J in ring], np.int64)
        c = (J0 + s // 2) * NX + I0 + s // 2
        out.append(np.column_stack([np.full(len(ring), c), ring, np.roll(ring, -1)]))
    faces = np.vstack(out)
    used, inv = np.unique(faces, return_inverse=True)
    lattice = np.column_stack([used % NX, used // NX])
    return lattice, inv.reshape(-1, 3), fmax


def surface_slab(vertices2d: np.ndarray, z_bottom: np.ndarray, faces: np.ndarray, z_top: float):
    """A closed solid between a triangulated height function and the plane z_top.

    vertices2d : (n, 2) float, mm; z_bottom : (n,) float, mm (< z_top)
    faces : (m, 3) int, counter-clockwise seen from +z, covering a simply
        connected domain.

    Returns vertices (2 n, 3) float64 and outward faces (k, 3) int64.
    """
    v2 = np.asarray(vertices2d, np.float64)
    faces = np.asarray(faces, np.int64)
    n = len(v2)
    vb = np.column_stack([v2, np.asarray(z_bottom, np.float64)])
    vt = np.column_stack([v2, np.full(n, float(z_top))])
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = e[:, 0] * n + e[:, 1]
    rev = e[:, 1] * n + e[:, 0]
    boundary = e[~np.isin(key, rev)]                    # directed counter-clockwise around the domain
    a, b = boundary[:, 0], boundary[:, 1]
    sides = np.concatenate([np.stack([a, b, b + n], 1), np.stack([a, b + n, a + n], 1)])
    return np.vstack([vb, vt]), np.vstack([faces[:, ::-1], faces + n, sides])
