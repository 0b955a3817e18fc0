"""The part as a manifold3d solid: (Above ∩ Keep) − Holes (see `features`).

Each piece is a closed mesh checked on entry; every boolean result is checked
again (`solid_checks.check_manifold`), so a failure names the step.
"""

from __future__ import annotations

import numpy as np

from pipeline.geometry.features import Layout, hole_polygon_radius
from pipeline.geometry.heightmesh import slab, surface_slab
from pipeline.geometry.solid_checks import check_manifold


def to_manifold(vertices: np.ndarray, faces: np.ndarray, label: str):
    """A manifold3d.Manifold from float (n, 3) vertices and int (m, 3) faces (checked)."""
    import manifold3d as mf

    mesh = mf.Mesh64(vert_properties=np.ascontiguousarray(vertices, dtype=np.float64),
                     tri_verts=np.ascontiguousarray(faces, dtype=np.uint64))
    return check_manifold(mf.Manifold(mesh), label, one_body=False)


def box(x0, x1, y0, y1, z0, z1):
    import manifold3d as mf

    return mf.Manifold.cube([x1 - x0, y1 - y0, z1 - z0]).translate([x0, y0, z0])


def build_solid(layout: Layout, face, back=None, back_grid=None, z_lo: float | None = None):
    """The reflector as a manifold3d.Manifold, box frame, mm.

    Parameters
    ----------
    layout : Layout
    face : FaceMesh-like (``vertices (n, 3)``, ``faces (m, 3)`` counter-clockwise from +z)
        The meshed optical face over the whole box opening, before the clip
        planes: the union with the region above z = H and the intersection
        with z >= z_lo cut it exactly where the spline crosses them.
    back : callable f(x, y) -> z, mm, or None
        The offset back (shell) sampled on `back_grid`; None for a flat back.
    back_grid : (xb (nbx,), yb (nby,)) nodes over the opening shrunk by lip_width / 2
    z_lo : float, mm, or None: the lowest the optical face may go (the clip below)
    """
    import manifold3d as mf

    L = layout
    fv = np.asarray(face.vertices, np.float64)
    z_big = max(L.z_top, float(fv[:, 2].max())) + 1.0
    v, f = surface_slab(fv[:, :2], fv[:, 2], face.faces, z_big)
    above = to_manifold(v, f, "optical column") + box(
        L.outline[0] - 1, L.outline[1] + 1, L.outline[2] - 1, L.outline[3] + 1, L.flange_bottom, z_big + 1)
    if z_lo is not None and fv[:, 2].min() < z_lo:
        above = above ^ box(L.outline[0] - 2, L.outline[1] + 2, L.outline[2] - 2, L.outline[3] + 2,
                            z_lo, z_big + 2)
    above = check_manifold(above, "region above the optical face and the wall tops", one_body=False)

    if L.back == "flat":
        keep = box(*L.outline, L.z_low - 1, L.z_top)
    else:
        rim = box(*L.outline, L.z_low - 2, L.flange_top) - box(
            *L.inset(L.lip_width), L.z_low - 3, L.flange_top + 1)
        rim = check_manifold(rim, "flange and lip outline", genus=1, one_body=False)
        xb, yb = back_grid
        zb = back.grid(xb, yb) if hasattr(back, "grid") else back(*np.meshgrid(xb, yb))
        v, f = slab(xb, yb, np.full_like(zb, L.z_low - 1), zb)
        keep = rim + to_manifold(v, f, "offset back")
    keep = check_manifold(keep, "region below the back", one_body=False)

    part = check_manifold(above ^ keep, "part before holes", genus=0)
    if L.holes:
        r = hole_polygon_radius(L.hole_diameter, L.hole_segments)
        h = L.flange_top - L.flange_bottom + 2.0
        cyl = [mf.Manifold.cylinder(h, r, r, L.hole_segments).translate([hx, hy, L.flange_bottom - 1.0])
               for hx, hy in L.holes]
        part = part - mf.Manifold.batch_boolean(cyl, mf.OpType.Add)
    return check_manifold(part, "part", genus=len(L.holes))


def inset_grid(nodes, lo: float, hi: float) -> np.ndarray:
    """`nodes` strictly inside (lo, hi), with lo and hi added (a grid for the back)."""
    nodes = np.asarray(nodes, np.float64)
    inner = nodes[(nodes > lo + 1e-6) & (nodes < hi - 1e-6)]
    return np.concatenate([[lo], inner, [hi]])


def to_trimesh(part):
    """The manifold as a trimesh.Trimesh (float64 vertices)."""
    import trimesh

    m = part.to_mesh64()
    v = np.asarray(m.vert_properties, dtype=np.float64)[:, :3]
    return trimesh.Trimesh(v, np.asarray(m.tri_verts, dtype=np.int64), process=False)
