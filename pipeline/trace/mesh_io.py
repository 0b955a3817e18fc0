"""Reading a reflector mesh file for the mesh engine, with clear errors."""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import InputError


def load_reflector_mesh(path: str | Path):
    """Load any mesh trimesh reads (STL, 3MF, OBJ, PLY, ...) as one `trimesh.Trimesh`.

    Raises
    ------
    InputError
        The file is missing, unreadable, not a mesh, or has no triangles.
    """
    import trimesh

    source = str(path)
    if not Path(path).is_file():
        raise InputError(source, None, "no such mesh file")
    try:
        mesh = trimesh.load(source, force="mesh")
    except Exception as exc:  # trimesh raises many types for garbage input
        raise InputError(source, None, f"not a readable mesh ({type(exc).__name__}: {exc})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(source, None, "holds no triangles")
    return mesh
