"""Mesh exports: binary STL (trimesh), 3MF (mm), the print-oriented copy.

Each function returns the file's bytes; the stage writes them atomically.
"""

from __future__ import annotations

import numpy as np


def stl_bytes(mesh) -> bytes:
    """Binary STL (units: mm, as the coordinates)."""
    from trimesh.exchange.stl import export_stl

    data = export_stl(mesh)
    if len(data) != 84 + 50 * len(mesh.faces):
        raise RuntimeError("binary STL has the wrong size")  # trimesh contract broken
    return data


_CONTENT_TYPES = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
    '<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
    '<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>'
    "</Types>")
_RELS = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
    '<Relationship Target="/3D/3dmodel.model" Id="rel0" '
    'Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>'
    "</Relationships>")


#: The date of every entry of a 3MF package: the zip format's epoch.
ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def threemf_bytes(mesh, name: str = "reflector") -> bytes:
    """A 3MF package (core spec, ``unit="millimeter"``): one object, one build item.

    trimesh's own `export_3MF` needs lxml, which the project does not depend
    on; this writer uses only the standard library and writes the same
    structure (17 significant digits, so it round-trips exactly).  Every entry
    is dated ZIP_DATE, so the package's bytes depend on the mesh alone.
    """
    import io
    import zipfile

    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    # one C-level format call per block (17 significant digits round-trip a double)
    verts = ('<vertex x="%.17g" y="%.17g" z="%.17g"/>' * len(v)) % tuple(v.ravel().tolist())
    tris = ('<triangle v1="%d" v2="%d" v3="%d"/>' * len(f)) % tuple(f.ravel().tolist())
    model = (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<model unit="millimeter" xml:lang="en-US" '
        'xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02">'
        f'<resources><object id="1" name="{name}" type="model"><mesh>'
        f"<vertices>{verts}</vertices><triangles>{tris}</triangles>"
        '</mesh></object></resources><build><item objectid="1"/></build></model>')
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name_in_zip, text in (("[Content_Types].xml", _CONTENT_TYPES), ("_rels/.rels", _RELS),
                                  ("3D/3dmodel.model", model)):
            # the zip's own epoch, not the time of writing: the same mesh, the same bytes
            entry = zipfile.ZipInfo(name_in_zip, date_time=ZIP_DATE)
            entry.external_attr = 0o644 << 16
            z.writestr(entry, text, compress_type=zipfile.ZIP_DEFLATED, compresslevel=5)
    return buf.getvalue()


def read_3mf(data: bytes) -> tuple[np.ndarray, np.ndarray, str]:
    """(vertices (n, 3), faces (m, 3), unit) of the first object of a 3MF package."""
    import io
    import xml.etree.ElementTree as ET
    import zipfile

    with zipfile.ZipFile(io.BytesIO(data)) as z:
        root = ET.fromstring(z.read("3D/3dmodel.model"))
    ns = {"m": root.tag[1:].split("}")[0]}
    mesh = root.find("m:resources/m:object/m:mesh", ns)
    v = np.array([[float(e.get(k)) for k in "xyz"] for e in mesh.find("m:vertices", ns)])
    f = np.array([[int(e.get(k)) for k in ("v1", "v2", "v3")] for e in mesh.find("m:triangles", ns)])
    return v, f, root.get("unit")


def print_transform(mesh, back: str) -> tuple[np.ndarray, str]:
    """4x4 box frame -> print frame: optical face up, resting on the bed at z = 0.

    Rotation by 180 degrees about x (x, y, z) -> (x, -y, -z), then a shift
    that puts the bounding box's minimum corner at the origin.
    """
    T = np.diag([1.0, -1.0, -1.0, 1.0])
    v = mesh.vertices @ T[:3, :3].T
    T[:3, 3] = -v.min(axis=0)
    rests_on = "the flat back" if back == "flat" else "the flange top (and any higher point of the back)"
    return T, rests_on


def transformed(mesh, T: np.ndarray):
    m = mesh.copy()
    m.apply_transform(T)
    return m
