"""A heightfield as a triangle mesh, with the kernel's triangulation.

Cell (i, j) is split along the diagonal from (x[i], y[j]) to (x[i+1], y[j+1])
exactly as in `pipeline.trace.kernel`, so both engines trace the same surface.
"""

from __future__ import annotations

import numpy as np

from pipeline.surface_io import Heightfield


def heightfield_triangles(hf: Heightfield) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (ny*nx, 3) and faces (2*(nx-1)*(ny-1), 3) of the heightfield surface.

    Faces are wound so their normals point down (-z), the optical side.
    """
    x = np.asarray(hf.x, dtype=np.float64)
    y = np.asarray(hf.y, dtype=np.float64)
    z = np.asarray(hf.z, dtype=np.float64)
    nx, ny = x.size, y.size
    X, Y = np.meshgrid(x, y)
    vertices = np.column_stack([X.ravel(), Y.ravel(), z.ravel()])
    j, i = np.mgrid[0:ny - 1, 0:nx - 1]
    v00 = (j * nx + i).ravel()
    v10 = v00 + 1
    v01 = v00 + nx
    v11 = v01 + 1
    # Triangle 0: (i,j), (i+1,j), (i+1,j+1); triangle 1: (i,j), (i+1,j+1), (i,j+1).
    # Listed clockwise seen from above, so the normals face down.
    t0 = np.column_stack([v00, v11, v10])
    t1 = np.column_stack([v00, v01, v11])
    faces = np.stack([t0, t1], axis=1).reshape(-1, 3)
    return vertices, faces


def heightfield_mesh(hf: Heightfield):
    """The heightfield surface as a `trimesh.Trimesh` (open surface, normals down)."""
    import trimesh

    vertices, faces = heightfield_triangles(hf)
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
