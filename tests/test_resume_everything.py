"""A resumed run reproduces everything an uninterrupted one writes, not just its surface.

The comparison (`run_state`) is generic: every array of checkpoint.npz and
its whole meta (the operators' RNG state included), history.csv without its
timing column, surface.npz and surface.json.  A restore that drops or
replaces any piece of the optimiser's state -- a fresh RNG, say -- makes the
population diverge after the resume, even where the elite survives.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.design import load_design
from pipeline.ga import checkpoint
from pipeline.ga.run import optimize

from ga_helpers import tiny_design
from run_state import assert_same_state, run_state
from helpers import small_cell

ROOT = Path(__file__).resolve().parents[1]


class Stop(Exception):
    pass


def _stop_at(generation):
    def callback(record, seconds):
        if record.generation == generation:
            raise Stop
    return callback


def _resumed(design, out, stop_at):
    with pytest.raises(Stop):
        optimize(design, out, on_generation=_stop_at(stop_at))
    assert not (out / "surface.npz").exists()
    optimize(design, out, resume=True)


@pytest.mark.parametrize("optimizer", ["portfolio", "ga", "cmaes"])
def test_resume_after_an_exception_reproduces_everything(tmp_path, optimizer):
    design = load_design(tiny_design(tmp_path, generations=5))
    design = design.replace(ga=dataclasses.replace(design.ga, optimizer=optimizer))
    optimize(design, tmp_path / "ref")
    _resumed(design, tmp_path / "run", stop_at=2)
    assert_same_state(run_state(tmp_path / "ref"), run_state(tmp_path / "run"))


def test_the_comparison_sees_a_different_run(tmp_path):
    # the same design with another seed: the comparison must notice (it can fail)
    design = load_design(tiny_design(tmp_path, generations=2))
    optimize(design, tmp_path / "a")
    optimize(design.replace(ga=dataclasses.replace(design.ga, seed=2)), tmp_path / "b")
    with pytest.raises(AssertionError):
        assert_same_state(run_state(tmp_path / "a"), run_state(tmp_path / "b"))


@pytest.mark.slow
def test_resume_after_sigkill_reproduces_everything(tmp_path):
    path = tiny_design(tmp_path, generations=30, photons=400)
    design = load_design(path)
    optimize(design, tmp_path / "ref")
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "optimize", str(path), "--out", str(out),
                             "--quiet"], env=env, cwd=ROOT)
    ck = out / "checkpoint.npz"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if ck.exists():
            try:
                generation = checkpoint.load_checkpoint(ck)[1]["state"]["generation"]
            except Exception:  # noqa: BLE001 - caught mid-rename: look again
                generation = -1
            if generation >= 3:
                os.kill(proc.pid, signal.SIGKILL)
                break
        time.sleep(0.005)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    optimize(design, out, resume=True)
    assert_same_state(run_state(tmp_path / "ref"), run_state(out))


RUN_DESIGN = small_cell("tiny-run") + """\
[optics]
max_reflections = 20
[surface]
nx = 16
ny = 16
modes = 4
[ga]
evaluations = 240
population = 8
generations = 4
photons = 200
retrace_photons = 5000
[geometry]
efficiency_photons = 5000
[export]
step = false
threemf = false
[verify]
photons = 5000
"""


def _normalised(path: Path, folder: Path) -> dict:
    """A JSON output with the run folder's name and its timings taken out."""
    from run_state import _drop_timing

    doc = json.loads(path.read_text().replace(str(folder), "<run>"))
    return _drop_timing({k: v for k, v in doc.items() if k not in ("timings_s", "seconds")})


def test_run_resume_reproduces_everything(tmp_path):
    from pipeline.chain import run_design

    path = tmp_path / "tiny.toml"
    path.write_text(RUN_DESIGN)
    design = load_design(path)
    run_design(design, tmp_path / "ref", report=False)
    with pytest.raises(Stop):
        run_design(design, tmp_path / "run", report=False, on_generation=_stop_at(2))
    run_design(design, tmp_path / "run", report=False, resume=True)
    assert_same_state(run_state(tmp_path / "ref"), run_state(tmp_path / "run"))
    for name in ("geometry.json", "verify.json", "run.json"):
        assert (_normalised(tmp_path / "ref" / name, tmp_path / "ref")
                == _normalised(tmp_path / "run" / name, tmp_path / "run")), name
    assert (tmp_path / "ref" / "reflector.stl").read_bytes() == (tmp_path / "run" / "reflector.stl").read_bytes()
