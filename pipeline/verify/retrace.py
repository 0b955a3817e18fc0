"""Re-trace an exported part in the box frame: the mesh engine (Embree) or Geant4."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pipeline.trace.result import TraceResult

ENGINES = ("mesh", "geant4")
TRAP_GDML = "trap.gdml"


def retrace(design, mesh, photons: int, seed: int, engine: str = "mesh",
            mesh_path: Path | None = None, progress=None) -> TraceResult:
    """Efficiency of the trap whose reflector is `mesh` (any triangles, box frame, mm).

    The whole part is traced (flange, lip and all).  ``engine="mesh"``: the walls
    and window are the analytic planes of the design's box.  ``engine="geant4"``:
    the trap.gdml that `pipeline shape` wrote next to the part when it is that
    part's (geometry.json's checksums) and carries the design's optics, so the
    file a Geant4 user gets is the file checked; otherwise one written from
    `mesh` for this check.  ``result.extra["gdml"]`` says which.
    """
    if engine == "geant4":
        return _retrace_geant4(design, mesh, photons, seed, mesh_path)
    from pipeline.trace.mesh import MeshScene, trace_mesh
    from pipeline.trace.scene import Scene

    scene = Scene.from_design(design)
    ms = MeshScene(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64))
    try:
        return trace_mesh(scene, ms, int(photons), int(seed), progress=progress)
    finally:
        ms.close()


def shaped_trap(design, mesh_path: Path | None) -> Path | None:
    """The trap.gdml next to the part, when geometry.json vouches for both files and the optics match."""
    import hashlib

    from pipeline.geometry.gdml import DICHROIC_SUFFIX, design_tables, dichroic_table, is_dichroic, surface_tables

    if mesh_path is None:
        return None
    folder = Path(mesh_path).parent
    trap, geometry = folder / TRAP_GDML, folder / "geometry.json"
    if not trap.is_file() or not geometry.is_file():
        return None
    try:
        files = json.loads(geometry.read_text(encoding="utf-8")).get("files", {})
    except (OSError, ValueError):
        return None
    sums = {entry.get("file"): entry.get("sha256") for entry in files.values() if isinstance(entry, dict)}

    def sha(path: Path) -> str:
        return hashlib.sha256(path.read_bytes()).hexdigest()

    if sums.get(TRAP_GDML) != sha(trap) or sums.get(Path(mesh_path).name) != sha(Path(mesh_path)):
        return None
    if surface_tables(trap) != design_tables(design):
        return None
    if is_dichroic(design):
        table = trap.with_suffix(DICHROIC_SUFFIX)
        if not table.is_file() or table.read_bytes() != dichroic_table(design):
            return None
    return trap


def _retrace_geant4(design, mesh, photons: int, seed: int, mesh_path: Path | None) -> TraceResult:
    import tempfile

    from pipeline.errors import InputError
    from pipeline.geant4 import runtime
    from pipeline.geant4.engine import trace_gdml, write_trap

    runtime.require()
    trap = shaped_trap(design, mesh_path)
    if trap is not None:
        result = trace_gdml(design, trap, int(photons), int(seed))
        result.extra["gdml_source"] = "written by pipeline shape next to the part (checksums in geometry.json)"
        return result
    with tempfile.TemporaryDirectory(prefix="pipeline-trap-") as tmp:
        try:
            gdml = write_trap(design, mesh, Path(tmp) / TRAP_GDML)
        except ValueError as exc:   # not a closed solid: a G4TessellatedSolid must be one
            raise InputError(str(mesh_path or "mesh"), None, f"geant4 traces closed solids only: {exc}") from None
        result = trace_gdml(design, gdml, int(photons), int(seed))
    result.extra["gdml"] = None
    result.extra["gdml_source"] = "written from the part for this check (no matching trap.gdml next to it)"
    return result
