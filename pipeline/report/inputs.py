"""What a run folder holds, read leniently: each optional input is the data or None plus why."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.errors import InputError
from pipeline.verify.claims import read_json

#: A heightfield saved by the optimiser for its initial best, if it saves one.
INITIAL_NAMES = ("initial.npz", "surface-initial.npz")


@dataclass
class RunFiles:
    """The run folder's artifacts (None where absent) and a note for each one missing."""

    folder: Path
    surface: object = None          # Heightfield
    surface_json: dict | None = None
    history: dict | None = None     # column name -> (n,) array
    geometry: dict | None = None
    verify: dict | None = None
    initial: object = None          # Heightfield, if the run saved its initial best
    tolerance: dict | None = None   # the tolerance analysis: verify.json's, else tolerance.json
    notes: list = field(default_factory=list)


def read_history(path: Path) -> dict | None:
    """history.csv as columns of float arrays; InputError if it is not that CSV."""
    if not path.is_file():
        return None
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
        cols = {k: np.array([float(r[k]) for r in rows]) for k in ("generation", "best", "mean", "std")}
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise InputError(str(path), None, f"not a history.csv (generation,best,mean,std,...): {exc}") from None
    return cols


def read_run(design, folder: Path) -> RunFiles:
    """Read every artifact the report uses from `folder`."""
    from pipeline.surface_io import load_surface

    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(str(folder), None, "no such run folder")
    box = design.box
    run = RunFiles(folder)
    if (folder / "surface.npz").is_file():
        run.surface = load_surface(folder / "surface.npz", box.width, box.depth, box.height)
    else:
        run.notes.append("surface.npz missing: no surface figures, efficiency histogram or photon paths")
    run.surface_json = read_json(folder / "surface.json")
    if run.surface_json is None:
        run.notes.append("surface.json missing: no optimiser claim")
    run.history = read_history(folder / "history.csv")
    if run.history is None:
        run.notes.append("history.csv missing: no convergence curve")
    run.geometry = read_json(folder / "geometry.json")
    if run.geometry is None:
        run.notes.append("geometry.json missing: no part summary")
    run.verify = read_json(folder / "verify.json")
    if run.verify is None:
        run.notes.append("verify.json missing: no verification summary")
    run.tolerance = (run.verify or {}).get("tolerance") or read_json(folder / "tolerance.json")
    if run.tolerance is None:
        run.notes.append("no tolerance analysis (verify.json without one, no tolerance.json): no tolerance "
                         "plot (add [tolerance] to the design, or run pipeline tolerance)")
    for name in INITIAL_NAMES:
        if (folder / name).is_file():
            run.initial = load_surface(folder / name, box.width, box.depth, box.height)
            break
    if all(x is None for x in (run.surface, run.surface_json, run.history, run.geometry, run.verify)):
        raise InputError(str(folder), None,
                         "holds none of surface.npz, surface.json, history.csv, geometry.json, verify.json")
    return run
