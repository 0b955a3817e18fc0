"""The optical face of an exported part, read back from its mesh, against the fabrication limits.

The optimiser holds its candidates to `geometry.max_slope` and
`geometry.min_radius` on its grid (`pipeline.ga.fabrication`), so its
parts are within them.  A surface from elsewhere is smoothed by the
geometry stage only to its departure bounds (and to `max_slope` at the
walls), so its part may be steeper or tighter than the limits say a
printer or a ball-end mill can make.  These functions measure that on the
part itself: the face is the lowest hit of a vertical ray up through the
window, the same on any part, whoever made it.
"""

from __future__ import annotations

import numpy as np

from pipeline.surface_io import Heightfield

#: A sampled node this close to a clip plane (the floor, the box top) is on it:
#: the float32 mesh returns a node of the plane a few micrometres off it.
ON_PLANE_MM = 1e-3


def optical_face(mesh, width: float, depth: float, nx: int, ny: int | None = None) -> Heightfield:
    """The part's optical face on an `nx` x `ny` grid over the window (box frame, mm).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The part (box frame).

    Raises
    ------
    ValueError
        A ray up through the window misses the part.
    """
    ny = nx if ny is None else ny
    x, y = np.linspace(0.0, width, nx), np.linspace(0.0, depth, ny)
    return Heightfield(x, y, heights_up(mesh, x, y, inset=1e-4 * max(width, depth), start=-1.0))


def heights_up(mesh, x: np.ndarray, y: np.ndarray, inset: float, start: float) -> np.ndarray:
    """(ny, nx) heights (mm) of the lowest hits of vertical rays up from z = `start` at the nodes.

    Nodes on the grid's edges (the walls) are moved `inset` inside: a ray
    exactly on a wall plane may slip past the part's edge.

    Raises
    ------
    ValueError
        A ray up through the window misses the part.
    """
    from pipeline.verify.rays import PartRays

    X, Y = np.meshgrid(x, y)
    origins = np.column_stack([np.clip(X.ravel(), x[0] + inset, x[-1] - inset),
                               np.clip(Y.ravel(), y[0] + inset, y[-1] - inset), np.full(X.size, start)])
    with PartRays(mesh) as rays:
        t, _ = rays.cast(origins, np.tile([0.0, 0.0, 1.0], (X.size, 1)))
    if not np.isfinite(t).all():
        raise ValueError(f"{int(np.sum(~np.isfinite(t)))} of {t.size} rays up through the window miss the part")
    return (start + t).reshape(X.shape)


def face_limits(design, face: Heightfield) -> dict:
    """The face's steepest slope (degrees), tightest radius (mm) and `FabricationLimits.violation` (0: within).

    Measured as the optimiser measures its own candidates, on the face's
    grid, with nodes on a clip plane left out of the curvature: there the
    part is cut by the plane, an edge the geometry stage makes exactly.  The
    planes are the box top and the face's lowest height (the geometry stage
    clips at the surface's minimum; for the optimiser's surfaces that is the
    floor, where they touch it).
    """
    from pipeline.ga.fabrication import FabricationLimits
    from pipeline.geometry.limits import max_curvature, max_slope

    limits = FabricationLimits.from_design(design, face.x, face.y)
    z = np.asarray(face.z, dtype=np.float64)
    low = float(z.min())
    z = np.where(z < low + ON_PLANE_MM, low, np.where(z > limits.height - ON_PLANE_MM, limits.height, z))[None]
    k = float(max_curvature(z, face.x, face.y, low, limits.height)[0])
    return {"max_slope_deg": float(np.degrees(np.arctan(max_slope(z, face.x, face.y)[0]))),
            "min_radius_mm": 1.0 / k if k > 0 else None,       # None: no curvature at all
            "violation": float(limits.violation(z, low)[0])}


def limits_record(design, face: Heightfield) -> dict:
    """`face_limits` with the limits themselves and a verdict-free `within_limits`, for a report."""
    g = design.geometry
    record = {"max_slope_limit_deg": g.max_slope, "min_radius_limit_mm": g.min_radius,
              "grid": [int(face.x.size), int(face.y.size)]} | face_limits(design, face)
    record["within_limits"] = record["violation"] == 0.0
    return record
