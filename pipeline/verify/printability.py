"""Printability checks on an exported part: one function per check.

Each function takes the part (a `trimesh.Trimesh`, box frame, mm) and what it
needs, and returns one check as a plain dict::

    {"value": ..., "limit": ..., "pass": bool, "unit": "...", "rule": "...", ...}

with any extra measurements beside them.  A check that cannot be made (no
print copy next to the mesh, for example) returns ``"pass": None`` and a
``"skipped"`` reason; a skipped check is not a failure.  Nothing here raises
for a bad part: a defect is a failed check.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.verify.rays import RAY_EPS_MM, PartRays

#: Two faces form a wall when their normals are within ~37 degrees of
#: opposite (cos 143 deg = -0.8): a ray leaving one face inward that meets
#: such a face has crossed the material.  Faces meeting at an edge at an
#: angle are not walls (their thickness goes to zero at the edge by geometry).
OPPOSITE_COS = -0.8
#: A face of the print copy lies on the bed when all its vertices are this
#: close to the lowest point, mm.
BED_MM = 1e-2
#: Relative volume difference allowed between the part and the reference
#: volume (geometry.json) or the print copy (the STEP export's own check uses 1 %).
VOLUME_REL = 0.01
#: Horizontal rays cast from a hole's axis to measure it.
HOLE_RAYS = 96


def _check(value, limit, passed, unit: str, rule: str, **extra) -> dict:
    out = {"value": value, "limit": limit, "pass": None if passed is None else bool(passed),
           "unit": unit, "rule": rule}
    out.update(extra)
    return out


def skipped(reason: str, limit=None, unit: str = "") -> dict:
    """A check that could not be made (not a failure)."""
    return {"value": None, "limit": limit, "pass": None, "unit": unit, "rule": "", "skipped": reason}


def open_edges(mesh) -> int:
    """Edges not shared by exactly two faces (0 for a closed 2-manifold surface)."""
    edges = np.sort(np.asarray(mesh.edges, np.int64), axis=1)
    if len(edges) == 0:
        return 0
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return int(np.count_nonzero(counts != 2))


def check_watertight(mesh) -> dict:
    """Closed surface: every edge shared by exactly two faces, winding consistent."""
    bad = open_edges(mesh)
    winding = bool(mesh.is_winding_consistent)
    return _check(bad, 0, bad == 0 and winding, "edges",
                  "edges not shared by exactly two faces == limit, and consistent winding",
                  winding_consistent=winding)


def check_volume(mesh, reference_mm3: float | None = None, watertight: bool = True) -> dict:
    """Enclosed volume > 0, and within `VOLUME_REL` of the reference (geometry.json) when given."""
    volume = float(mesh.volume) if watertight else float("nan")
    if not watertight:
        return _check(None, reference_mm3, False, "mm^3", "a volume needs a closed surface",
                      note="not watertight: the volume is undefined")
    rel = None if reference_mm3 is None else volume / reference_mm3 - 1.0
    ok = volume > 0 and (rel is None or abs(rel) <= VOLUME_REL)
    return _check(volume, reference_mm3, ok, "mm^3",
                  f"value > 0 and within {100 * VOLUME_REL:g} % of limit (geometry.json's volume) when known",
                  relative_difference=rel)


def check_bodies(mesh) -> dict:
    """One connected body."""
    n = int(mesh.body_count)
    return _check(n, 1, n == 1, "bodies", "value == limit")


def genus_of(mesh) -> int:
    """Genus of a closed surface from its Euler characteristic: (2 - V + E - F) / 2 per body."""
    return (2 * int(mesh.body_count) - int(mesh.euler_number)) // 2


def check_genus(mesh, holes: int) -> dict:
    """Through-holes of the part: exactly one per mounting hole the design asks for."""
    g = genus_of(mesh)
    return _check(g, holes, g == holes, "through-holes",
                  "genus == limit (the design's mounting holes; an extra one is a hole through the part)")


def wall_thickness(rays: PartRays, mesh) -> tuple[np.ndarray, np.ndarray]:
    """Per-face wall thickness along the inward normal, mm.

    From each face centroid a ray goes into the material (against the outward
    normal); the distance counts when the face it meets is roughly opposite
    (`OPPOSITE_COS`).

    Returns
    -------
    thickness : (m,) float, mm, inf where no opposite face is met
    centres : (m, 3) float, mm
    """
    normals = rays.normals
    centres = np.asarray(mesh.triangles_center, np.float64)
    origins = centres - RAY_EPS_MM * normals
    t, hit = rays.cast(origins, -normals)
    out = np.full(len(centres), np.inf)
    ok = hit >= 0
    if ok.any():
        opposite = np.einsum("ij,ij->i", normals[ok], normals[hit[ok]]) < OPPOSITE_COS
        idx = np.flatnonzero(ok)[opposite]
        out[idx] = t[idx] + RAY_EPS_MM
    return out, centres


def check_min_wall(rays: PartRays, mesh, min_wall: float, optical: np.ndarray | None = None) -> dict:
    """Thinnest wall, by ray casting through the part from every face."""
    t, centres = wall_thickness(rays, mesh)
    if not np.isfinite(t).any():
        return _check(None, min_wall, False, "mm", "value >= limit",
                      note="no ray from a face met an opposite face: not a solid")
    k = int(np.argmin(t))
    thinnest = float(t[k])
    extra = {"at_mm": [round(float(c), 3) for c in centres[k]],
             "faces_below_limit": int(np.count_nonzero(t < min_wall))}
    if optical is not None and optical.any() and np.isfinite(t[optical]).any():
        extra["optical_face_min_mm"] = float(t[optical].min())
    return _check(thinnest, min_wall, thinnest >= min_wall, "mm", "value >= limit", **extra)


def optical_faces(mesh, width: float, depth: float, height: float, tol: float) -> np.ndarray:
    """(m,) bool: faces looking down (-z) inside the box below the wall tops: the optical face."""
    n = np.asarray(mesh.face_normals, np.float64)
    c = np.asarray(mesh.triangles_center, np.float64)
    return ((n[:, 2] < -1e-6) & (c[:, 2] < height - tol) & (c[:, 0] > -tol) & (c[:, 0] < width + tol)
            & (c[:, 1] > -tol) & (c[:, 1] < depth + tol))


def check_inside_box(mesh, width: float, depth: float, height: float, tol: float) -> dict:
    """Below the wall tops the part lies inside the box (x in [0, W], y in [0, D], z >= 0)."""
    v = np.asarray(mesh.vertices, np.float64)
    below = -float(v[:, 2].min())
    low = v[v[:, 2] < height - tol]
    side = 0.0
    if len(low):
        side = float(np.max(np.maximum.reduce([-low[:, 0], low[:, 0] - width,
                                                -low[:, 1], low[:, 1] - depth])))
    worst = max(below, side, 0.0)
    return _check(worst, tol, worst <= tol, "mm",
                  "how far the part reaches below the window or through the walls (below their tops) <= limit",
                  below_window_mm=max(below, 0.0), through_walls_mm=max(side, 0.0))


def check_covers_window(rays: PartRays, width: float, depth: float, height: float, tol: float,
                        n_rays: int, seed: int = 0) -> dict:
    """Rays straight up through the window all meet the optical face, at 0 < z <= height.

    The rays start on a jittered grid (fixed `seed`) just below the window.
    """
    rng = np.random.default_rng(seed)
    side = max(1, int(math.ceil(math.sqrt(n_rays))))
    gx, gy = np.meshgrid((np.arange(side) + 0.5) / side, (np.arange(side) + 0.5) / side)
    jitter = (rng.uniform(-0.5, 0.5, size=(2, side, side))) / side
    u = np.clip(gx + jitter[0], 0, 1).ravel()
    v = np.clip(gy + jitter[1], 0, 1).ravel()
    origins = np.column_stack([u * width, v * depth, np.full(u.size, -1.0)])
    dirs = np.tile([0.0, 0.0, 1.0], (u.size, 1))
    t, hit = rays.cast(origins, dirs)
    z = origins[:, 2] + t
    facing_down = np.zeros(u.size, bool)
    ok = hit >= 0
    facing_down[ok] = rays.normals[hit[ok], 2] < 0
    good = ok & facing_down & (z > -tol) & (z <= height + tol)
    bad = int(np.count_nonzero(~good))
    return _check(bad / u.size, 0.0, bad == 0, "fraction of rays",
                  "rays up through the window that do not meet a down-facing face at 0 < z <= height",
                  rays=int(u.size), missed=int(np.count_nonzero(~ok)),
                  out_of_range=int(np.count_nonzero(ok & ~good)))


def overhang_angles(mesh) -> tuple[np.ndarray, np.ndarray]:
    """Per-face overhang of a print-oriented mesh: degrees from the vertical, 0 for up-facing faces.

    A vertical wall is 0, a ceiling facing straight down 90.  Faces on the
    bed (all vertices within `BED_MM` of the lowest point) count 0.

    Returns (angles (m,) degrees, on_bed (m,) bool).
    """
    n = np.asarray(mesh.face_normals, np.float64)
    angle = np.degrees(np.arcsin(np.clip(-n[:, 2], 0.0, 1.0))) + 0.0  # no -0
    zmin = float(mesh.vertices[:, 2].min())
    on_bed = np.asarray(mesh.triangles[:, :, 2].max(axis=1) <= zmin + BED_MM)
    angle[on_bed] = 0.0
    return angle, on_bed


def check_overhang(print_mesh, max_overhang: float, supports: bool, part_volume: float | None) -> dict:
    """Overhangs of the print-oriented copy; with supports allowed they are reported, not failed."""
    angle, _ = overhang_angles(print_mesh)
    area = np.asarray(print_mesh.area_faces)
    over = angle > max_overhang + 1e-9
    worst = float(angle.max()) if len(angle) else 0.0
    extra = {"area_over_limit_mm2": float(area[over].sum()), "supports_allowed": supports}
    same = True
    if part_volume is not None and print_mesh.is_watertight:
        rel = float(print_mesh.volume) / part_volume - 1.0
        extra["print_copy_volume_rel"] = rel
        same = abs(rel) <= VOLUME_REL
        if not same:
            extra["note"] = "the print copy is not the same part (volume differs)"
    ok = same and (worst <= max_overhang + 1e-9 or supports)
    return _check(worst, max_overhang, ok, "degrees",
                  "largest face angle from the vertical (bed faces excluded) <= limit, "
                  "unless supports are allowed", **extra)


def check_printer_volume(mesh, printer: tuple[float, float, float], oriented: bool) -> dict:
    """The (print-oriented) part fits the build volume; it may turn about z."""
    ext = (mesh.bounds[1] - mesh.bounds[0]).astype(float)
    px, py, pz = (float(p) for p in printer)
    (a, b), (pa, pb) = sorted(ext[:2]), sorted((px, py))
    fits_xy = a <= pa and b <= pb
    ok = bool(fits_xy and ext[2] <= pz)
    return _check([round(float(e), 4) for e in ext], [px, py, pz], ok, "mm",
                  "extents x, y, z fit the printer (x and y may swap)",
                  frame="print copy" if oriented else "box frame (no print copy)")


def hole_fit(rays: PartRays, centre_xy, z: float):
    """Measure one vertical hole by horizontal rays from its axis at height z.

    Returns dict with diameter_mm, centre (x, y) of the fitted circle,
    ``enclosed`` (every ray met a wall facing the axis), or None values when not.
    """
    a = np.linspace(0.0, 2 * np.pi, HOLE_RAYS, endpoint=False)
    dirs = np.column_stack([np.cos(a), np.sin(a), np.zeros_like(a)])
    origin = np.array([centre_xy[0], centre_xy[1], z], float)
    t, hit = rays.cast(np.tile(origin, (len(a), 1)), dirs)
    ok = hit >= 0
    facing = np.zeros(len(a), bool)
    facing[ok] = np.einsum("ij,ij->i", rays.normals[hit[ok]], dirs[ok]) < 0
    enclosed = bool(ok.all() and facing.all())
    if not enclosed:
        return {"enclosed": False, "diameter_mm": None, "centre_mm": None}
    p = origin[:2] + t[:, None] * dirs[:, :2]
    # algebraic (Kasa) circle fit: x^2 + y^2 + D x + E y + F = 0
    A = np.column_stack([p[:, 0], p[:, 1], np.ones(len(p))])
    b = -(p[:, 0] ** 2 + p[:, 1] ** 2)
    (d, e, f), *_ = np.linalg.lstsq(A, b, rcond=None)
    cx, cy = -d / 2, -e / 2
    r = math.sqrt(max(cx * cx + cy * cy - f, 0.0))
    return {"enclosed": True, "diameter_mm": 2 * r, "centre_mm": [float(cx), float(cy)],
            "min_chord_mm": float((t[: HOLE_RAYS // 2] + t[HOLE_RAYS // 2:]).min())}


def check_holes(rays: PartRays, expected: list, diameter: float, z: float, tol: float) -> dict:
    """Each mounting hole the design asks for is there, as wide as asked, where asked."""
    if not expected:
        return _check(0, 0, True, "mm", "no holes asked for", holes=[])
    rows, worst, ok = [], 0.0, True
    for k, (hx, hy) in enumerate(expected):
        fit = hole_fit(rays, (hx, hy), z)
        row = {"hole": k + 1, "expected_mm": [hx, hy], "expected_diameter_mm": diameter, **fit}
        if not fit["enclosed"]:
            row["pass"] = False
            worst = float("inf")
        else:
            dd = fit["diameter_mm"] - diameter
            off = math.dist(fit["centre_mm"], (hx, hy))
            row["diameter_error_mm"], row["position_error_mm"] = dd, off
            row["pass"] = abs(dd) <= tol and off <= tol
            worst = max(worst, abs(dd), off)
        ok &= row["pass"]
        rows.append(row)
    return _check(worst if math.isfinite(worst) else None, tol, ok, "mm",
                  "largest diameter or position error of a hole <= limit (a missing hole fails)",
                  z_mm=z, holes=rows)
