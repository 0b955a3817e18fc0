"""Reading a reflector mesh file for the mesh engine, with clear errors."""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import InputError


def load_reflector_mesh(path: str | Path):
    """Load any mesh trimesh reads (STL, OBJ, PLY, ...) or a 3MF as one `trimesh.Trimesh`.

    Raises
    ------
    InputError
        The file is missing, unreadable, not a mesh, or has no triangles.
    """
    import trimesh

    source = str(path)
    if not Path(path).is_file():
        raise InputError(source, None, "no such mesh file")
    if Path(path).suffix.lower() == ".3mf":
        return _load_3mf(Path(path))
    try:
        mesh = trimesh.load(source, force="mesh")
    except Exception as exc:  # trimesh raises many types for garbage input
        raise InputError(source, None, f"not a readable mesh ({type(exc).__name__}: {exc})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(source, None, "holds no triangles")
    return mesh


#: 3MF units (the core spec's `unit` attribute) in mm.
UNITS_3MF = {"micron": 1e-3, "millimeter": 1.0, "centimeter": 10.0, "inch": 25.4, "foot": 304.8, "meter": 1000.0}


def _load_3mf(path: Path):
    """A 3MF package's mesh in mm, read with the standard library.

    trimesh reads 3MF only with lxml, which the project does not depend on;
    this reads the core-spec structure `pipeline shape` writes (the first
    object's mesh, its `unit` converted to mm).
    """
    import trimesh

    from pipeline.geometry.export_mesh import read_3mf

    try:
        v, f, unit = read_3mf(path.read_bytes())
    except Exception as exc:  # zipfile / XML / missing elements: not a 3MF package we can read
        raise InputError(str(path), None, f"not a readable 3MF package ({type(exc).__name__}: {exc})") from None
    unit = unit or "millimeter"
    if unit not in UNITS_3MF:
        raise InputError(str(path), None, f"unknown 3MF unit {unit!r} (known: {', '.join(UNITS_3MF)})")
    if len(f) == 0 or v.ndim != 2 or f.ndim != 2:
        raise InputError(str(path), None, "holds no triangles")
    if f.min() < 0 or f.max() >= len(v):
        raise InputError(str(path), None, "triangles index vertices that do not exist")
    return trimesh.Trimesh(v * UNITS_3MF[unit], f, process=False)
