"""The geometry stage as plain functions: `build_part` (in memory) and `shape` (files).

    part = build_part(design, heightfield)           # smoothed, solid, checked
    info = shape(design, heightfield, out_dir)       # + exports + geometry.json

Every output is written to a temporary name first and renamed only after
every output is complete, so an error leaves no file half-written and no
mix of old and new outputs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import logging
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.atomic import atomic_path, writing
from pipeline.errors import CheckFailed, InputError
from pipeline.geometry.features import Layout, make_layout
from pipeline.geometry.heightmesh import (adaptive_triangulation, cell_chord_errors, refine_axis,
                                          triangle_chord_errors)
from pipeline.geometry.shell import measured_thickness, offset_back
from pipeline.geometry.smoothing import (EXACT_FITS, SNAP_MM, SmoothingResult, sensor_floors,
                                         smooth_heightfield)
from pipeline.surface_io import Heightfield, validate_heightfield

log = logging.getLogger(__name__)

#: The mesh grid is refined until the estimated chord error is this fraction
#: of mesh_tolerance (the estimate samples 7 points per triangle; the margin
#: covers what falls between them).
CHORD_MARGIN = 0.8
#: Largest uniform refinement of the grid heightfield handed to the kernel.
TRACE_REFINE_MAX = 8
#: A face that crosses a clip plane (min z or H) has its crease inside grid cells, where the
#: kernel's linear interpolation between clipped nodes departs from the part (0.32 mm on a
#: floor-clipped test dome at the face's own refinement, 0.05 mm at 8).  Such a face is
#: traced on the grid refined by this.
TRACE_REFINE_CREASED = 8
#: At most this many cells along a side of that refined grid (what 8 x makes of the 127 cells
#: of the default grid of a parallel beam on a wall sensor): a result written on a finer
#: grid (docs/optimizer.md, "The result on a finer grid") is refined less, to the same
#: spacing, where 8 x its 254 cells took 4 million nodes and a minute more per part.
TRACE_CELLS_MAX = 1016
#: Rays cast up through the window to measure the meshed optical face.
DEPARTURE_RAYS = 4000

FILES = {"stl": "reflector.stl", "threemf": "reflector.3mf", "step": "reflector.step",
         "print_stl": "reflector-print.stl", "gdml": "reflector.gdml", "trap_gdml": "trap.gdml",
         "trap_dichroic": "trap.dichroic"}
#: The `[export]` switch of each output (its own key unless named here).
SWITCH = {"trap_gdml": "gdml", "trap_dichroic": "gdml"}
#: Outputs written only when the design has them (a dichroic window's table).
ONLY_WITH_DATA = ("trap_dichroic",)


@dataclass(frozen=True)
class FaceMesh:
    """The meshed optical face before the clip planes cut it (box frame, mm).

    vertices : (n, 3) float, the nodes at the unclipped spline's heights
    faces : (m, 3) int, counter-clockwise seen from +z
    factors : (ny - 1, nx - 1) int, the subdivision of each input grid cell
    chord_error : float, mm, largest |clip(mesh) - smoothed| at 7 points per triangle
    """

    vertices: np.ndarray
    faces: np.ndarray
    factors: np.ndarray
    chord_error: float

    def summary(self) -> dict:
        f = self.factors
        levels, counts = np.unique(f, return_counts=True)
        return {"method": "adaptive: each input grid cell split by its own power of two until its chord "
                          "error is within the margin; conforming (no hanging nodes)",
                "input_cells": [int(f.shape[1]), int(f.shape[0])],
                "refine_max": int(f.max()),
                "cells_by_refine": {str(int(a)): int(b) for a, b in zip(levels, counts)},
                "face_triangles": int(len(self.faces)), "face_nodes": int(len(self.vertices))}


@dataclass
class Part:
    """The reflector in memory (box frame, mm)."""

    mesh: object                 # trimesh.Trimesh, checked solid
    manifold: object             # manifold3d.Manifold
    smoothing: SmoothingResult
    layout: Layout
    face: FaceMesh               # the meshed optical face (before the clip planes)
    back: object                 # shell.OffsetBack or None
    input_grid: tuple            # (x (nx,), y (ny,)): the optimiser's grid
    info: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)

    @property
    def trace_refine(self) -> int:
        """Refinement of the input grid for `smoothed_heightfield`.

        The face's largest, or TRACE_REFINE_CREASED where the spline crosses a
        clip plane; at most TRACE_REFINE_MAX.
        """
        k = int(self.face.factors.max())
        if self.creased:
            k = max(k, TRACE_REFINE_CREASED)
        return int(min(k, TRACE_REFINE_MAX, self._refine_cap))

    @property
    def _refine_cap(self) -> int:
        """The largest refinement that keeps TRACE_CELLS_MAX cells along the longer side."""
        cells = max(len(self.input_grid[0]), len(self.input_grid[1])) - 1
        return max(1, TRACE_CELLS_MAX // max(cells, 1))

    @functools.cached_property
    def creased(self) -> bool:
        """Whether the smoothed spline crosses a clip plane (the part has a crease there)."""
        surf = self.smoothing.surface
        if getattr(surf, "spline", None) is None:
            return False
        k = min(TRACE_REFINE_CREASED, self._refine_cap)
        x = refine_axis(self.input_grid[0], k)
        y = refine_axis(self.input_grid[1], k)
        X, Y = np.meshgrid(x, y)
        raw = surf.raw(X, Y)
        return bool(np.any(raw < surf.z_lo - 1e-6) or np.any(raw > surf.z_hi + 1e-6))

    @property
    def smoothed_heightfield(self) -> Heightfield:
        """The part's optical face on the input grid refined uniformly by `trace_refine`.

        A grid heightfield for the kernel, sampled from the meshed face itself
        (its piecewise-linear interpolation before the clip planes, then
        clipped as the solid's booleans clip it), so the kernel traces the
        facets the STL carries: exactly wherever the grid holds the face's
        nodes, and where a clip plane crosses a cell within that cell's
        crease (`grid_vs_smoothed_max_mm` reports the departure from the
        smoothed surface).
        """
        from matplotlib.tri import LinearTriInterpolator, Triangulation

        k = self.trace_refine
        x, y = refine_axis(self.input_grid[0], k), refine_axis(self.input_grid[1], k)
        v = self.face.vertices
        tri = Triangulation(v[:, 0], v[:, 1], self.face.faces)
        X, Y = np.meshgrid(x, y)
        z = LinearTriInterpolator(tri, v[:, 2])(X, Y)
        if np.ma.is_masked(z):       # outside every triangle (round-off at the walls): the spline
            z = np.where(np.ma.getmaskarray(z), self.smoothing.surface.raw(X, Y), np.ma.getdata(z))
        return Heightfield(x, y, self.smoothing.surface.clip(np.asarray(z, np.float64)))


def mesh_face(surface, hf: Heightfield, tolerance: float, max_refine: int, source: str) -> FaceMesh:
    """Mesh the optical face adaptively until the chord error is within tolerance.

    Each cell of the input grid is split by 1, 2, 4, ... (<= max_refine)
    until the largest |clip(PL) - smoothed| sampled in it is within
    CHORD_MARGIN * tolerance; clip is what the solid's booleans do with the
    planes z = H and z = min z, so a crease where the spline crosses them is
    exact and costs no refinement.
    """
    x, y = np.asarray(hf.x, np.float64), np.asarray(hf.y, np.float64)
    target = CHORD_MARGIN * tolerance
    factors = np.zeros((y.size - 1, x.size - 1), np.int64)
    jj, ii = np.nonzero(factors == 0)
    pending = np.column_stack([ii, jj])
    f, err = 1, np.zeros(0)
    while len(pending) and f <= max_refine:
        err = cell_chord_errors(surface, x, y, pending, f)
        done = err <= target
        factors[pending[done, 1], pending[done, 0]] = f
        last = f
        pending, err, f = pending[~done], err[~done], 2 * f
    if len(pending) and err.max() <= tolerance:   # at max_refine: within tolerance, if not the margin
        factors[pending[:, 1], pending[:, 0]] = last
        pending = pending[:0]
    if len(pending):
        raise InputError(source, "geometry.mesh_tolerance",
                         f"{tolerance:g} mm not reached with max_refine = {max_refine} in "
                         f"{len(pending)} grid cells (chord error {err.max():.3g} mm): "
                         "raise one of them or smoothing_tolerance")
    while True:  # the fans next to finer cells: check the mesh as it is
        lattice, faces, fmax = adaptive_triangulation(x.size, y.size, factors)
        xf, yf = refine_axis(x, fmax), refine_axis(y, fmax)
        X, Y = xf[lattice[:, 0]], yf[lattice[:, 1]]
        Z = surface.raw(X, Y)
        for plane, beyond in ((surface.z_lo, -1.0), (surface.z_hi, 1.0)):
            # a node on or next to a clip plane goes SNAP_MM beyond it, so the plane cuts
            # the face cleanly: a node exactly on it, its neighbours above, left an edge
            # of four faces (a valley touching the floor along a grid line)
            Z = np.where(np.abs(Z - plane) < SNAP_MM, plane + beyond * SNAP_MM, Z)
        v = np.column_stack([X, Y, Z])
        tri_err = triangle_chord_errors(surface, v, faces)
        bad = tri_err > target
        c = v[faces[bad]].mean(axis=1)
        bi = np.clip(np.searchsorted(x, c[:, 0]) - 1, 0, x.size - 2)
        bj = np.clip(np.searchsorted(y, c[:, 1]) - 1, 0, y.size - 2)
        if not bad.any() or (factors[bj, bi] * 2 > max_refine).any():
            break
        factors[bj, bi] *= 2
    if tri_err.max() > tolerance:
        raise InputError(source, "geometry.mesh_tolerance",
                         f"{tolerance:g} mm not reached with max_refine = {max_refine} "
                         f"(chord error {tri_err.max():.3g} mm): raise one of them or smoothing_tolerance")
    return FaceMesh(v, faces, factors, float(tri_err.max()))


def build_part(design, hf: Heightfield, source: str = "<surface>", exact_fits: tuple = EXACT_FITS) -> Part:
    """Smooth `hf`, build the solid part and check it (no files).

    `exact_fits`: the node tolerances an already buildable surface is fitted
    to, tightest first (`smoothing.EXACT_FITS`).

    Raises
    ------
    InputError
        The surface or the settings cannot make a valid part (exit 2).
    CheckFailed
        A geometry check failed (exit 1): the message names the step.
    """
    hf = _checked_input(design, hf, source)
    t0 = time.perf_counter()
    sm = smooth_for_part(design, hf, exact_fits)
    return solid_part(design, hf, sm, time.perf_counter() - t0)


def _checked_input(design, hf: Heightfield, source: str) -> Heightfield:
    from pipeline.design import check_reflector_clear

    box = design.box
    hf = validate_heightfield(hf, box.width, box.depth, box.height, source)
    check_reflector_clear(design, float(hf.z.min()), source, "z")
    return hf


def smooth_for_part(design, hf: Heightfield, exact_fits: tuple = EXACT_FITS) -> SmoothingResult:
    """The smoothed (or exactly fitted) optical face of `design`'s part from a checked `hf`."""
    g = design.geometry
    return smooth_heightfield(hf, g.smoothing_tolerance, design.box.height, sensor_floors(design, hf),
                              g.smoothing_max, g.max_slope, g.min_radius, exact_fits,
                              wall_reach=max(g.min_wall, design.verify.min_wall))


def solid_part(design, hf: Heightfield, sm: SmoothingResult, smoothing_s: float = 0.0) -> Part:
    """The solid part around the face `sm` of the checked `hf`, checked (no files); see `build_part`."""
    from pipeline.geometry.solid import build_solid, inset_grid, to_trimesh
    from pipeline.geometry.solid_checks import check_mesh, check_min_wall

    g, box = design.geometry, design.box
    W, D = box.width, box.depth
    timings = {}
    t0 = time.perf_counter()
    face = mesh_face(sm.surface, hf, g.mesh_tolerance, g.max_refine, design.path)
    timings["smoothing_s"] = smoothing_s + time.perf_counter() - t0

    t0 = time.perf_counter()
    half = g.lip_width / 2
    # the back's grid: the input grid refined to a spacing of at most thickness / 2
    h = max(np.diff(hf.x).max(), np.diff(hf.y).max())
    kb = max(1, int(np.ceil(h / (g.thickness / 2))))
    xr, yr = refine_axis(hf.x, kb), refine_axis(hf.y, kb)
    xb, yb = inset_grid(xr, half, W - half), inset_grid(yr, half, D - half)
    back, zb_max = None, -np.inf
    if g.back == "shell":
        spacing = max(min(np.diff(xr).min(), np.diff(yr).min()), g.thickness / 2)
        back = offset_back(sm.surface, (half, W - half, half, D - half), g.thickness, spacing)
        zb_max = float(back.grid(xb, yb).max())
    z_face_max = float(sm.surface.clip(face.vertices[:, 2]).max())
    layout = make_layout(design, z_face_max, zb_max)
    manifold = build_solid(layout, face, back, (xb, yb), z_lo=sm.surface.z_lo)
    mesh = to_trimesh(manifold)
    timings["solid_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    n_holes = len(layout.holes)
    info = check_mesh(mesh, "part mesh", genus=n_holes)
    info["min_wall_mm"] = check_min_wall(mesh, g.min_wall, "part mesh")
    info["thickness"] = _thickness(g, sm.surface, layout, W, D, back, xb, yb, z_face_max)
    info["optical_face_departure"] = _ray_departure(mesh, sm.surface, W, D, g.mesh_tolerance,
                                                    design.ga.seed)
    info["optical_face_departure"]["chord_error_estimate_mm"] = face.chord_error
    info["mesh_grid"] = face.summary()
    info["optical_face_limits"] = _face_limits(design, sm.surface, hf)
    timings["checks_s"] = time.perf_counter() - t0
    return Part(mesh, manifold, sm, layout, face, back, (hf.x, hf.y), info, timings)


def _face_limits(design, surface, hf: Heightfield) -> dict:
    """The fitted face at the grid nodes against max_slope and min_radius (a report, not a check).

    The optimiser's surfaces are within both by construction and are fitted
    through their nodes; a surface from elsewhere is smoothed only to the
    departure bounds (and max_slope at the walls), so its face may be steeper
    or tighter than the limits say a printer or a ball-end mill can make.
    """
    from pipeline.verify.face import limits_record

    X, Y = np.meshgrid(hf.x, hf.y)
    record = limits_record(design, Heightfield(hf.x, hf.y, surface(X, Y)))
    if not record["within_limits"]:
        radius = record["min_radius_mm"]
        log.warning("the optical face is outside the fabrication limits: steepest %.1f degrees "
                    "(max_slope %g), tightest radius %s mm (min_radius %g)", record["max_slope_deg"],
                    design.geometry.max_slope, "-" if radius is None else f"{radius:.2f}",
                    design.geometry.min_radius)
    return record


def _thickness(g, surface, layout, W, D, back, xb, yb, z_face_max: float) -> dict:
    out = {"nominal_mm": g.thickness, "along": "the optical face's normal", "back": g.back}
    if back is None:
        out["min_measured_mm"] = float(layout.z_top - z_face_max)
        out["flat_back_z_mm"] = layout.z_top
        return out
    step = g.thickness / 8
    xs = np.linspace(0, W, int(np.ceil(W / step)) + 1)
    ys = np.linspace(0, D, int(np.ceil(D / step)) + 1)
    X, Y = np.meshgrid(xs, ys)
    face_pts = np.column_stack([X.ravel(), Y.ravel(), surface(X, Y).ravel()])
    BX, BY = np.meshgrid(xb, yb)
    back_pts = np.column_stack([BX.ravel(), BY.ravel(), back(BX, BY).ravel()])
    t = min(measured_thickness(face_pts, back_pts, bound=2 * g.thickness), 2 * g.thickness)
    if t < 0.95 * g.thickness:
        log.warning("shell thickness %.3g mm at its thinnest (nominal %.3g mm)", t, g.thickness)
    out["min_measured_mm"] = t
    out["back_lift_mm"] = back.lift
    return out


def _ray_departure(mesh, surface, W, D, tolerance, seed) -> dict:
    """Cast rays up through the window; compare the first hit with the smoothed surface."""
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    rng = np.random.default_rng(seed)
    xy = rng.uniform([0, 0], [W, D], size=(DEPARTURE_RAYS, 2))
    origins = np.column_stack([xy, np.full(len(xy), -1.0)])
    dirs = np.tile([0.0, 0.0, 1.0], (len(xy), 1))
    locs, idx, _ = RayMeshIntersector(mesh).intersects_location(origins, dirs, multiple_hits=False)
    if len(idx) != len(xy):
        raise CheckFailed(f"geometry: optical face: {len(xy) - len(idx)} of {len(xy)} rays "
                          "through the window miss the part")
    dev = np.abs(locs[:, 2] - surface(xy[idx, 0], xy[idx, 1]))
    worst = float(dev.max())
    if worst > tolerance:
        raise CheckFailed(f"geometry: optical face departs {worst:.3g} mm from the smoothed surface "
                          f"(mesh_tolerance {tolerance:g} mm)")
    return {"rays": int(len(xy)), "max_mm": worst, "rms_mm": float(np.sqrt(np.mean(dev**2))),
            "tolerance_mm": tolerance}


def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    import pipeline

    out = {"pipeline": pipeline.__version__}
    for dist in ("numpy", "scipy", "trimesh", "manifold3d", "build123d", "cadquery-ocp-novtk",
                 "cadquery-ocp", "embreex"):
        with contextlib.suppress(PackageNotFoundError):
            out[dist] = version(dist)
    return out


def _file_entry(path: Path, data: bytes) -> dict:
    return {"file": path.name, "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def shape(design, hf: Heightfield, out_dir, source: str = "<surface>") -> dict:
    """Smooth, build, check and export the part; return what geometry.json holds.

    Writes, under out_dir, the files enabled in `design.export` (reflector.stl,
    reflector.3mf, reflector.step, reflector-print.stl, reflector.gdml and
    trap.gdml) and geometry.json.
    Nothing is written when an error is raised.
    """
    from pipeline.geometry import export_mesh

    ex, g = design.export, design.geometry
    out_dir = Path(out_dir)
    hf = _checked_input(design, hf, source)
    with tempfile.TemporaryDirectory(prefix="pipeline-step-") as scratch:
        part, step = _part_and_step(design, hf, ex, Path(scratch))
    mesh, L = part.mesh, part.layout
    timings = dict(part.timings)

    blobs = {}
    t0 = time.perf_counter()
    if ex.stl:
        blobs["stl"] = export_mesh.stl_bytes(mesh)
    timings["stl_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    if ex.threemf:
        blobs["threemf"] = export_mesh.threemf_bytes(mesh)
    timings["threemf_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    T, rests_on = export_mesh.print_transform(mesh, L.back)
    if ex.print_stl:
        printed = export_mesh.transformed(mesh, T)
        blobs["print_stl"] = export_mesh.stl_bytes(printed)
    timings["print_stl_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    if ex.gdml:
        from pipeline.geometry import gdml

        blobs["gdml"] = gdml.reflector_gdml(design, mesh.vertices, mesh.faces)
        blobs["trap_gdml"] = gdml.trap_gdml(design, mesh.vertices, mesh.faces)
        if gdml.is_dichroic(design):   # the window's table, which Geant4 reads from G4DICHROICDATA
            blobs["trap_dichroic"] = gdml.dichroic_table(design)
    timings["gdml_s"] = time.perf_counter() - t0

    info = {
        "design": design.name,
        "surface": str(source),
        "units": "mm",
        "frame": "box: window z = 0, x in [0, width], y in [0, depth]; optical face looks down (-z)",
        "volume_mm3": part.info["volume_mm3"],
        "area_mm2": part.info["area_mm2"],
        "bounding_box_mm": {"min": mesh.bounds[0].tolist(), "max": mesh.bounds[1].tolist()},
        "triangles": int(len(mesh.faces)),
        "watertight": True, "bodies": part.info["bodies"], "genus": part.info["genus"],
        "thickness": part.info["thickness"],
        "min_wall_mm": {"measured": part.info["min_wall_mm"], "required": g.min_wall},
        "features": L.summary(),
        "lip_engagement_mm": _lip_engagement(part),
        "smoothing": part.smoothing.summary(),
        "optical_face_departure": part.info["optical_face_departure"],
        "optical_face_limits": part.info["optical_face_limits"],
        "mesh_grid": part.info["mesh_grid"],
        "print_copy": {"file": FILES["print_stl"] if ex.print_stl else None,
                       "transform": T.tolist(), "maps": "box frame -> print frame (column vectors)",
                       "orientation": "optical face up", "rests_on": rests_on},
    }

    with contextlib.ExitStack() as stack:
        # every target gets its temporary now; the renames all happen on leaving,
        # geometry.json last (it was entered first)
        tmp_json = stack.enter_context(atomic_path(out_dir / "geometry.json"))
        tmp = {k: stack.enter_context(atomic_path(out_dir / FILES[k])) for k in FILES
               if getattr(ex, SWITCH.get(k, k)) and (k not in ONLY_WITH_DATA or k in blobs)}
        for k, data in blobs.items():
            with writing(out_dir / FILES[k]):
                tmp[k].write_bytes(data)
        if ex.step:
            step_bytes, info["step"], timings["step_s"] = step
            with writing(out_dir / FILES["step"]):
                tmp["step"].write_bytes(step_bytes)
        t0 = time.perf_counter()
        info["efficiency"] = _efficiency(design, hf, part)
        timings["efficiency_s"] = time.perf_counter() - t0
        info["files"] = {k: _file_entry(out_dir / FILES[k], tmp[k].read_bytes()) for k in tmp}
        info["timings_s"] = timings
        info["versions"] = _versions()
        with writing(out_dir / "geometry.json"):
            tmp_json.write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    return info


def _part_and_step(design, hf: Heightfield, ex, scratch: Path):
    """The part and its checked STEP (bytes, record, seconds; None without `export.step`).

    The face is fitted to the tightest of EXACT_FITS that makes a valid part
    and STEP: a tighter fit's spline bends more between the nodes, and on one
    zoo surface its STEP solid was invalid where the next fit's was not.  A
    tolerance given up is recorded, with the check that refused it, in the
    smoothing record.  The last tolerance's failure is raised as it is.
    """
    fits, refused = EXACT_FITS, []
    while True:
        t0 = time.perf_counter()
        sm = smooth_for_part(design, hf, fits)
        try:
            part = solid_part(design, hf, sm, time.perf_counter() - t0)
            step = None
            if ex.step:
                step = _export_step(part, scratch / FILES["step"], ex, part.info["volume_mm3"])
        except (CheckFailed, InputError) as err:   # InputError: the face's mesh refinement
            if not sm.exact or sm.exact_fit_mm == fits[-1]:
                raise
            log.warning("the exact fit to %g mm was refused (%s); fitting to the next tolerance",
                        sm.exact_fit_mm, err)
            refused.append((sm.exact_fit_mm, str(err)))
            fits = fits[fits.index(sm.exact_fit_mm) + 1:]
            continue
        if refused:
            part = dataclasses.replace(part, smoothing=dataclasses.replace(
                sm, exact_fits_refused=tuple(refused)))
        return part, step


def _export_step(part: Part, path: Path, ex, mesh_volume: float) -> tuple[bytes, dict, float]:
    from pipeline.geometry.export_step import build_step_solid, read_step_check, step_volume, write_step

    t0 = time.perf_counter()
    solid, fits = build_step_solid(part.layout, part.smoothing.surface, part.back)
    built = step_volume(solid)
    write_step(solid, path)
    back = read_step_check(path)
    rel = back["volume_mm3"] / mesh_volume - 1.0
    if abs(rel) > ex.step_volume_tolerance:
        raise CheckFailed(f"geometry: STEP volume {back['volume_mm3']:.6g} mm^3 differs from the STL's "
                          f"{mesh_volume:.6g} mm^3 by {100 * rel:+.2f} % "
                          f"(export.step_volume_tolerance {100 * ex.step_volume_tolerance:g} %)")
    return (path.read_bytes(), {"surfaces": fits, "volume_mm3": built, "reimported": back,
                                "volume_vs_stl_rel": rel, "unit": "mm"}, time.perf_counter() - t0)


def _efficiency(design, hf: Heightfield, part: Part) -> dict:
    from pipeline.geometry.efficiency import compare_efficiency

    from pipeline.geometry.heightmesh import chord_error

    smoothed = part.smoothed_heightfield
    out = compare_efficiency(design, hf, smoothed, design.geometry.efficiency_photons, design.ga.seed)
    if "skipped" not in out:
        out["smoothed"]["traced_as"] = (f"the smoothed surface on the input grid refined {part.trace_refine} x "
                                        "(the kernel's diagonal split)")
        out["smoothed"]["grid_vs_smoothed_max_mm"] = chord_error(part.smoothing.surface, smoothed.x,
                                                                 smoothed.y, smoothed.z)
        # the nodes this trace used: verify reads the face back from the part at them and traces
        # it on its own photons, a pair with the mesh engine (pipeline.verify.paired)
        out["smoothed"]["grid"] = {"x_mm": [float(v) for v in smoothed.x],
                                   "y_mm": [float(v) for v in smoothed.y]}
        note = _face_loss_note(design, out, part.smoothing)
        if note:
            out["difference"]["note"] = note
            log.warning(note)
    return out


def _face_loss_note(design, eff: dict, sm: SmoothingResult) -> str | None:
    """Why the part's face loses more light than `pipeline verify` will allow, or None.

    The same rule as verify's efficiency check (`verify.max_loss` of the
    optimised surface plus `verify.tolerance` combined standard errors), on
    the kernel's two traces of the same photons, so a user learns at shape
    time what the verify will say, and where the light went.
    """
    from pipeline.verify.report_json import allowed_shortfall

    a, b = eff["optimised"], eff["smoothed"]
    if a["efficiency"] - b["efficiency"] <= allowed_shortfall(design.verify, a["efficiency"], a["stderr"],
                                                              b["stderr"]):
        return None
    loss = 1.0 - b["efficiency"] / a["efficiency"]
    head = (f"the part's face catches {100 * loss:.1f} % less light than the optimised surface "
            f"({b['efficiency']:.4f} against {a['efficiency']:.4f}, same photons), more than "
            f"`pipeline verify` allows: ")
    if sm.exact:
        return head + (f"the face passes through every node to {sm.exact_fit_mm:g} mm, so the light was in the "
                       "grid's flat facets between them, which a smooth part does not have; optimise on a "
                       "finer grid (surface.nx, surface.ny) or with the robust objective (docs/tolerance.md)")
    return head + (f"the smoothing moved the surface by up to {sm.departure_max:.3g} mm "
                   "(geometry.smoothing_tolerance, smoothing_max)")


def _lip_engagement(part: Part) -> dict:
    """How deep the lip keys into the opening along the perimeter: H - h(edge), mm."""
    L = part.layout
    W, D, H = L.width, L.depth, L.height
    u = np.linspace(0.0, 1.0, 401)
    f = part.smoothing.surface
    edge = np.concatenate([f(u * W, 0 * u), f(u * W, 0 * u + D), f(0 * u, u * D), f(0 * u + W, u * D)])
    depth = H - edge
    return {"min": float(depth.min()), "max": float(depth.max()),
            "note": "the lip's outer faces are flush with the inner wall faces from the optical face up to z = H"}
