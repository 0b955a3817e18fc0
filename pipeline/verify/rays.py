"""Ray casting against a part for the printability checks (Embree, float32).

A thin wrapper over `pipeline.trace.mesh.MeshScene`: nearest hit, face id
and the face's outward normal, so each check is a few array operations.
"""

from __future__ import annotations

import numpy as np

#: Start offset of a ray cast from a point on the surface, mm.  Embree works
#: in float32 (~1e-5 mm at 100 mm); 1e-3 mm keeps the ray off its own face.
RAY_EPS_MM = 1e-3


class PartRays:
    """Nearest-hit queries on one triangle mesh (box or print frame, mm).

    Parameters
    ----------
    mesh : trimesh.Trimesh
    """

    def __init__(self, mesh):
        from pipeline.trace.mesh import MeshScene

        self.mesh = mesh
        self._scene = MeshScene(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64))
        self.normals = self._scene.normals

    def cast(self, origins, directions):
        """First hit of each ray.

        Parameters
        ----------
        origins, directions : (n, 3) float, mm and unit vectors

        Returns
        -------
        t : (n,) float64, mm, inf for a miss
        face : (n,) int64, -1 for a miss
        """
        origins = np.asanyarray(origins, dtype=np.float64).reshape(-1, 3)
        directions = np.asanyarray(directions, dtype=np.float64).reshape(-1, 3)
        if len(origins) == 0:
            return np.empty(0), np.empty(0, dtype=np.int64)
        return self._scene.intersect(origins, directions)

    def close(self) -> None:
        self._scene.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
