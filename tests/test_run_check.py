"""`pipeline run` end to end on a tiny design; `pipeline check` on references."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.cli.main import main
from pipeline.design import load_design
from pipeline.regression import check_design
from pipeline.surface_io import Heightfield, save_surface
from pipeline.trace.kernel import trace_heightfield
from pipeline.trace.scene import Scene

ROOT = Path(__file__).resolve().parents[1]

TINY = """\
name = "tiny"

[box]
width = 30.0
depth = 24.0
height = 10.0

[sensor]
face = "x0"
center = [12.0, 4.0]
size = [3.0, 3.0]

[source]
kind = "parallel"

[optics]
max_reflections = 20

[surface]
nx = 16
ny = 16
modes = 4

[ga]
population = 8
generations = 2
photons = 200
retrace_photons = 5000

[geometry]
efficiency_photons = 20000

[verify]
photons = 5000
"""

RUN_FILES = {"surface.npz", "surface.json", "history.csv", "reflector.stl", "reflector.3mf",
             "reflector.step", "reflector-print.stl", "geometry.json", "verify.json",
             "report.md", "run.json"}


def test_run_produces_every_artifact_and_resumes(tmp_path, capsys):
    design = tmp_path / "tiny.toml"
    design.write_text(TINY)
    out = tmp_path / "run"
    assert main(["run", str(design), "--out", str(out), "--quiet"]) == 0
    summary = capsys.readouterr().out
    names = {p.name for p in out.iterdir()}
    assert RUN_FILES <= names, RUN_FILES - names
    assert any(n.endswith(".png") for n in names) or any(
        p.suffix == ".png" for p in out.rglob("*.png"))
    run = json.loads((out / "run.json").read_text())
    assert run["verify_pass"] is True
    assert run["optimised"]["photons"] == 5000
    assert "exported part" in summary and "PASS" in summary
    before = (out / "surface.json").read_text()
    assert main(["run", str(design), "--out", str(out), "--quiet", "--resume"]) == 0
    assert (out / "surface.json").read_text() == before


def _tilted(z0=9.5, slope=0.2):
    # a plane falling away from the x0 wall: it sends the parallel beam towards the sensor
    return Heightfield.from_function(30.0, 24.0, 16, 16, lambda X, Y: z0 - slope * X + 0 * Y)


def _reference(folder: Path, hf: Heightfield, design_text: str = TINY, photons: int = 20_000):
    folder.mkdir()
    path = folder / "tiny.toml"
    path.write_text(design_text)
    design = load_design(path)
    ref = folder / "tiny"
    ref.mkdir()
    save_surface(ref / "surface.npz", hf)
    r = trace_heightfield(Scene.from_design(design), hf, photons, 5)
    (ref / "expected.json").write_text(json.dumps({
        "efficiency": r.efficiency, "stderr": r.stderr, "photons": photons, "seed": 5,
        "tolerance_sigma": 3.0, "verify_photons": 5000}))
    return path, r


def test_check_passes_on_a_reference_and_fails_when_it_regresses(tmp_path, capsys):
    path, ref = _reference(tmp_path / "designs", _tilted())
    assert ref.efficiency > 0.02  # the reference actually catches light
    assert main(["check", str(tmp_path / "designs")]) == 0
    assert "PASS" in capsys.readouterr().out
    # perturb the committed reference surface: flatten it
    save_surface(tmp_path / "designs" / "tiny" / "surface.npz",
                 Heightfield.flat(30.0, 24.0, 8.0, 16, 16))
    assert main(["check", str(tmp_path / "designs")]) == 1
    err = capsys.readouterr().err
    assert "tiny" in err and "below the expected" in err


def test_check_fails_when_the_part_stops_being_valid(tmp_path, capsys):
    # same surface, but the design now asks for a wall thicker than the part can be
    text = TINY.replace("[verify]\n", "[verify]\nmin_wall = 5.0\n")
    _reference(tmp_path / "designs", _tilted(), text)
    assert main(["check", str(tmp_path / "designs")]) == 1
    assert "part check" in capsys.readouterr().err


def test_adopt_writes_a_reference_that_then_passes(tmp_path, capsys):
    folder = tmp_path / "designs"
    folder.mkdir()
    design = folder / "tiny.toml"
    design.write_text(TINY)
    surface = tmp_path / "s.npz"
    save_surface(surface, _tilted())
    assert main(["check", "--adopt", str(design), str(surface)]) == 0
    expected = json.loads((folder / "tiny" / "expected.json").read_text())
    assert expected["photons"] == 200_000 and expected["efficiency"] > 0.02
    assert (folder / "tiny" / "surface.npz").is_file()
    assert main(["check", str(folder)]) == 0


def test_check_bad_reference_is_exit_2(tmp_path, capsys):
    path, _ = _reference(tmp_path / "designs", _tilted())
    (tmp_path / "designs" / "tiny" / "expected.json").write_text('{"efficiency": "high"}')
    assert main(["check", str(tmp_path / "designs")]) == 2
    err = capsys.readouterr().err
    assert "expected.json" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_committed_designs_pass_their_checks():
    designs = sorted((ROOT / "designs").glob("*.toml"))
    assert designs, "no committed designs"
    with_reference = [p for p in designs if (p.with_suffix("") / "expected.json").is_file()]
    for path in with_reference:
        result = check_design(path)
        assert result.passed, (path.name, result.failures)


def test_run_takes_the_optimize_overrides_including_set(tmp_path):
    import argparse

    from pipeline.cli import common, run as run_cli

    design = tmp_path / "tiny.toml"
    design.write_text(TINY)
    parser = argparse.ArgumentParser()
    run_cli.add_args(parser)
    args = parser.parse_args([str(design), "--out", str(tmp_path / "o"), "--population", "6",
                              "--set", "ga.planes=0.5", "--set", "surface.modes=3"])
    d = common.load_with_overrides(args)
    assert (d.ga.population, d.ga.planes, d.surface.modes) == (6, 0.5, 3)
