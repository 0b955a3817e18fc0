"""`pipeline run` end to end on a tiny design; `pipeline check` on references: two-sided, three checks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli.main import main
from pipeline.regression import adopt_reference
from pipeline.regression_optimizer import adopt_optimizer
from pipeline.surface_io import Heightfield, save_surface
from pipeline.tolerances import PAIRED
from helpers import small_cell

ROOT = Path(__file__).resolve().parents[1]

TINY = small_cell("tiny") + """\
[optics]
max_reflections = 20

[surface]
nx = 16
ny = 16
modes = 4

[ga]
evaluations = 240
population = 8
generations = 2
photons = 200
retrace_photons = 5000

[geometry]
efficiency_photons = 20000

[verify]
photons = 5000
"""
#: The same design, exporting only what verify reads (faster checks).
LEAN = TINY.replace("[verify]", "[export]\nstep = false\nthreemf = false\n\n[verify]")

RUN_FILES = {"surface.npz", "surface.json", "history.csv", "reflector.stl", "reflector.3mf",
             "reflector.step", "reflector-print.stl", "geometry.json", "verify.json",
             "report.md", "run.json"}


def test_run_produces_every_artifact(tmp_path, capsys):
    design = tmp_path / "tiny.toml"
    design.write_text(TINY)
    out = tmp_path / "run"
    assert main(["run", str(design), "--out", str(out), "--quiet"]) == 0
    summary = capsys.readouterr().out
    names = {p.name for p in out.iterdir()}
    assert RUN_FILES <= names, RUN_FILES - names
    assert any(p.suffix == ".png" for p in out.rglob("*.png"))
    run = json.loads((out / "run.json").read_text())
    assert run["verdict"] == "pass" and run["verify_pass"] is True
    assert run["failures"] == run["not_run"] == run["skipped"] == []
    assert run["optimised"]["photons"] == 5000
    assert "exported part" in summary and "PASS" in summary


def test_run_verdict_is_incomplete_when_a_check_cannot_run(tmp_path, capsys):
    # no print copy: the overhang check cannot run, so the run may not say PASS
    design = tmp_path / "tiny.toml"
    design.write_text(LEAN.replace("threemf = false", "threemf = false\nprint_stl = false"))
    out = tmp_path / "run"
    assert main(["run", str(design), "--out", str(out), "--quiet", "--no-report"]) == 1
    captured = capsys.readouterr()
    run = json.loads((out / "run.json").read_text())
    assert run["verdict"] == "incomplete" and run["not_run"] == ["overhang"] and run["failures"] == []
    assert "INCOMPLETE" in captured.out and "overhang" in captured.err
    # skipped by name: the same run passes, and says what it left out
    assert main(["run", str(design), "--out", str(out), "--quiet", "--no-report", "--resume",
                 "--skip", "overhang"]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["verdict"] == "pass" and run["skipped"] == ["overhang"] and run["not_run"] == []
    assert "skipped on request: overhang" in capsys.readouterr().out


def test_run_fails_by_name_when_a_check_fails(tmp_path, capsys):
    design = tmp_path / "tiny.toml"
    design.write_text(LEAN.replace("[verify]\n", "[verify]\nmin_wall = 5.0\n"))
    assert main(["run", str(design), "--out", str(tmp_path / "run"), "--quiet", "--no-report"]) == 1
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["verdict"] == "fail" and "min_wall" in run["failures"]
    assert "min_wall" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["run", "optimize"])
def test_resume_without_a_checkpoint_is_refused_the_same_way(tmp_path, capsys, command):
    design = tmp_path / "tiny.toml"
    design.write_text(TINY)
    out = tmp_path / "run"
    assert main([command, str(design), "--out", str(out), "--quiet", "--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"pipeline {command}: {out / 'checkpoint.npz'}: no checkpoint to resume from "
                   "(run without --resume to start at generation 0)")
    assert not out.exists()


def test_run_refuses_an_unknown_skip(tmp_path, capsys):
    design = tmp_path / "tiny.toml"
    design.write_text(TINY)
    assert main(["run", str(design), "--out", str(tmp_path / "o"), "--skip", "nope"]) == 2
    assert "--skip: unknown check 'nope'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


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


# ---- pipeline check ------------------------------------------------------------------

def _tilted(z0=9.5, slope=0.2):
    # a plane falling away from the x0 wall: it sends the parallel beam towards the sensor
    return Heightfield.from_function(30.0, 24.0, 16, 16, lambda X, Y: z0 - slope * X + 0 * Y)


@pytest.fixture(scope="module")
def committed(tmp_path_factory):
    """A designs folder with one design and its three references, adopted as a user would."""
    folder = tmp_path_factory.mktemp("designs")
    design = folder / "tiny.toml"
    design.write_text(LEAN)
    surface = folder / "candidate.npz"
    save_surface(surface, _tilted())
    expected = adopt_reference(design, surface, photons=100_000, part_photons=5_000)
    adopt_optimizer(design)
    surface.unlink()
    return folder, expected


def _copy(committed, tmp_path) -> Path:
    import shutil

    folder = tmp_path / "designs"
    shutil.copytree(committed[0], folder)
    return folder


def _check(capsys, folder, *args):
    code = main(["check", str(folder), *args])
    out, err = capsys.readouterr()
    return code, out, err


def _edit(path: Path, **changes):
    doc = json.loads(path.read_text())
    doc.update(changes)
    path.write_text(json.dumps(doc))


def test_check_passes_on_its_references(committed, capsys):
    folder, expected = committed
    assert expected["efficiency"] > 0.02  # the reference really catches light
    assert expected["tolerance_photons"] == PAIRED.detected(100_000) == 29
    assert expected["part"]["tolerance_photons"] == PAIRED.detected(5_000)
    code, out, err = _check(capsys, folder)
    assert code == 0, err
    lines = [line for line in out.splitlines() if line.startswith("tiny")]
    assert [line.split()[1:3] for line in lines] == [["trace", "PASS"], ["part", "PASS"], ["optimizer", "PASS"]]
    assert "bit-identical" in lines[0]
    assert "pipeline check: PASS" in out


def test_check_is_two_sided_to_the_photon(committed, tmp_path, capsys):
    folder = _copy(committed, tmp_path)
    path = folder / "tiny" / "expected.json"
    detected, allowed = committed[1]["detected"], committed[1]["tolerance_photons"]
    for shift, code in ((allowed, 0), (-allowed, 0), (allowed + 1, 1), (-allowed - 1, 1)):
        _edit(path, detected=detected - shift)   # the re-trace is then `shift` photons off
        rc, out, err = _check(capsys, folder, "--skip", "part", "--skip", "optimizer")
        assert rc == code, (shift, out, err)
        if code:
            assert ("gained" if shift > 0 else "lost") in out and "tiny/trace" in err


def test_check_sees_a_silent_loss_and_a_leak(committed, tmp_path, capsys):
    folder = _copy(committed, tmp_path)
    design = folder / "tiny.toml"
    # a 3 % loss per reflection on the reflector (every detected photon reflects at least
    # once), and a sensor 5 % wider: both within 3 x sqrt(2) standard errors (5.6 % here),
    # which was all the one-sided check before asked
    for old, new, word in (("max_reflections = 20", "max_reflections = 20\nreflectivity = "
                            "{ reflector = 0.97 }", "lost"),
                           ("size = [3.0, 3.0]", "size = [3.15, 3.0]", "gained")):
        design.write_text(LEAN.replace(old, new))
        rc, out, err = _check(capsys, folder, "--skip", "part")
        assert rc == 1
        trace = next(line for line in out.splitlines() if line.split()[1:2] == ["trace"])
        assert "FAIL" in trace and word in trace
        # the tracer is not the reference's any more: the optimiser's history cannot be compared
        assert "optimizer NOT RUN" in out


def test_check_fails_when_the_part_stops_being_valid(committed, tmp_path, capsys):
    folder = _copy(committed, tmp_path)
    (folder / "tiny.toml").write_text(LEAN.replace("[verify]\n", "[verify]\nmin_wall = 5.0\n"))
    rc, out, err = _check(capsys, folder, "--skip", "optimizer")
    assert rc == 1
    assert "verify check min_wall failed" in out and "tiny/part" in err


def test_check_fails_when_the_optimizer_history_changes(committed, tmp_path, capsys):
    folder = _copy(committed, tmp_path)
    path = folder / "tiny" / "optimizer.json"
    doc = json.loads(path.read_text())
    doc["history"][2][1] = str(float(doc["history"][2][1]) + 0.001)
    path.write_text(json.dumps(doc))
    rc, out, err = _check(capsys, folder, "--skip", "part")
    assert rc == 1
    assert "column best" in out and "--adopt-optimizer" in out and "tiny/optimizer" in err


def test_optimizer_check_is_not_run_when_the_tracer_is_not_bit_identical(committed, tmp_path, capsys):
    folder = _copy(committed, tmp_path)
    _edit(folder / "tiny" / "expected.json", detected=committed[1]["detected"] + 1)
    rc, out, err = _check(capsys, folder, "--skip", "part")
    assert rc == 1
    assert "trace     PASS" in out and "-1 photons" in out
    assert "optimizer NOT RUN" in out and "INCOMPLETE" in err


def test_check_without_references_is_incomplete_unless_skipped(tmp_path, capsys):
    folder = tmp_path / "designs"
    folder.mkdir()
    (folder / "tiny.toml").write_text(LEAN)
    rc, out, err = _check(capsys, folder)
    assert rc == 1
    assert out.count("NOT RUN") == 3 and "--adopt" in out
    assert "INCOMPLETE (not run: tiny/trace, tiny/part, tiny/optimizer)" in err
    rc, out, _ = _check(capsys, folder, "--skip", "trace", "--skip", "part", "--skip", "optimizer")
    assert rc == 0 and "skipped on request: optimizer, part, trace" in out


def test_check_bad_reference_is_exit_2(committed, tmp_path, capsys):
    folder = _copy(committed, tmp_path)
    (folder / "tiny" / "expected.json").write_text('{"efficiency": "high"}')
    rc, _, err = _check(capsys, folder)
    assert rc == 2
    assert "expected.json" in err and len(err.strip().splitlines()) == 1
    _edit(folder / "tiny" / "expected.json", **committed[1], tolerance_sigma=3.0)
    rc, _, err = _check(capsys, folder)
    assert rc == 2 and "tolerance_sigma" in err and "re-adopt" in err


def test_check_refuses_an_unknown_skip(committed, capsys):
    rc, _, err = _check(capsys, committed[0], "--skip", "speed")
    assert rc == 2 and "unknown check 'speed'" in err


def test_check_runs_from_any_folder(tmp_path):
    """No argument: the repository's designs, wherever the command is run from."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, "-m", "pipeline", "check", "--skip", "part", "--skip", "optimizer"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    designs = sorted(path.stem for path in (ROOT / "designs").glob("*.toml"))
    referenced = all((ROOT / "designs" / name / "expected.json").is_file() for name in designs)
    assert p.returncode == (0 if referenced else 1), p.stderr   # a design without a reference: incomplete
    assert [line.split()[0] for line in p.stdout.splitlines() if "trace" in line.split()[1:2]] == designs
    assert f"{len(designs)} designs" in p.stdout + p.stderr


def test_adopt_writes_references_that_then_pass(tmp_path, capsys):
    folder = tmp_path / "designs"
    folder.mkdir()
    design = folder / "tiny.toml"
    design.write_text(LEAN)
    surface = tmp_path / "s.npz"
    save_surface(surface, _tilted())
    assert main(["check", "--adopt", str(design), str(surface)]) == 0
    expected = json.loads((folder / "tiny" / "expected.json").read_text())
    assert expected["photons"] == 200_000 and expected["tolerance_photons"] == PAIRED.detected(200_000)
    assert expected["part"]["photons"] == 100_000 and expected["made_by"]["numpy"]
    assert main(["check", "--adopt-optimizer", str(design)]) == 0
    assert (folder / "tiny" / "optimizer.json").is_file()
    assert main(["check", str(folder)]) == 0


def test_the_optimizer_check_takes_heights_equal_to_a_nanometre_not_one_moved_more(committed, tmp_path, capsys):
    # on another CPU the gene decode may round the last bit differently: every history line
    # and result equal, the heights' hash not; the probes decide, to PROBE_TOLERANCE_MM
    from pipeline.regression_optimizer import PROBE_TOLERANCE_MM, surface_probes

    folder = _copy(committed, tmp_path)
    path = folder / "tiny" / "optimizer.json"
    doc = json.loads(path.read_text())
    probes = list(doc["surface_probes"])
    doc["surface_sha256"] = "0" * 64                       # the bits differ
    doc["surface_probes"] = [p + 0.3 * PROBE_TOLERANCE_MM for p in probes]
    path.write_text(json.dumps(doc))
    rc, out, err = _check(capsys, folder, "--skip", "part")
    assert rc == 0, out + err
    assert "equal to 1e-09 mm but not bit for bit" in out
    doc["surface_probes"] = [p + (3.0 * PROBE_TOLERANCE_MM if k == 5 else 0.0) for k, p in enumerate(probes)]
    path.write_text(json.dumps(doc))
    rc, out, err = _check(capsys, folder, "--skip", "part")
    assert rc == 1 and "heights differ" in out
    # a reference made before the probes: the hash alone decides
    del doc["surface_probes"]
    path.write_text(json.dumps(doc))
    rc, out, err = _check(capsys, folder, "--skip", "part")
    assert rc == 1 and "heights differ" in out
    # one node of a 64 x 64 grid moved by 1e-5 mm moves every probe beyond the tolerance
    z = np.random.default_rng(1).uniform(2.0, 9.0, (64, 64))
    moved = z.copy()
    moved[40, 17] += 1e-5
    assert all(abs(a - b) > PROBE_TOLERANCE_MM for a, b in zip(surface_probes(z), surface_probes(moved)))
