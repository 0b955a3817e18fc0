"""Validity checks at each boundary: a volume, watertight, one body, genus, walls.

Hard defects raise `CheckFailed` naming the step; measurements come back as
plain numbers for geometry.json.
"""

from __future__ import annotations

import logging

import numpy as np

from pipeline.errors import CheckFailed

log = logging.getLogger(__name__)

#: A thin wall is two faces closer than min_wall whose normals are within
#: ~37 degrees of opposite (cos 143 deg ~ -0.8, as pipeline.verify counts them).  Sharp edges, where a face
#: meets a neighbour at an angle, are not walls and are not counted.
OPPOSITE_COS = -0.8
#: Ray start offset inside the solid, mm (float32 in Embree: ~1e-5 mm at 100 mm).
RAY_EPS_MM = 1e-3


def check_manifold(m, label: str, genus: int | None = None, one_body: bool = True):
    """Raise CheckFailed unless `m` is one non-empty manifold solid (of this genus).

    one_body=False skips the body count (a decomposition, the costly part) for
    construction pieces that are one body by construction.
    """
    import manifold3d as mf

    status = m.status()
    if status != mf.Error.NoError:
        raise CheckFailed(f"geometry: {label}: not a manifold solid ({status.name})")
    if m.is_empty() or m.volume() <= 0:
        raise CheckFailed(f"geometry: {label}: empty, no volume")
    bodies = len(m.decompose()) if one_body else 1
    if bodies != 1:
        raise CheckFailed(f"geometry: {label}: {bodies} separate bodies, expected one")
    if genus is not None and m.genus() != genus:
        raise CheckFailed(f"geometry: {label}: genus {m.genus()}, expected {genus} (one per hole)")
    return m


def check_mesh(mesh, label: str, genus: int) -> dict:
    """Check a trimesh solid before it is written; return its measurements."""
    if not mesh.is_watertight:
        raise CheckFailed(f"geometry: {label}: not watertight")
    if not mesh.is_winding_consistent:
        raise CheckFailed(f"geometry: {label}: inconsistent face winding")
    volume = float(mesh.volume)
    if not volume > 0:
        raise CheckFailed(f"geometry: {label}: volume {volume:g} mm^3, not a solid")
    bodies = int(mesh.body_count)
    if bodies != 1:
        raise CheckFailed(f"geometry: {label}: {bodies} bodies, expected one")
    g = (2 - int(mesh.euler_number)) // 2
    if g != genus:
        raise CheckFailed(f"geometry: {label}: genus {g}, expected {genus} (one per hole)")
    return {"watertight": True, "bodies": bodies, "genus": g, "volume_mm3": volume,
            "area_mm2": float(mesh.area)}


def wall_thickness(mesh) -> np.ndarray:
    """Per-face wall thickness, mm: (m,) float, inf where no opposite face is hit.

    From each face centroid a ray goes inward (against the outward normal);
    the hit counts when the face hit is roughly opposite (`OPPOSITE_COS`).
    """
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    normals = np.asarray(mesh.face_normals, np.float64)
    origins = np.asarray(mesh.triangles_center, np.float64) - RAY_EPS_MM * normals
    ray = RayMeshIntersector(mesh)
    locs, idx_ray, idx_tri = ray.intersects_location(origins, -normals, multiple_hits=False)
    out = np.full(len(normals), np.inf)
    if len(idx_ray):
        dist = np.linalg.norm(locs - origins[idx_ray], axis=1) + RAY_EPS_MM
        opposite = np.einsum("ij,ij->i", normals[idx_ray], normals[idx_tri]) < OPPOSITE_COS
        out[idx_ray[opposite]] = dist[opposite]
    return out


def check_min_wall(mesh, min_wall: float, label: str) -> float:
    """Raise CheckFailed where a wall is thinner than min_wall; return the thinnest, mm."""
    t = wall_thickness(mesh)
    thinnest = float(t.min()) if np.isfinite(t).any() else float("inf")
    if thinnest < min_wall:
        k = int(np.argmin(t))
        c = mesh.triangles_center[k]
        raise CheckFailed(f"geometry: {label}: wall {thinnest:.3g} mm thick at "
                          f"({c[0]:.1f}, {c[1]:.1f}, {c[2]:.1f}) mm, below min_wall {min_wall:g} mm")
    return thinnest
