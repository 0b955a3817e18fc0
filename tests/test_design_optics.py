"""The real-optics keys of a design file (issue 9): what loads, and each mistake as
one line naming file and key, exit 2, nothing written."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli.main import main
from pipeline.design import load_design
from pipeline.errors import DesignError
from pipeline.surface_io import Heightfield, save_surface
from pipeline.trace.scene import Scene

from helpers import write_design

DESIGNS = Path(__file__).resolve().parents[1] / "designs"

CELL = """\
name = "optics-cell"

[box]
width = 100.0
depth = 80.0
height = 15.0

[[sensor]]
face = "y0"
center = [20.0, 7.5]
size = [6.0, 6.0]
efficiency = 0.4

[[sensor]]
face = "y0"
center = [60.0, 7.5]
size = [6.0, 6.0]
efficiency = 0.4
reflectivity = 0.1

[[sensor]]
face = "x1"
center = [40.0, 7.5]
size = [6.0, 6.0]

[source]
kind = "guide"

[optics]
max_reflections = 500
medium_index = 1.23
reflectivity = { reflector = 0.98, walls = 0.97, window = 1.0 }
diffuse = { reflector = 0.1, walls = 0.2, window = 0.0 }

[optics.window]
kind = "dichroic"
transmission = [[0.0, 0.84], [24.0, 0.85], [35.1, 0.02], [90.0, 0.02]]

[guide]
bottom = 2.0
thickness = 3.5
index = 1.58
attenuation_length = 3000.0
"""


def test_the_real_optics_keys_load_and_reach_the_scene(tmp_path):
    d = load_design(write_design(tmp_path, CELL))
    assert len(d.sensors) == 3 and d.sensor is d.sensors[0]
    assert d.sensors[1].reflectivity == 0.1 and d.sensors[2].efficiency == 1.0
    assert d.optics.diffuse.walls == 0.2 and d.optics.window.kind == "dichroic"
    assert d.guide.top == pytest.approx(5.5) and d.reflector_floor == pytest.approx(5.5)
    s = Scene.from_design(d)
    # plain attributes, for engines outside numba
    assert [x.face for x in s.sensors] == ["y0", "y0", "x1"]
    assert s.sensors[0].rect == (17.0, 23.0, 4.5, 10.5)
    assert s.transmission[2] == (35.1, 0.02) and s.medium_index == 1.23
    assert s.guide.index == 1.58 and s.guide.attenuation_length == 3000.0
    assert (s.r_walls, s.diffuse_walls, s.window, s.source) == (0.97, 0.2, "dichroic", "guide")


def test_defaults_are_the_papers_model(tmp_path):
    d = load_design(write_design(tmp_path))
    s = Scene.from_design(d)
    assert s.n_sensors == 1 and s.sensors[0].reflectivity == 0.0
    assert (s.diffuse_reflector, s.diffuse_walls, s.diffuse_window) == (0.0, 0.0, 0.0)
    assert s.window == "mirror" and s.guide is None and s.medium_index == 1.0


def test_infinite_attenuation_is_written_inf(tmp_path):
    text = CELL.replace("attenuation_length = 3000.0", "attenuation_length = inf")
    assert math.isinf(load_design(write_design(tmp_path, text)).guide.attenuation_length)
    text = CELL.replace("attenuation_length = 3000.0\n", "")
    assert math.isinf(load_design(write_design(tmp_path, text)).guide.attenuation_length)


def _edit(old: str, new: str) -> str:
    assert old in CELL, old
    return CELL.replace(old, new, 1)


BAD = {
    "sensor off its face": (_edit("center = [60.0, 7.5]", "center = [98.0, 7.5]"), "sensor[1].center"),
    "sensor above the walls": (_edit("center = [40.0, 7.5]", "center = [40.0, 13.0]"), "sensor[2].center"),
    "overlapping sensors": (_edit("center = [60.0, 7.5]", "center = [24.0, 9.0]"), "sensor[1]"),
    "sensor PDE out of range": (_edit("efficiency = 0.4", "efficiency = 1.4"), "sensor[0].efficiency"),
    "sensor reflectivity out of range": (_edit("reflectivity = 0.1", "reflectivity = -0.1"),
                                         "sensor[1].reflectivity"),
    "empty sensor array": ('name = "optics-cell"\nsensor = []\n'
                           + CELL.split("[[sensor]]")[0].replace('name = "optics-cell"\n', "")
                           + "[source]" + CELL.split("[source]")[1], "sensor"),
    "angles not increasing": (_edit("[24.0, 0.85], [35.1", "[36.0, 0.85], [35.1"),
                              "optics.window.transmission"),
    "T above 1": (_edit("[24.0, 0.85]", "[24.0, 1.85]"), "optics.window.transmission"),
    "T below 0": (_edit("[35.1, 0.02]", "[35.1, -0.02]"), "optics.window.transmission"),
    "table short of 90 degrees": (_edit("[90.0, 0.02]", "[75.0, 0.02]"), "optics.window.transmission"),
    "table not from 0 degrees": (_edit("[[0.0, 0.84]", "[[10.0, 0.84]"), "optics.window.transmission"),
    "row of three numbers": (_edit("[24.0, 0.85]", "[24.0, 0.85, 1.0]"), "optics.window.transmission"),
    "dichroic without a table": (_edit("transmission = [[0.0, 0.84], [24.0, 0.85], [35.1, 0.02], [90.0, 0.02]]\n", ""),
                                 "optics.window.transmission"),
    "a table for a mirror": (_edit('kind = "dichroic"', 'kind = "mirror"'), "optics.window.transmission"),
    "unknown window kind": (_edit('kind = "dichroic"', 'kind = "glass"'), "optics.window.kind"),
    "diffuse out of range": (_edit("walls = 0.2", "walls = 1.2"), "optics.diffuse.walls"),
    "medium index below 1": (_edit("medium_index = 1.23", "medium_index = 0.9"), "optics.medium_index"),
    "guide that does not fit": (_edit("thickness = 3.5", "thickness = 13.5"), "guide"),
    "guide on the window": (_edit("bottom = 2.0", "bottom = 0.0"), "guide.bottom"),
    "negative attenuation": (_edit("attenuation_length = 3000.0", "attenuation_length = -inf"),
                             "guide.attenuation_length"),
    "guide source without a guide": (CELL.split("[guide]")[0], "source.kind"),
    "typo in the guide": (_edit("index = 1.58", "indx = 1.58"), "guide.indx"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_optics_are_one_line_and_exit_2(case, tmp_path, capsys):
    text, key = BAD[case]
    path = write_design(tmp_path, text)
    with pytest.raises(DesignError) as err:
        load_design(path)
    if key:
        assert err.value.key == key, err.value.line()
    code = main(["trace", str(path), "--flat", "10", "--photons", "10"])
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0], captured.err
    assert (key is None or key in lines[0]) and "Traceback" not in captured.err
    assert captured.out == ""


def test_touching_sensors_are_not_overlapping(tmp_path):
    text = _edit("center = [60.0, 7.5]", "center = [26.0, 7.5]")   # shares the edge x = 23
    assert len(load_design(write_design(tmp_path, text)).sensors) == 3


@pytest.mark.parametrize("how", ["flat", "surface", "mesh"])
def test_a_reflector_dipping_into_the_guide_is_refused(how, tmp_path, capsys):
    from pipeline.trace.surface_mesh import heightfield_mesh

    design = write_design(tmp_path, CELL)   # guide top at 5.5 mm
    low = Heightfield.flat(100.0, 80.0, 5.0, 8, 8)
    if how == "flat":
        args = ["--flat", "5.5"]
    elif how == "surface":
        save_surface(tmp_path / "s.npz", low)
        args = ["--surface", str(tmp_path / "s.npz")]
    else:
        heightfield_mesh(low).export(tmp_path / "part.stl")
        args = ["--mesh", str(tmp_path / "part.stl")]
    code = main(["trace", str(design), *args, "--photons", "100"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "dips into the guide" in err
    assert main(["trace", str(design), "--flat", "5.6", "--photons", "100"]) == 0


def test_shape_refuses_a_surface_in_the_guide_and_writes_nothing(tmp_path, capsys):
    design = write_design(tmp_path, CELL)
    save_surface(tmp_path / "s.npz", Heightfield.flat(100.0, 80.0, 4.0, 8, 8))
    out = tmp_path / "part"
    assert main(["shape", str(design), "--surface", str(tmp_path / "s.npz"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "dips into the guide" in err and len(err.strip().splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("name", ["arapuca-cell", "xarapuca-cell"])
def test_the_realistic_designs_hold_physics_only_and_load(name):
    path = DESIGNS / f"{name}.toml"
    table = tomllib.loads(path.read_text())
    assert not {"surface", "ga", "geometry", "export", "verify"} & set(table)
    d = load_design(path)
    assert len(d.sensors) > 1 and d.optics.window.kind == "dichroic"
    assert all(s.efficiency == 0.4 for s in d.sensors)
    if name == "xarapuca-cell":
        assert d.guide is not None and d.source.kind == "guide"
        # every SiPM faces the guide's edge
        assert all(s.face in ("y0", "y1") and s.rect[2] < d.guide.bottom and s.rect[3] > d.guide.top
                   for s in d.sensors)


def test_every_committed_value_of_the_realistic_designs_is_cited():
    # Each physics value line of the realistic designs carries a comment naming its
    # source ([TAG]) or why it is ours; the header lists the tags.
    for name in ("arapuca-cell", "xarapuca-cell"):
        lines = (DESIGNS / f"{name}.toml").read_text().splitlines()
        header = "\n".join(ln for ln in lines if ln.startswith("#"))
        tags = set()
        for ln in lines:
            if "=" in ln and not ln.startswith(("#", "[", "name", "face", "kind")):
                comment = ln.split("#", 1)[1] if "#" in ln else ""
                previous = lines[lines.index(ln) - 1] if lines.index(ln) else ""
                assert comment or previous.startswith("#"), f"{name}: uncited value: {ln}"
                tags |= {t for t in ("[TDR]", "[ESR]", "[DICH]", "[SIPM]", "[LAR]", "[CELL]", "[PDS]") if t in ln}
        assert tags and all(t in header for t in tags)


def test_realistic_design_traces_and_its_fates_add_up(capsys):
    import json

    assert main(["trace", str(DESIGNS / "xarapuca-cell.toml"), "--flat", "8", "--photons", "3000",
                 "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    f = r["fates"]
    assert len(f["detected"]["by_sensor"]) == 12 and sum(f["detected"]["by_sensor"]) == r["detected"]
    total = f["detected"]["total"] + sum(f["escaped"].values()) + sum(f["absorbed"].values()) + f["lost_at_cap"]
    assert total == r["photons"] == 3000
    assert f["absorbed"]["guide"] > 0 and f["escaped"]["window"] > 0
    assert np.isclose(r["efficiency"], r["detected"] / 3000)


def test_the_optimiser_keeps_the_reflector_above_the_guide(tmp_path):
    from pipeline.ga.fabrication import FabricationLimits
    from pipeline.surface_io import load_surface

    design_path = write_design(tmp_path, CELL)   # guide top at 5.5 mm
    d = load_design(design_path)
    x, y = np.linspace(0, 100, 9), np.linspace(0, 80, 9)
    assert FabricationLimits.from_design(d, x, y).floor > d.guide.top
    out = tmp_path / "run"
    assert main(["optimize", str(design_path), "--out", str(out), "--optimizer", "ga", "--population", "4",
                 "--generations", "1", "--photons", "200", "--set", "ga.retrace_photons=2000",
                 "--set", "surface.nx=16", "--set", "surface.ny=16", "--set", "surface.modes=3", "--quiet"]) == 0
    hf = load_surface(out / "surface.npz", 100.0, 80.0, 15.0)
    assert hf.z.min() > d.guide.top
