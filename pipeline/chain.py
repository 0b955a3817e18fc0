"""`run_design`: optimize, shape and verify one design into one run folder.

    summary = run_design(design, "exports/arapuca-parallel")

The same stages as the commands, called as plain functions.  Resumable: with
``resume=True`` the optimiser continues from its checkpoint (a finished run
just reloads; no checkpoint is an `InputError`, as for `pipeline optimize
--resume`); shape and verify are re-done, since they take seconds and their
inputs may have changed.  The run's verdict is verify's, by the one rule of
`pipeline.verdict`.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from pipeline.atomic import write_json, write_text


@dataclass
class RunSummary:
    """What a run produced (all efficiencies with their standard errors)."""

    design: str
    out_dir: str
    initial_best: float | None
    optimised: dict
    exported: dict
    verdict: str                  # "pass" | "fail" | "incomplete" (pipeline.verdict)
    failures: list[str]           # checks that failed
    not_run: list[str]            # checks that apply but could not run
    skipped: list[str]            # checks left out on request (--skip)
    files: list[str]
    seconds: dict = field(default_factory=dict)

    @property
    def verify_pass(self) -> bool:
        return self.verdict == "pass"

    def to_dict(self) -> dict:
        return dict(self.__dict__) | {"verify_pass": self.verify_pass}


def initial_best(run_dir: Path) -> float | None:
    """Efficiency of the initial best on the final re-trace's fresh photons (surface.json).

    Not history.csv's generation-0 maximum: that is the luckiest of the
    initial population on the photons that chose it, biased upwards.
    """
    path = Path(run_dir) / "surface.json"
    if not path.is_file():
        return None
    try:
        initial = json.loads(path.read_text(encoding="utf-8")).get("initial") or {}
    except (OSError, ValueError):
        return None
    value = initial.get("efficiency")
    return float(value) if isinstance(value, (int, float)) else None


def run_design(design, out_dir, *, resume: bool = False, workers: int = 1,
               scheduler: str | None = None, verify_photons: int | None = None,
               verify_seed: int | None = None, report: bool = True, skip=(),
               on_generation: Callable | None = None,
               on_stage: Callable[[str], None] | None = None) -> RunSummary:
    """Optimize, shape, verify (and report) `design` into `out_dir`.

    Parameters
    ----------
    design : Design
        Validated design, with any command-line overrides already applied.
    resume : bool
        Continue the optimiser from `out_dir/checkpoint.npz` (`InputError`
        before anything is written when there is none).
    skip : iterable of str
        Verify's checks to leave out on purpose (``--skip``).
    on_generation : callable(record, seconds), optional
        Progress callback of the optimiser.
    on_stage : callable(name), optional
        Called when each stage starts ("optimize", "shape", "verify", "report").
    """
    from pipeline.ga.run import optimize
    from pipeline.geometry.stage import shape
    from pipeline.verify.stage import verify

    out = Path(out_dir)
    stage = on_stage or (lambda name: None)
    seconds = {}

    stage("optimize")
    t0 = time.perf_counter()
    result = optimize(design, out, resume=resume, workers=workers, scheduler=scheduler,
                      on_generation=on_generation)
    seconds["optimize"] = time.perf_counter() - t0
    source = Path(design.path)
    if source.is_file():
        # the run folder carries its design, so `pipeline report DIR` needs nothing else
        write_text(out / "design.toml", source.read_text(encoding="utf-8"))
    moved = (result.summary.get("guide") or {}).get("bottom")
    if moved is not None:
        # [ga] guide: the part is made and checked for the guide where the optimiser put it
        from pipeline.ga.guide import design_with_guide

        design = design_with_guide(design, moved)

    stage("shape")
    t0 = time.perf_counter()
    shape(design, result.surface, out, source=str(out / "surface.npz"))
    seconds["shape"] = time.perf_counter() - t0

    stage("verify")
    t0 = time.perf_counter()
    checked = verify(design, out / "reflector.stl", verify_photons, verify_seed, out_dir=out, skip=skip)
    seconds["verify"] = time.perf_counter() - t0

    if report:
        stage("report")
        t0 = time.perf_counter()
        from pipeline.report import build_report

        build_report(design, out)
        seconds["report"] = time.perf_counter() - t0

    files = sorted(p.name for p in out.iterdir() if p.is_file() and not p.name.startswith("."))
    summary = RunSummary(
        design=design.name, out_dir=str(out), initial_best=initial_best(out),
        optimised={"efficiency": result.efficiency, "stderr": result.stderr, "photons": result.photons,
                   "generation": result.generation, "evaluations": result.evaluations},
        exported={"efficiency": checked.get("efficiency"), "stderr": checked.get("stderr"),
                  "photons": checked.get("photons"), "z": checked.get("z")},
        verdict=checked["verdict"], failures=list(checked["failures"]), not_run=list(checked["not_run"]),
        skipped=list(checked["skipped"]), files=files, seconds=seconds,
    )
    write_json(out / "run.json", summary.to_dict())
    return summary
