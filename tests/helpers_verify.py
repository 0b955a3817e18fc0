"""Fixtures of the verification tests: small real parts from the geometry stage, and defects.

Parts are made by `pipeline.geometry.stage.shape` (the public geometry
function), so the tests verify what the pipeline really exports.  The
defects (a punched hole, a drilled hole, a shift) are applied to the real
part with trimesh / manifold3d.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pipeline.design import load_design
from pipeline.surface_io import Heightfield

#: A 20 x 20 x 10 mm cell, a 4 x 4 mm sensor in the middle of the window, a
#: parallel beam: a paraboloid z = f - r^2 / (4 f), f = 9 mm, focuses it on
#: the sensor (corners at z = 3.4 mm).
W = D = 20.0
H = 10.0
F = 9.0

DESIGN = """\
name = "verify-test"

[box]
width = 20.0
depth = 20.0
height = 10.0

[sensor]
face = "window"
center = [10.0, 10.0]
size = [4.0, 4.0]

[source]
kind = "parallel"

[optics]
max_reflections = 20

[geometry]
efficiency_photons = 4000
{geometry}

[verify]
photons = 4000
{verify}
"""


def write_design(folder: Path, geometry: str = "", verify: str = "", name: str = "design.toml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(DESIGN.format(geometry=geometry, verify=verify))
    return path


def paraboloid(n: int = 16) -> Heightfield:
    c = W / 2
    return Heightfield.from_function(W, D, n, n, lambda X, Y: F - ((X - c) ** 2 + (Y - c) ** 2) / (4 * F))


def make_part(folder: Path, geometry: str = "", verify: str = "", n: int = 16) -> tuple[Path, object]:
    """Shape the paraboloid part into `folder` (with its design.toml); return (design path, design)."""
    from pipeline.geometry.stage import shape

    path = write_design(folder, geometry, verify)
    design = load_design(path)
    shape(design, paraboloid(n), folder, source="paraboloid")
    # the optimiser's claim, as `pipeline optimize` writes it next to the part
    geo = json.loads((folder / "geometry.json").read_text())
    opt = geo["efficiency"]["optimised"]
    (folder / "surface.json").write_text(json.dumps({"design": design.name, **opt, "seed": 1}))
    return path, design


def load_stl(path: Path):
    import trimesh

    return trimesh.load(str(path), force="mesh")


def save_stl(mesh, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(mesh.export(file_type="stl"))
    return path


def punched(mesh, centre=(W / 2 + 3, D / 2 + 2), radius: float = 1.5):
    """The part with the optical-face triangles near `centre` removed: an open mesh."""
    m = mesh.copy()
    c = m.triangles_center
    near = (np.hypot(c[:, 0] - centre[0], c[:, 1] - centre[1]) < radius) & (m.face_normals[:, 2] < 0)
    assert near.any()
    m.update_faces(~near)
    m.remove_unreferenced_vertices()
    return m


def drilled(mesh, centre=(W / 2 + 3, D / 2 + 2), radius: float = 1.0):
    """The part with a vertical through-hole drilled at `centre` (still a closed solid)."""
    import manifold3d as mf
    import trimesh

    solid = mf.Manifold(mf.Mesh(vert_properties=np.asarray(mesh.vertices, np.float32),
                                tri_verts=np.asarray(mesh.faces, np.uint32)))
    tool = mf.Manifold.cylinder(40.0, radius, radius, 48).translate([centre[0], centre[1], -10.0])
    out = (solid - tool).to_mesh()
    return trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts))


def shifted(mesh, dx: float = 5.0):
    m = mesh.copy()
    m.apply_translation([dx, 0.0, 0.0])
    return m
