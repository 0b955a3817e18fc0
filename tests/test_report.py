"""Reports: `pipeline report DIR` rebuilds report.md and its PNGs from a run folder's files."""

from __future__ import annotations

import shutil

import pytest

import helpers_verify as hv
from pipeline.cli.main import main
from pipeline.design import load_design
from pipeline.report import build_report
from pipeline.report.build import ReportSettings

GA = """
[surface]
nx = 16
ny = 16
modes = 3

[ga]
population = 6
generations = 2
photons = 300
batches = 6
retrace_photons = 3000
"""

FIGURES = ("convergence.png", "surface-map.png", "surface-3d.png", "before-after.png",
           "histoefficiency.png", "reflections.png", "fates.png", "paths.png")
FAST = ReportSettings(repeats=20, reflections_photons=3000, paths=5)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from pipeline.ga.run import optimize
    from pipeline.verify.stage import verify

    folder = tmp_path_factory.mktemp("run")
    path = hv.write_design(folder)
    path.write_text(path.read_text().replace("[optics]", GA + "\n[optics]"))
    design = load_design(path)
    result = optimize(design, folder)
    from pipeline.geometry.stage import shape
    shape(design, result.surface, folder)
    verify(design, folder / "reflector.stl", photons=2000)
    return folder


def _png(path):
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_cli_writes_every_figure(run_dir, capsys):
    rc = main(["report", str(run_dir), "--repeats", "20"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    text = (run_dir / "report.md").read_text()
    for name in FIGURES:
        assert _png(run_dir / name), name
        assert f"({name})" in text
    assert "verification | PASS" in text
    assert "## Verification checks" in text and "min_wall" in text
    assert "| optical face against the fabrication limits | within: steepest" in text


def test_missing_inputs_are_skipped_with_a_note(run_dir, tmp_path):
    for name in ("surface.npz", "surface.json", "design.toml"):
        shutil.copy(run_dir / name, tmp_path / name)
    design = load_design(tmp_path / "design.toml")
    path = build_report(design, tmp_path, FAST)
    text = path.read_text()
    assert "history.csv missing" in text and "verify.json missing" in text
    assert not (tmp_path / "convergence.png").exists()
    assert _png(tmp_path / "histoefficiency.png") and _png(tmp_path / "paths.png")


def test_empty_or_missing_folder_exit_2(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nope")]) == 2
    hv.write_design(tmp_path)
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "holds none of" in err
    assert not (tmp_path / "report.md").exists()
