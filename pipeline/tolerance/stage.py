"""`pipeline tolerance` as a plain function: `tolerance(design, mesh_path, ...) -> dict`.

    doc = tolerance(design, "run/reflector.stl")        # also writes run/tolerance.json
    doc["nominal"]["efficiency"], doc["p5"], doc["check"]

Loads the part as `pipeline verify` does (STL, 3MF, ... through trimesh;
STEP through OCP), finds the print direction (geometry.json's
``print_copy.transform`` next to the part, else the orientation
`pipeline shape` gives its print copy), runs the analysis
(`pipeline.tolerance.analysis`) and, when `[tolerance]` sets a threshold,
its check.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from pipeline.atomic import write_json
from pipeline.errors import InputError
from pipeline.tolerance.analysis import analyse, check, finite, settings_of

log = logging.getLogger(__name__)

DOCUMENT = "tolerance.json"


def print_transform(design, mesh, geometry: dict | None, geometry_path: str) -> tuple[np.ndarray, str]:
    """Box -> print frame of the part's print copy, and where it came from.

    geometry.json's ``print_copy.transform`` when there is one (checked: a
    4 x 4 rigid motion); else the transform `pipeline shape` computes for
    this mesh (optical face up, resting on the bed).
    """
    copy = (geometry or {}).get("print_copy") if isinstance(geometry, dict) else None
    if isinstance(copy, dict) and copy.get("transform") is not None:
        key = "print_copy.transform"
        try:
            T = np.asarray(copy["transform"], dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(geometry_path, key, "must be a 4 x 4 array of numbers") from None
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise InputError(geometry_path, key, f"must be a 4 x 4 array of finite numbers, got shape {T.shape}")
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or not np.allclose(T[3], [0, 0, 0, 1]):
            raise InputError(geometry_path, key, "must be a rigid motion (orthonormal rotation, last row 0 0 0 1)")
        return T, f"{geometry_path}: {key}"
    from pipeline.geometry.export_mesh import print_transform as shape_transform

    T, _ = shape_transform(mesh, design.geometry.back)
    return T, "no print copy recorded next to the part: the orientation pipeline shape gives it (optical face up)"


def load(design, mesh_path):
    """The part (trimesh, box frame), its format, and geometry.json next to it (or None)."""
    from pipeline.design import check_reflector_clear
    from pipeline.verify.claims import read_json
    from pipeline.verify.stage import load_part

    path = Path(mesh_path)
    if not path.is_file():
        raise InputError(str(path), None, "no such mesh file")
    mesh, fmt = load_part(path, design.verify.step_tolerance)
    if not np.all(np.isfinite(mesh.vertices)):
        raise InputError(str(path), None, "vertices contain NaN or infinite coordinates")
    check_reflector_clear(design, float(mesh.vertices[:, 2].min()), str(path))
    return mesh, fmt, read_json(path.parent / "geometry.json")


def run_analysis(design, mesh, path: Path, fmt: str, geometry: dict | None, *, photons=None, samples=None,
                 seed=None, progress=None) -> dict:
    """The analysis of a loaded part, with its check (when asked for): the tolerance.json document."""
    s = settings_of(design)
    T, source = print_transform(design, mesh, geometry, str(path.parent / "geometry.json"))
    doc = analyse(design, mesh, T, transform_source=source, settings=s, photons=photons, samples=samples,
                  seed=seed, progress=progress)
    doc = {"design": doc["design"], "mesh": str(path), "format": fmt} | doc
    verdict = check(doc, s, design.verify.tolerance)
    if verdict is not None:
        doc["check"] = verdict
    return finite(doc)


def tolerance(design, mesh_path, photons: int | None = None, samples: int | None = None,
              seed: int | None = None, *, out_dir=None, write: bool = True, progress=None) -> dict:
    """Analyse an exported part's tolerances; return (and write) tolerance.json.

    Parameters
    ----------
    design : Design
    mesh_path : path
        reflector.stl (.3mf, ...) or reflector.step, box frame.
    photons, samples, seed : int, optional
        Override `[tolerance]` photons (per case), samples (random parts), seed.
    out_dir : path, optional
        Where tolerance.json goes (default: next to the mesh).
    write : bool
        Write tolerance.json (atomically).
    progress : callable, optional
        ``progress(done, total)`` after each traced part.

    Raises
    ------
    InputError
        Unreadable part, bad photons / samples / seed.
    """
    for name, value, low in (("--photons", photons, 1), ("--samples", samples, 0), ("--seed", seed, 0)):
        if value is not None and value < low:
            raise InputError("command line", name, f"must be >= {low}, got {value}")
    if photons is None and settings_of(design).photons < 1:
        raise InputError(design.path, "tolerance.photons", "is 0 (the analysis is off): give --photons")
    t0 = time.perf_counter()
    path = Path(mesh_path)
    mesh, fmt, geometry = load(design, path)
    load_s = time.perf_counter() - t0
    doc = run_analysis(design, mesh, path, fmt, geometry, photons=photons, samples=samples, seed=seed,
                       progress=progress)
    doc["timings_s"]["load"] = load_s
    if write:
        target = Path(out_dir) if out_dir is not None else path.parent
        write_json(target / DOCUMENT, doc)
        log.info("wrote %s", target / DOCUMENT)
    return doc


def verify_tolerance(design, mesh, path: Path, fmt: str, geometry: dict | None):
    """The analysis `pipeline verify` makes: (document or None, check record or None).

    Only for a design with a `[tolerance]` section whose ``photons`` is not 0.
    A section that sets a threshold with ``photons = 0`` gets a check that did
    not run (its reason recorded), never a silent pass.
    """
    s = design.tolerance
    if s is None:
        return None, None
    if s.photons < 1:
        if not s.checked:
            return None, None
        return None, {"value": None, "limit": None, "pass": None, "status": "not run", "unit": "efficiency",
                      "rule": "", "skipped": "[tolerance] photons = 0: the analysis was not run"}
    doc = run_analysis(design, mesh, Path(path), fmt, geometry)
    return doc, doc.get("check")
