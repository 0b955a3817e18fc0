"""The optimiser stage end to end on tiny problems, with the real tracer."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pipeline.design import load_design
from pipeline.ga import checkpoint, history
from pipeline.ga.run import Problem, optimize
from pipeline.surface_io import load_surface

from ga_helpers import run_files, tiny_design

ROOT = Path(__file__).resolve().parents[1]


def test_run_writes_the_artifacts(tmp_path):
    design = load_design(tiny_design(tmp_path, optimizer="ga", generations=2))
    res = optimize(design, tmp_path / "out")
    out = tmp_path / "out"
    hf = load_surface(out / "surface.npz", 100.0, 80.0, 50.0)
    np.testing.assert_array_equal(hf.z, res.surface.z)
    rows = history.read(out / "history.csv")
    assert [r["generation"] for r in rows] == [0, 1, 2]  # the initial best, then each generation
    assert [r["evaluations"] for r in rows] == [12, 24, 36]
    import json
    meta = json.loads((out / "surface.json").read_text())
    assert meta["design"] == "tiny-parallel" and meta["generation"] == 2
    assert meta["photons"] == 4000 and 0 <= meta["efficiency"] <= 1
    assert meta["stderr"] == pytest.approx(np.sqrt(meta["efficiency"] * (1 - meta["efficiency"]) / 4000))
    assert meta["seed"] != design.ga.seed  # the re-trace uses an independent seed
    arrays, ck = checkpoint.load_checkpoint(out / "checkpoint.npz")
    assert ck["state"]["generation"] == 2
    assert (out / "initial.npz").is_file()


def test_the_default_run_writes_the_artifacts_and_its_log(tmp_path):
    import json

    design = load_design(tiny_design(tmp_path, evaluations=300))
    assert design.ga.optimizer == "portfolio"
    res = optimize(design, tmp_path / "out")
    out = tmp_path / "out"
    meta = json.loads((out / "surface.json").read_text())
    assert meta["made_by"]["optimizer"] == "portfolio"
    rows = history.read(out / "history.csv")
    assert rows[0]["evaluations"] == 200                    # the screen, in one step
    assert rows[-1]["evaluations"] == res.evaluations <= 300 + 40   # races add a few
    phases = [e["phase"] for e in meta["made_by"]["log"]]
    assert phases[:2] == ["planes", "search"] and "race" in phases and phases[-1] == "final"
    # the result, the initial best and the best plane, on the same fresh photons
    assert meta["initial"]["efficiency"] <= res.efficiency + 4 * res.stderr
    verdict = meta["versus_best_plane"]["verdict"].split(" (the result is a plane")[0]
    assert verdict in ("beats the best plane", "no better than the best plane", "worse than the best plane")
    assert (out / "initial.npz").is_file()


def test_heights_stay_in_the_box_and_off_the_wall_sensor(tmp_path):
    design = load_design(tiny_design(tmp_path, face="x0"))
    res = optimize(design, tmp_path / "out")
    z = res.surface.z
    assert z.min() > 0 and z.max() <= 15.0
    on_sensor = (res.surface.y >= 37) & (res.surface.y <= 43)
    assert np.all(z[on_sensor, 0] >= 10.5)


def test_same_seed_same_result_and_other_seed_differs(tmp_path):
    design = load_design(tiny_design(tmp_path))
    optimize(design, tmp_path / "a")
    optimize(design, tmp_path / "b")
    assert run_files(tmp_path / "a") == run_files(tmp_path / "b")
    optimize(design.replace(ga=dataclasses.replace(design.ga, seed=2)), tmp_path / "c")
    # other photons and other random starts: another search (the surface itself may be
    # the same family member when nothing beats it)
    best = [[r["best"] for r in history.read(tmp_path / d / "history.csv")] for d in "ac"]
    assert best[0] != best[1]
    assert run_files(tmp_path / "a")["surface.json"] != run_files(tmp_path / "c")["surface.json"]


@pytest.mark.slow
def test_a_short_run_improves_fitness(tmp_path):
    # arapuca-like parallel beam: the families start poor and the search finds better
    design = load_design(tiny_design(tmp_path, face="x0", evaluations=1200, photons=400))
    res = optimize(design, tmp_path / "out")
    first = res.summary["initial"]     # the best screened surface, on the same fresh photons
    assert res.efficiency > first["efficiency"]
    assert first["z"] > 2              # paired (result - initial): significantly better
    # the paper's GA, for comparison: its population improves on the same box
    ga = load_design(tiny_design(tmp_path, face="x0", optimizer="ga", population=24,
                                 generations=12, photons=400, name="ga.toml"))
    optimize(ga, tmp_path / "ga")
    rows = history.read(tmp_path / "ga" / "history.csv")
    assert rows[-1]["mean"] > rows[0]["mean"]


@pytest.mark.parametrize("optimizer", ["portfolio", "ga"])
def test_resume_after_an_exception_is_bit_identical(tmp_path, optimizer):
    design = load_design(tiny_design(tmp_path, optimizer=optimizer, generations=4))
    optimize(design, tmp_path / "ref")
    steps = [r["generation"] for r in history.read(tmp_path / "ref" / "history.csv")]

    class Boom(Exception):
        pass

    # the portfolio: stop mid-search, with a CMA-ES run and its rng in flight
    stop_at = 2 if optimizer == "ga" else steps[len(steps) // 2]

    def crash(record, seconds):
        if record.generation == stop_at:
            raise Boom

    with pytest.raises(Boom):
        optimize(design, tmp_path / "run", on_generation=crash)
    assert not (tmp_path / "run" / "surface.npz").exists()
    optimize(design, tmp_path / "run", resume=True)
    assert run_files(tmp_path / "ref") == run_files(tmp_path / "run")
    gens = [r["generation"] for r in history.read(tmp_path / "run" / "history.csv")]
    assert gens == steps


@pytest.mark.slow
def test_resume_after_sigkill_is_bit_identical(tmp_path):
    path = tiny_design(tmp_path, evaluations=1000, photons=400)
    design = load_design(path)
    optimize(design, tmp_path / "ref")
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "optimize", str(path), "--out", str(out),
                             "--quiet"], env=env, cwd=ROOT)
    ck = out / "checkpoint.npz"
    deadline = time.monotonic() + 60
    killed_at = None
    while time.monotonic() < deadline and proc.poll() is None:
        if ck.exists():
            try:
                killed_at = checkpoint.load_checkpoint(ck)[1]["state"]["generation"]
            except Exception:
                killed_at = None
            if killed_at is not None and killed_at >= 3:
                os.kill(proc.pid, signal.SIGKILL)
                break
        time.sleep(0.005)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    assert not (out / "surface.npz").exists()
    optimize(design, out, resume=True)
    assert run_files(tmp_path / "ref") == run_files(out)
    gens = [r["generation"] for r in history.read(out / "history.csv")]
    assert gens == [r["generation"] for r in history.read(tmp_path / "ref" / "history.csv")]


def test_resume_refuses_another_design(tmp_path):
    from pipeline.errors import InputError
    design = load_design(tiny_design(tmp_path, optimizer="ga", generations=1))
    optimize(design, tmp_path / "out")
    other = design.replace(ga=dataclasses.replace(design.ga, population=10))
    with pytest.raises(InputError, match="other design"):
        optimize(other, tmp_path / "out", resume=True)
    with pytest.raises(InputError, match="no checkpoint"):
        optimize(design, tmp_path / "empty", resume=True)
    assert not (tmp_path / "empty").exists()
    # a longer budget may resume
    longer = design.replace(ga=dataclasses.replace(design.ga, generations=2))
    assert optimize(longer, tmp_path / "out", resume=True).generation == 2


def test_resume_refuses_a_portfolio_checkpoint_from_an_earlier_version(tmp_path):
    # a checkpoint whose state lacks a key this version's portfolio keeps (here the radial
    # runs' count) is refused in one line, not resumed into a KeyError
    from pipeline.errors import InputError

    design = load_design(tiny_design(tmp_path, evaluations=300))
    optimize(design, tmp_path / "out")
    path = tmp_path / "out" / checkpoint.NAME
    arrays, meta = checkpoint.load_checkpoint(path)
    del meta["state"]["radial_runs"]
    checkpoint.save_checkpoint(path, arrays, {k: v for k, v in meta.items() if k != "format"})
    with pytest.raises(InputError, match="earlier version of the portfolio optimiser .*'radial_runs'"):
        optimize(design, tmp_path / "out", resume=True)


@pytest.mark.slow
def test_workers_do_not_change_the_result(tmp_path):
    design = load_design(tiny_design(tmp_path, generations=2))
    optimize(design, tmp_path / "one")
    optimize(design, tmp_path / "two", workers=2)
    assert run_files(tmp_path / "one") == run_files(tmp_path / "two")
    # the screened GA too: its finalists are traced from the photon after the screening's
    ga = load_design(tiny_design(tmp_path, optimizer="ga", population=20, generations=2, photons=400,
                                 name="ga.toml"))
    assert ga.ga.screened()
    optimize(ga, tmp_path / "ga-one")
    optimize(ga, tmp_path / "ga-two", workers=2)
    assert run_files(tmp_path / "ga-one") == run_files(tmp_path / "ga-two")


def test_cmaes_runs_and_resumes_bit_identical(tmp_path):
    design = load_design(tiny_design(tmp_path, optimizer="cmaes", generations=4))
    optimize(design, tmp_path / "ref")

    def crash(record, seconds):
        if record.generation == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        optimize(design, tmp_path / "run", on_generation=crash)
    res = optimize(design, tmp_path / "run", resume=True)
    assert res.summary["made_by"]["optimizer"] == "cmaes"
    assert run_files(tmp_path / "ref") == run_files(tmp_path / "run")


def test_cmaes_noise_handler_counts_its_reevaluations(tmp_path):
    design = load_design(tiny_design(tmp_path, optimizer="cmaes", generations=2, population=20))
    noisy = design
    quiet = design.replace(ga=dataclasses.replace(design.ga, cma_noise=False))
    a = optimize(noisy, tmp_path / "a")
    b = optimize(quiet, tmp_path / "b")
    assert b.evaluations == 60
    assert a.evaluations == 60 + 2 * 3  # 2 + P/20 = 3 re-evaluations per pycma generation


def test_a_comparison_without_spread_stays_strict_json():
    # antenna-like: the best plane detects nothing, so every batch differs by the same amount
    from pipeline.ga.run import _versus, _z

    out = _versus(np.ones(20), np.zeros(20), 20_000)
    json.dumps(out, allow_nan=False)              # no Infinity in surface.json
    assert out["z"] is None and _z(out) == float("inf")
