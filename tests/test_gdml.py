"""GDML of the reflector and the trap: well-formed, closed, in the box frame, and read by Geant4."""

from __future__ import annotations

import dataclasses
import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import trimesh

from pipeline.cli.main import main
from pipeline.design import design_from_dict
from pipeline.geometry import gdml
from pipeline.surface_io import Heightfield, save_surface

from helpers_geant4 import g4_inspect, needs_geant4

CELL = {
    "name": "gdml-cell",
    "box": {"width": 30.0, "depth": 24.0, "height": 10.0},
    "sensor": {"face": "x0", "center": [12.0, 4.0], "size": [3.0, 3.0], "efficiency": 0.4},
    "source": {"kind": "isotropic"},
    "optics": {"reflectivity": {"reflector": 0.97, "walls": 0.9, "window": 0.8}},
    "geometry": {"efficiency_photons": 0},
    "export": {"step": False},
}


def cell(**changes):
    data = json.loads(json.dumps(CELL))
    for key, value in changes.items():
        data[key] = value
    return design_from_dict(data)


def surface(n=12):
    return Heightfield.from_function(30.0, 24.0, n, n, lambda X, Y: 9.0 - 0.01 * ((X - 15) ** 2 + (Y - 12) ** 2))


def _parse(data: bytes) -> ET.Element:
    root = ET.fromstring(data)
    assert root.tag == "gdml"
    assert [c.tag for c in root] == ["define", "materials", "solids", "structure", "setup"]
    # every defined thing (a <property> names the table it uses, not itself)
    names = [e.get("name") for section in root for e in section.iter()
             if e.get("name") and e.tag != "property"]
    assert len(names) == len(set(names)), "GDML names must be unique (references resolve by name)"
    known = set(names)
    for e in root.iter():
        for attr in ("ref", "surfaceproperty", "vertex1", "vertex2", "vertex3"):
            if e.get(attr) is not None:
                assert e.get(attr) in known, f"{e.tag} {attr}={e.get(attr)} resolves to nothing"
    return root


def _tessellated_mesh(root: ET.Element, name: str) -> trimesh.Trimesh:
    pos = {e.get("name"): [float(e.get(a)) for a in "xyz"] for e in root.find("define").iter("position")}
    solid = next(s for s in root.find("solids") if s.get("name") == name)
    keys = [[t.get(f"vertex{k}") for k in (1, 2, 3)] for t in solid.iter("triangular")]
    index = {}
    for tri in keys:
        for k in tri:
            index.setdefault(k, len(index))
    vertices = np.array([pos[k] for k in index])
    faces = np.array([[index[k] for k in tri] for tri in keys])
    return trimesh.Trimesh(vertices, faces, process=False)


def test_heightfield_trap_is_closed_tiles_in_the_box_frame():
    design, hf = cell(), surface(20)
    root = _parse(gdml.heightfield_trap_gdml(design, hf, tile_cells=8))
    tiles = [s.get("name") for s in root.find("solids") if s.tag == "tessellated"]
    assert len(tiles) == 9                                   # 19 cells per axis in tiles of 8: 3 x 3
    total = 0.0
    for name in tiles:
        m = _tessellated_mesh(root, name)
        assert m.is_watertight and m.is_winding_consistent and m.volume > 0   # facets outward
        total += m.volume
    # the solid between the surface and the lid: the lid's box less what lies below the surface
    cells = trimesh.Trimesh(*gdml.heightfield_solid(hf, design.box.height + gdml.LID_MM), process=False)
    assert total == pytest.approx(cells.volume, rel=1e-12)
    # the optical face: the kernel's triangulation at the surface's heights, exactly (float64 repr)
    zs = {float(e.get("z")) for e in root.find("define").iter("position")}
    assert set(np.round(hf.z.ravel(), 12)) <= {round(z, 12) for z in zs}


def test_trap_optics_come_from_the_design():
    design = cell()
    data = gdml.trap_gdml(design, *gdml.heightfield_solid(surface(), 11.0))
    root = _parse(data)
    surfaces = {s.get("name"): s for s in root.find("solids").iter("opticalsurface")}
    assert set(surfaces) == {"reflector_surface", "wall_surface", "window_surface", "sensor_0_surface"}
    for s in surfaces.values():
        assert (s.get("model"), s.get("finish"), s.get("type")) == ("unified", "polished", "dielectric_metal")
    skins = {k.find("volumeref").get("ref"): k.get("surfaceproperty") for k in root.find("structure").iter("skinsurface")}
    assert skins["wall_x0"] == skins["wall_y1"] == "wall_surface" and skins["window"] == "window_surface"
    assert skins["sensor_0"] == "sensor_0_surface"
    assert all(v == "reflector_surface" for k, v in skins.items() if k.startswith("reflector"))
    # every table reads back with the design's numbers
    path_tables = gdml.design_tables(design)
    assert path_tables == {"reflector_surface_REFLECTIVITY": 0.97, "wall_surface_REFLECTIVITY": 0.9,
                           "window_surface_REFLECTIVITY": 0.8, "sensor_0_surface_REFLECTIVITY": 0.0,
                           "sensor_0_surface_EFFICIENCY": 0.4}


def test_sensor_sits_in_a_notch_flush_with_its_wall():
    for face, centre in (("x0", [12.0, 4.0]), ("y1", [15.0, 4.0]), ("window", [15.0, 12.0])):
        design = cell(sensor={"face": face, "center": centre, "size": [3.0, 3.0]})
        boxes = {b.name: b for b in gdml.trap_boxes(design)}
        sensor = boxes["sensor_0"]
        holder = boxes["window" if face == "window" else f"wall_{face}"]
        assert len(holder.notches) == 1
        axis = {"x0": 0, "y1": 1, "window": 2}[face]
        face_coord = {"x0": 0.0, "y1": 24.0, "window": 0.0}[face]
        inner = sensor.hi[axis] if face in ("x0", "window") else sensor.lo[axis]
        assert inner == face_coord                          # the sensor's face is the wall's face
        assert sum(len(b.notches) for b in boxes.values()) == 1


def test_open_mesh_is_refused():
    v, f = gdml.heightfield_solid(surface(), 11.0)
    with pytest.raises(ValueError, match="not a closed solid"):
        gdml.trap_gdml(cell(), v, f[:-1])
    flipped = f.copy()
    flipped[0] = flipped[0, ::-1]
    with pytest.raises(ValueError, match="wound consistently"):
        gdml.closed_outward(v, flipped)


def test_mesh_tiles_are_closed_and_add_up():
    v, f = gdml.heightfield_solid(surface(40), 11.0)
    whole = trimesh.Trimesh(v, f, process=False)
    tiles = gdml.mesh_tiles(v, f, per_tile=1000)
    assert len(tiles) == 9                                  # ceil(sqrt(6552 / 1000)) = 3 per axis
    parts = [trimesh.Trimesh(pv, pf, process=False) for pv, pf in tiles]
    assert all(p.is_watertight and p.volume > 0 for p in parts)
    assert sum(p.volume for p in parts) == pytest.approx(whole.volume, rel=1e-6)


def test_a_part_whose_float32_tiles_come_out_a_millionth_short_still_tiles():
    """manifold3d cuts in float32: a user's V valley on a zoo box (seed 34's
    lambertian-window-1, 96 x 96 nodes) came out 1.2e-6 short of the part with every tile
    there, and the 1e-6 check crashed `pipeline shape` with a RuntimeError."""
    from pipeline.geometry.stage import build_part

    W, D, H = 136.14292350808847, 85.63133780549781, 58.52330154350291
    design = design_from_dict({
        "name": "valley", "box": {"width": W, "depth": D, "height": H},
        "sensor": {"face": "window", "center": [84.26036593040696, 48.736544119951596],
                   "size": [10.13896084936499, 10.13896084936499]},
        "source": {"kind": "lambertian"}, "geometry": {"efficiency_photons": 0}})
    hf = Heightfield.from_function(W, D, 96, 96, lambda X, Y: np.clip(
        0.2 * H + 0.8 * H * np.abs((X - W / 2) / (W / 2)), 0.0, H))
    part = build_part(design, hf)
    v, f = np.asarray(part.mesh.vertices), np.asarray(part.mesh.faces)
    tiles = gdml.mesh_tiles(v, f)
    assert len(tiles) == 4
    total = sum(trimesh.Trimesh(pv, pf, process=False).volume for pv, pf in tiles)
    assert total == pytest.approx(part.mesh.volume, rel=gdml.TILE_VOLUME_RTOL)


@pytest.fixture(scope="module")
def shaped(tmp_path_factory):
    root = tmp_path_factory.mktemp("gdml-shape")
    (root / "design.toml").write_text(_toml(CELL))
    save_surface(root / "surface.npz", surface(16))
    code = main(["shape", str(root / "design.toml"), "--surface", str(root / "surface.npz"),
                 "--out", str(root / "out")])
    return code, root / "out"


def _toml(data: dict) -> str:
    lines = [f'name = "{data["name"]}"']

    def value(v):
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        return json.dumps(v)

    for section, table in data.items():
        if section == "name":
            continue
        lines.append(f"[{section}]")
        lines += [f"{k} = {value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def test_shape_writes_both_gdml_files(shaped):
    code, out = shaped
    assert code == 0
    info = json.loads((out / "geometry.json").read_text())
    assert {"gdml", "trap_gdml"} <= set(info["files"])
    part = trimesh.load(out / "reflector.stl")
    root = _parse((out / "reflector.gdml").read_bytes())
    m = _tessellated_mesh(root, "reflector_solid")
    assert m.is_watertight and m.volume == pytest.approx(part.volume, rel=1e-6)   # the part, outward
    assert len(m.faces) == len(part.faces)
    trap = _parse((out / "trap.gdml").read_bytes())
    pieces = [s.get("name") for s in trap.find("solids") if s.tag == "tessellated"]
    volume = sum(_tessellated_mesh(trap, p).volume for p in pieces)
    assert volume == pytest.approx(part.volume, rel=1e-6)                       # the tiles are the part
    assert not list(out.glob(".*tmp*"))                                         # no temporaries left


def test_gdml_can_be_switched_off(tmp_path):
    (tmp_path / "design.toml").write_text(_toml(CELL | {"export": {"step": False, "gdml": False}}))
    save_surface(tmp_path / "surface.npz", surface(12))
    assert main(["shape", str(tmp_path / "design.toml"), "--surface", str(tmp_path / "surface.npz"),
                 "--out", str(tmp_path / "out")]) == 0
    assert not (tmp_path / "out" / "reflector.gdml").exists()
    assert not (tmp_path / "out" / "trap.gdml").exists()
    assert (tmp_path / "out" / "reflector.stl").exists()


@needs_geant4
def test_geant4_reads_reflector_gdml_with_its_surface(shaped):
    _, out = shaped
    seen = g4_inspect(out / "reflector.gdml")
    part = trimesh.load(out / "reflector.stl")
    r = seen["volumes"]["reflector"]
    assert r["solid"] == "G4TessellatedSolid" and r["facets"] == len(part.faces)
    assert r["surface"]["name"] == "reflector_surface"
    assert (r["surface"]["model"], r["surface"]["finish"], r["surface"]["type"]) == \
        ("unified", "polished", "dielectric_metal")
    assert r["surface"]["properties"] == {"REFLECTIVITY": 0.97}
    assert seen["volumes"]["world"]["RINDEX"] == 1.0


@needs_geant4
def test_geant4_reads_trap_gdml_with_every_surface(shaped):
    _, out = shaped
    seen = g4_inspect(out / "trap.gdml")
    v = seen["volumes"]
    tiles = [k for k in v if k.startswith("reflector_")]
    assert seen["daughters"] == 6 + len(tiles) and seen["skin_surfaces"] == 6 + len(tiles)
    assert sum(v[k]["facets"] for k in tiles) > 0
    assert all(v[k]["surface"]["properties"] == {"REFLECTIVITY": 0.97} for k in tiles)
    assert v["wall_x0"]["solid"] == "G4SubtractionSolid"          # the sensor's notch
    assert v["wall_x1"]["surface"]["properties"] == {"REFLECTIVITY": 0.9}
    assert v["window"]["surface"]["properties"] == {"REFLECTIVITY": 0.8}
    assert v["sensor_0"]["surface"]["properties"] == {"REFLECTIVITY": 0.0, "EFFICIENCY": 0.4}


def test_surface_tables_read_back(shaped):
    _, out = shaped
    assert gdml.surface_tables(out / "trap.gdml") == gdml.design_tables(cell())
    other = dataclasses.replace(cell().optics.reflectivity, walls=0.5)
    assert gdml.design_tables(cell().replace(optics=dataclasses.replace(cell().optics, reflectivity=other))) \
        != gdml.surface_tables(out / "trap.gdml")


@needs_geant4
def test_the_documented_loading_example_runs(shaped):
    import subprocess
    import sys
    from pathlib import Path

    from pipeline.geant4 import runtime

    _, out = shaped
    example = Path(__file__).resolve().parents[1] / "docs" / "examples" / "load_gdml.py"
    res = subprocess.run([sys.executable, str(example), str(out / "trap.gdml"), str(out / "reflector.gdml")],
                         capture_output=True, text=True, env=runtime.worker_environment(), timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "sensor_0_pv" in res.stdout and "reflector tiles" in res.stdout
    assert "REFLECTIVITY 0.97" in res.stdout
