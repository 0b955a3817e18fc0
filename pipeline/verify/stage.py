"""The verification stage as a plain function: `verify(design, mesh_path, ...) -> dict`.

    result = verify(design, "run/reflector.stl")           # also writes run/verify.json
    result["pass"], result["efficiency"], result["checks"]["min_wall"]

Loads the exported part (STL, 3MF, ... through trimesh; STEP through OCP),
re-traces it with the mesh engine, compares with the claim found next to it,
runs every printability check and, for a design with a `[tolerance]`
section, the tolerance analysis (and its check when the section sets a
threshold), and returns what verify.json holds.  A bad
part is a failed check in the result, never an exception; unreadable input
is an `InputError` (and nothing is written).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from pipeline.atomic import write_json
from pipeline.errors import InputError
from pipeline.verify import printability as pr
from pipeline.verify.claims import find_claims
from pipeline.verify.report_json import CHECKS, efficiency_checks, verify_document, with_states

log = logging.getLogger(__name__)

STEP_SUFFIXES = (".step", ".stp")
PRINT_COPY = "reflector-print.stl"


def load_part(path: Path, step_tolerance: float):
    """The part as a trimesh (box frame, mm) and its format name."""
    if path.suffix.lower() in STEP_SUFFIXES:
        from pipeline.verify.step_mesh import load_step_mesh

        return load_step_mesh(path, step_tolerance), "step"
    from pipeline.trace.mesh_io import load_reflector_mesh

    mesh = load_reflector_mesh(path)
    return mesh, path.suffix.lower().lstrip(".") or "mesh"


def _supports_allowed(design) -> bool:
    s = design.verify.supports
    if s == "auto":
        return design.geometry.back == "shell"
    return s == "yes"


def _print_copy(folder: Path, geometry: dict | None):
    """The print-oriented copy named by geometry.json (or reflector-print.stl), or None."""
    from pipeline.trace.mesh_io import load_reflector_mesh

    name = PRINT_COPY
    if geometry and isinstance(geometry.get("print_copy"), dict) and geometry["print_copy"].get("file"):
        name = str(geometry["print_copy"]["file"])
    path = folder / name
    if not path.is_file():
        return None, str(path)
    return load_reflector_mesh(path), str(path)


def _hole_z(design, geometry: dict | None) -> float:
    """Height at which the holes are measured: the middle of the flange plate (mm)."""
    holes = (geometry or {}).get("features", {}).get("holes") if isinstance(geometry, dict) else None
    if holes and isinstance(holes[0], dict) and len(holes[0].get("z_mm", [])) == 2:
        z0, z1 = holes[0]["z_mm"]
        return 0.5 * (float(z0) + float(z1))
    return design.box.height + 0.5 * design.geometry.flange_thickness


def printability_checks(design, mesh, folder: Path, geometry: dict | None) -> dict:
    """Every printability check of the part (box frame) and its print copy, by name."""
    v, box = design.verify, design.box
    W, D, H = box.width, box.depth, box.height
    checks = {}
    checks["watertight"] = pr.check_watertight(mesh)
    closed = checks["watertight"]["pass"]
    ref_volume = None
    if geometry is not None and isinstance(geometry.get("volume_mm3"), (int, float)):
        ref_volume = float(geometry["volume_mm3"])
    checks["volume"] = pr.check_volume(mesh, ref_volume, closed)
    checks["one_body"] = pr.check_bodies(mesh)
    holes = design.geometry.hole_centres(W, D)
    checks["genus"] = pr.check_genus(mesh, len(holes)) if closed else pr.skipped(
        "not watertight: the genus is undefined", len(holes), "through-holes")
    with pr.PartRays(mesh) as rays:
        optical = pr.optical_faces(mesh, W, D, H, v.box_tolerance)
        checks["min_wall"] = pr.check_min_wall(rays, mesh, v.min_wall, optical)
        checks["inside_box"] = pr.check_inside_box(mesh, W, D, H, v.box_tolerance)
        checks["covers_window"] = pr.check_covers_window(rays, W, D, H, v.box_tolerance, v.frame_rays)
        checks["holes"] = pr.check_holes(rays, holes, design.geometry.hole_diameter,
                                         _hole_z(design, geometry), v.hole_tolerance)
    printed, print_path = _print_copy(folder, geometry)
    volume = float(mesh.volume) if closed else None
    if printed is None:
        checks["overhang"] = pr.skipped(f"no print copy ({print_path})", v.max_overhang, "degrees")
        checks["printer_volume"] = pr.check_printer_volume(mesh, v.printer_volume, oriented=False)
    else:
        checks["overhang"] = pr.check_overhang(printed, v.max_overhang, _supports_allowed(design), volume)
        checks["overhang"]["file"] = print_path
        checks["printer_volume"] = pr.check_printer_volume(printed, v.printer_volume, oriented=True)
    return checks


def verify(design, mesh_path, photons: int | None = None, seed: int | None = None, *,
           claim: str | Path | None = None, out_dir: str | Path | None = None,
           write: bool = True, engine: str = "mesh", progress=None, skip=()) -> dict:
    """Re-trace an exported part, check it is printable; return (and write) verify.json.

    Parameters
    ----------
    design : Design
    mesh_path : path
        reflector.stl (or .3mf, .obj, ...) or reflector.step, in the box frame.
    photons, seed : int, optional
        Re-trace photons and seed (default: the design's ``[verify]``:
        ``photons``, or ``geant4_photons`` with ``engine="geant4"``).
    claim : path, optional
        surface.json or geometry.json holding the claim (default: the ones
        next to the mesh).
    out_dir : path, optional
        Where verify.json goes (default: next to the mesh).
    write : bool
        Write verify.json (atomically).
    engine : str
        "mesh" (Embree, default) or "geant4" (the trap.gdml next to the part
        when it is that part's, else one written from it; docs/geant4.md).
    progress : callable, optional
        Called with the photons re-traced so far, after each batch (mesh engine).
    skip : iterable of str
        Checks (names in `CHECKS`) to leave out on purpose: they do not make
        the verdict incomplete (`pipeline.verdict`).

    Returns
    -------
    dict
        The verify.json document: ``efficiency``, ``stderr``, ``photons``,
        ``claimed_efficiency``, ``claimed_stderr``, ``z``, ``checks`` (each with
        ``value``, ``limit``, ``pass``, ``status``), ``verdict`` ("pass", "fail"
        or "incomplete"), ``failures``, ``not_run``, ``skipped`` and ``pass``
        (true only for the verdict "pass").

    Raises
    ------
    InputError
        Unreadable part or claim, bad photons/seed.
    """
    from pipeline.verdict import check_skips

    skip = check_skips(skip, CHECKS)
    v = design.verify
    if photons is None:
        photons = v.geant4_photons if engine == "geant4" else v.photons
    photons = int(photons)
    seed = v.seed if seed is None else int(seed)
    if photons < 1:
        raise InputError("command line", "--photons", f"must be >= 1, got {photons}")
    if seed < 0:
        raise InputError("command line", "--seed", f"must be >= 0, got {seed}")
    from pipeline.resources import check_trace
    from pipeline.verify.retrace import ENGINES

    if engine not in ENGINES:
        raise InputError("command line", "--engine", f"must be one of {', '.join(ENGINES)}, got {engine!r}")
    if engine == "geant4":
        from pipeline.geant4 import engine as geant4_engine, runtime

        runtime.require()   # before any work: one line saying what to install
        geant4_engine.require_modelled(design)
    check_trace(engine, photons)
    path = Path(mesh_path)
    folder = path.parent
    timings = {}
    t0 = time.perf_counter()
    mesh, fmt = load_part(path, v.step_tolerance)
    if not np.all(np.isfinite(mesh.vertices)):
        raise InputError(str(path), None, "vertices contain NaN or infinite coordinates")
    from pipeline.design import check_reflector_clear

    check_reflector_clear(design, float(mesh.vertices[:, 2].min()), str(path))
    claims = find_claims(folder, Path(claim) if claim is not None else None)
    timings["load_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    checks = printability_checks(design, mesh, folder, claims["geometry"])
    timings["checks_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    from pipeline.verify.retrace import retrace

    result = retrace(design, mesh, photons, seed, engine, path, progress=progress)
    timings["retrace_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    from pipeline.tolerance.stage import verify_tolerance

    tolerance_doc, tolerance_check = verify_tolerance(design, mesh, path, fmt, claims["geometry"])
    if tolerance_check is not None:
        # issue 12's check joins the others before the verdict: a threshold whose analysis
        # did not run is "not run" (verdict incomplete), and `--skip tolerance` leaves it out
        checks["tolerance"] = tolerance_check
    timings["tolerance_s"] = time.perf_counter() - t0
    pair = None
    if "engines_agree" not in skip:
        from pipeline.verify.paired import kernel_pair

        t0 = time.perf_counter()
        pair = kernel_pair(design, mesh, path, claims["geometry"], result)
        timings["paired_kernel_s"] = time.perf_counter() - t0
    checks = with_states(efficiency_checks(result, claims, v, pair) | checks, skip)

    doc = verify_document(design, path, fmt, mesh, result, claims, checks, timings)
    if tolerance_doc is not None:
        doc["tolerance"] = tolerance_doc
    if engine == "geant4":
        doc["gdml"] = {"file": result.extra.get("gdml"), "source": result.extra.get("gdml_source")}
    if write:
        target = Path(out_dir) if out_dir is not None else folder
        write_json(target / "verify.json", doc)
        log.info("wrote %s", target / "verify.json")
    return doc
