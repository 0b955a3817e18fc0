"""The design-file contract: a minimal design loads; each class of mistake is
one line naming file and key, exit code 2, through the CLI's main()."""

from __future__ import annotations

import dataclasses

import pytest

from pipeline.cli.main import main
from pipeline.design import load_design
from pipeline.errors import DesignError
from pipeline.ga.settings import grid_nodes, override_sections

from helpers import MINIMAL_DESIGN, write_design


def test_minimal_design_loads_with_defaults(tmp_path):
    d = load_design(write_design(tmp_path))
    assert d.name == "test-cell"
    assert (d.box.width, d.box.depth, d.box.height) == (100.0, 80.0, 15.0)
    assert d.sensor.face == "x0" and d.sensor.center == (40.0, 7.5)
    assert d.optics.max_reflections == 50
    assert d.optics.reflectivity.walls == 1.0
    assert d.sensor.efficiency == 1.0
    # stage sections are optional, with defaults
    assert d.ga.population == 200
    assert (d.surface.nx, d.surface.ny) == (0, 0)      # the default grid, resolved per design
    assert grid_nodes(d) == (64, 64)


def test_a_parallel_beam_on_a_wall_sensor_gets_the_portfolios_finer_grid_and_every_other_run_keeps_64(tmp_path):
    # the facets of a 64 x 64 grid decide a directed beam's resonances on a wall sensor (docs/optimizer.md)
    parallel = override_sections(load_design(write_design(tmp_path, MINIMAL_DESIGN.replace(
        'kind = "isotropic"', 'kind = "parallel"'))), [])
    assert grid_nodes(parallel) == (128, 103)           # 100 x 80 mm: square cells, 127 / 100 per mm
    assert grid_nodes(override_sections(parallel, ["ga.optimizer='ga'"])) == (64, 64)   # the paper's
    assert grid_nodes(override_sections(parallel, ["ga.optimizer='cmaes'"])) == (64, 64)
    assert grid_nodes(override_sections(parallel, ["surface.nx=40"])) == (40, 103)      # a set side stays
    flat = parallel.replace(box=dataclasses.replace(parallel.box, width=60.0, depth=360.0))
    assert grid_nodes(flat) == (64, 128)                # 6:1: the short side keeps at least 64
    assert grid_nodes(parallel.replace(source=dataclasses.replace(parallel.source, kind="lambertian"))) == (64, 64)
    window = dataclasses.replace(parallel.sensor, face="window", center=(50.0, 40.0))
    assert grid_nodes(parallel.replace(sensors=(window,))) == (64, 64)   # a paraboloid's focus: no facets


def test_only_contract_keys_is_valid(tmp_path):
    text = "\n".join(line for line in MINIMAL_DESIGN.splitlines()
                     if not line.startswith(("[optics]", "max_reflections", "reflectivity")))
    d = load_design(write_design(tmp_path, text))
    assert d.optics.max_reflections == 50


def _edit(old: str, new: str) -> str:
    assert old in MINIMAL_DESIGN
    return MINIMAL_DESIGN.replace(old, new)


BAD = {
    "unknown top-level key": ("colour = 'red'\n" + MINIMAL_DESIGN, "colour"),
    "typo in a key": (_edit("height = 15.0", "hieght = 15.0"), "box.hieght"),
    "typo in a stage section": (MINIMAL_DESIGN + "\n[ga]\npopulaton = 10\n", "ga.populaton"),
    "wrong type": (_edit("width = 100.0", 'width = "wide"'), "box.width"),
    "bool is not a number": (_edit("width = 100.0", "width = true"), "box.width"),
    "negative size": (_edit("depth = 80.0", "depth = -80.0"), "box.depth"),
    "bad enum": (_edit('kind = "isotropic"', 'kind = "laser"'), "source.kind"),
    "bad face": (_edit('face = "x0"', 'face = "ceiling"'), "sensor.face"),
    "sensor outside its face": (_edit("center = [40.0, 7.5]", "center = [78.0, 7.5]"), "sensor.center"),
    "sensor above the walls": (_edit("center = [40.0, 7.5]", "center = [40.0, 14.0]"), "sensor.center"),
    "wrong list length": (_edit("size = [6.0, 6.0]", "size = [6.0]"), "sensor.size"),
    "reflectivity out of range": (_edit("walls = 1.0", "walls = 1.5"), "optics.reflectivity.walls"),
    "negative reflection limit": (_edit("max_reflections = 50", "max_reflections = -1"), "optics.max_reflections"),
    "float reflection limit": (_edit("max_reflections = 50", "max_reflections = 5.5"), "optics.max_reflections"),
    "missing required key": (_edit("height = 15.0\n", ""), "box.height"),
    "missing section": (MINIMAL_DESIGN.split("[source]")[0], "source"),
    "missing name": (_edit('name = "test-cell"\n', ""), "name"),
    "grid too coarse for the default chromosome": (MINIMAL_DESIGN + "\n[surface]\nnx = 3\n", "surface.nx"),
    "not TOML": ("name = \n[box", None),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_design_is_one_line_and_exit_2(case, tmp_path, capsys):
    text, key = BAD[case]
    path = write_design(tmp_path, text)
    with pytest.raises(DesignError) as err:
        load_design(path)
    if key:
        assert err.value.key == key
    code = main(["trace", str(path), "--flat", "10", "--photons", "10"])
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert str(path) in lines[0]
    if key:
        assert key in lines[0]
    assert "Traceback" not in captured.err
    assert captured.out == ""


def test_missing_design_file(tmp_path, capsys):
    code = main(["trace", str(tmp_path / "nope.toml"), "--flat", "10"])
    err = capsys.readouterr().err
    assert code == 2 and "no such design file" in err and len(err.strip().splitlines()) == 1


def test_usage_error_is_exit_2(tmp_path, capsys):
    path = write_design(tmp_path)
    assert main(["trace", str(path)]) == 2  # no reflector given
    assert main(["trace", str(path), "--flat", "10", "--photons", "0"]) == 2
    assert main(["trace", str(path), "--flat", "99"]) == 2  # above the walls
    err = capsys.readouterr().err
    assert "Traceback" not in err
