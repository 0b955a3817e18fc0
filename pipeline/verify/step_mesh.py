"""A STEP file as a triangle mesh: OCP tessellation at an absolute tolerance (mm).

`BRepMesh_IncrementalMesh` meshes every face so that no point of a triangle
is farther than `tolerance` mm from the exact surface; faces sharing an edge
share that edge's nodes, so after merging coincident vertices a closed B-rep
gives a closed mesh.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from pipeline.errors import InputError

log = logging.getLogger(__name__)

#: Angular deflection of the tessellation, radians (the linear one is the
#: absolute tolerance; this only refines strongly curved small faces).
ANGULAR_DEFLECTION = 0.1
#: Vertices of neighbouring faces closer than this are one vertex, mm.
MERGE_MM = 1e-6


def read_step_shape(path: str | Path):
    """Read a STEP file into one OCP shape; InputError when it is not a readable STEP."""
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.STEPControl import STEPControl_Reader

    source = str(path)
    if not Path(path).is_file():
        raise InputError(source, None, "no such STEP file")
    reader = STEPControl_Reader()
    try:
        status = reader.ReadFile(source)
    except Exception as exc:  # OCP raises Standard_Failure subclasses for garbage
        raise InputError(source, None, f"not a readable STEP file ({type(exc).__name__}: {exc})") from None
    if status != IFSelect_RetDone:
        raise InputError(source, None, "not a readable STEP file")
    if reader.TransferRoots() == 0:
        raise InputError(source, None, "STEP file holds no shape")
    shape = reader.OneShape()
    if shape is None or shape.IsNull():
        raise InputError(source, None, "STEP file holds no shape")
    return shape


def tessellate(shape, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of an OCP shape: vertices (v, 3) float64 mm, faces (f, 3) int64, outward winding."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepMesh import BRepMesh_IncrementalMesh
    from OCP.TopAbs import TopAbs_FACE, TopAbs_REVERSED
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS

    BRepMesh_IncrementalMesh(shape, float(tolerance), False, ANGULAR_DEFLECTION, True)
    verts, tris, offset = [], [], 0
    explorer = TopExp_Explorer(shape, TopAbs_FACE)
    while explorer.More():
        face = TopoDS.Face(explorer.Current())
        explorer.Next()
        loc = TopLoc_Location()
        poly = BRep_Tool.Triangulation_s(face, loc)
        if poly is None:
            continue
        trsf = loc.Transformation()
        n = poly.NbNodes()
        pts = np.empty((n, 3))
        for i in range(1, n + 1):
            p = poly.Node(i).Transformed(trsf)
            pts[i - 1] = (p.X(), p.Y(), p.Z())
        m = poly.NbTriangles()
        tri = np.empty((m, 3), np.int64)
        for i in range(1, m + 1):
            a, b, c = poly.Triangle(i).Get()
            tri[i - 1] = (a, b, c)
        tri -= 1
        if face.Orientation() == TopAbs_REVERSED:
            tri = tri[:, [0, 2, 1]]
        verts.append(pts)
        tris.append(tri + offset)
        offset += n
    if not tris:
        return np.empty((0, 3)), np.empty((0, 3), np.int64)
    return np.concatenate(verts), np.concatenate(tris)


def load_step_mesh(path: str | Path, tolerance: float):
    """The STEP part as a `trimesh.Trimesh` (coincident vertices merged), box frame, mm.

    Raises
    ------
    InputError
        Not a readable STEP file, or one without faces.
    """
    import trimesh

    shape = read_step_shape(path)
    v, f = tessellate(shape, tolerance)
    if len(f) == 0:
        raise InputError(str(path), None, "STEP shape has no faces to tessellate")
    mesh = trimesh.Trimesh(vertices=v, faces=f, process=False)
    mesh.merge_vertices(digits_vertex=int(-np.log10(MERGE_MM)))
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    log.info("%s: %d triangles at %.3g mm", path, len(mesh.faces), tolerance)
    return mesh
