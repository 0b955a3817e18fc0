"""The geometry stage as plain functions: `build_part` (in memory) and `shape` (files).

    part = build_part(design, heightfield)           # smoothed, solid, checked
    info = shape(design, heightfield, out_dir)       # + exports + geometry.json

Every output is written to a temporary name first and renamed only after
every output is complete, so an error leaves no file half-written and no
mix of old and new outputs.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.atomic import atomic_path
from pipeline.errors import CheckFailed, InputError
from pipeline.geometry.features import Layout, make_layout
from pipeline.geometry.heightmesh import chord_error, refine_axis
from pipeline.geometry.shell import measured_thickness, offset_back
from pipeline.geometry.smoothing import SmoothingResult, sensor_floors, smooth_heightfield
from pipeline.surface_io import Heightfield, validate_heightfield

log = logging.getLogger(__name__)

#: The mesh grid is refined until the estimated chord error is this fraction
#: of mesh_tolerance (the estimate samples 7 points per triangle; the margin
#: covers what falls between them).
CHORD_MARGIN = 0.8
#: Rays cast up through the window to measure the meshed optical face.
DEPARTURE_RAYS = 4000

FILES = {"stl": "reflector.stl", "threemf": "reflector.3mf", "step": "reflector.step",
         "print_stl": "reflector-print.stl"}


@dataclass
class Part:
    """The reflector in memory (box frame, mm)."""

    mesh: object                 # trimesh.Trimesh, checked solid
    manifold: object             # manifold3d.Manifold
    smoothing: SmoothingResult
    layout: Layout
    face_grid: tuple             # (x (nx,), y (ny,), z (ny, nx)): the meshed optical face
    back: object                 # shell.OffsetBack or None
    info: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)

    @property
    def smoothed_heightfield(self) -> Heightfield:
        """The meshed optical face as a Heightfield (what the STL's face is, exactly)."""
        return Heightfield(*self.face_grid)


def mesh_grid(surface, hf: Heightfield, tolerance: float, max_refine: int, source: str):
    """Refine the input grid until the chord error is within tolerance.

    Returns (x, y, z, factor, chord_error_mm).
    """
    err = np.inf
    for factor in range(1, max_refine + 1):
        x, y = refine_axis(hf.x, factor), refine_axis(hf.y, factor)
        z = surface.grid(x, y)
        err = chord_error(surface, x, y, z)
        if err <= CHORD_MARGIN * tolerance:
            return x, y, z, factor, err
    raise InputError(source, "geometry.mesh_tolerance",
                     f"{tolerance:g} mm not reached with max_refine = {max_refine} "
                     f"(chord error {err:.3g} mm): raise one of them or smoothing_tolerance")


def build_part(design, hf: Heightfield, source: str = "<surface>") -> Part:
    """Smooth `hf`, build the solid part and check it (no files).

    Raises
    ------
    InputError
        The surface or the settings cannot make a valid part (exit 2).
    CheckFailed
        A geometry check failed (exit 1): the message names the step.
    """
    from pipeline.geometry.solid import build_solid, inset_grid, to_trimesh
    from pipeline.geometry.solid_checks import check_mesh, check_min_wall

    g, box = design.geometry, design.box
    W, D, H = box.width, box.depth, box.height
    hf = validate_heightfield(hf, W, D, H, source)
    timings = {}
    t0 = time.perf_counter()
    sm = smooth_heightfield(hf, g.smoothing_tolerance, H, sensor_floors(design, hf))
    x, y, z, factor, chord = mesh_grid(sm.surface, hf, g.mesh_tolerance, g.max_refine, design.path)
    timings["smoothing_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    half = g.lip_width / 2
    xb, yb = inset_grid(x, half, W - half), inset_grid(y, half, D - half)
    back, zb_max = None, -np.inf
    if g.back == "shell":
        spacing = max(min(np.diff(x).min(), np.diff(y).min()), g.thickness / 2)
        back = offset_back(sm.surface, (half, W - half, half, D - half), g.thickness, spacing)
        zb_max = float(back.grid(xb, yb).max())
    layout = make_layout(design, float(z.max()), zb_max)
    manifold = build_solid(layout, x, y, z, back, (xb, yb))
    mesh = to_trimesh(manifold)
    timings["solid_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    n_holes = len(layout.holes)
    info = check_mesh(mesh, "part mesh", genus=n_holes)
    info["min_wall_mm"] = check_min_wall(mesh, g.min_wall, "part mesh")
    info["thickness"] = _thickness(g, sm.surface, layout, W, D, back, xb, yb, z)
    info["optical_face_departure"] = _ray_departure(mesh, sm.surface, W, D, g.mesh_tolerance,
                                                    design.ga.seed)
    info["optical_face_departure"]["chord_error_estimate_mm"] = chord
    info["mesh_grid"] = {"nx": int(x.size), "ny": int(y.size), "refine": factor}
    timings["checks_s"] = time.perf_counter() - t0
    return Part(mesh, manifold, sm, layout, (x, y, z), back, info, timings)


def _thickness(g, surface, layout, W, D, back, xb, yb, z_face) -> dict:
    out = {"nominal_mm": g.thickness, "along": "the optical face's normal", "back": g.back}
    if back is None:
        out["min_measured_mm"] = float(layout.z_top - z_face.max())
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
    reflector.3mf, reflector.step, reflector-print.stl) and geometry.json.
    Nothing is written when an error is raised.
    """
    from pipeline.geometry import export_mesh

    ex, g = design.export, design.geometry
    out_dir = Path(out_dir)
    part = build_part(design, hf, source)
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

    hf_valid = validate_heightfield(hf, design.box.width, design.box.depth, design.box.height, source)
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
               if getattr(ex, k)}
        for k, data in blobs.items():
            tmp[k].write_bytes(data)
        if ex.step:
            info["step"], timings["step_s"] = _export_step(part, tmp["step"], ex, info["volume_mm3"])
        t0 = time.perf_counter()
        info["efficiency"] = _efficiency(design, hf_valid, part)
        timings["efficiency_s"] = time.perf_counter() - t0
        info["files"] = {k: _file_entry(out_dir / FILES[k], tmp[k].read_bytes()) for k in tmp}
        info["timings_s"] = timings
        info["versions"] = _versions()
        tmp_json.write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    return info


def _export_step(part: Part, path: Path, ex, mesh_volume: float) -> tuple[dict, float]:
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
    return ({"surfaces": fits, "volume_mm3": built, "reimported": back,
             "volume_vs_stl_rel": rel, "unit": "mm"}, time.perf_counter() - t0)


def _efficiency(design, hf: Heightfield, part: Part) -> dict:
    from pipeline.geometry.efficiency import compare_efficiency

    return compare_efficiency(design, hf, part.smoothed_heightfield,
                              design.geometry.efficiency_photons, design.ga.seed)


def _lip_engagement(part: Part) -> dict:
    """How deep the lip keys into the opening along the perimeter: H - h(edge), mm."""
    x, y, z = part.face_grid
    H = part.layout.height
    edge = np.concatenate([z[0, :], z[-1, :], z[:, 0], z[:, -1]])
    depth = H - edge
    return {"min": float(depth.min()), "max": float(depth.max()),
            "note": "the lip's outer faces are flush with the inner wall faces from the optical face up to z = H"}
