"""Everything a resumed run must reproduce, read generically from a run folder.

Not only surface.npz and surface.json: every array in checkpoint.npz and its
whole JSON meta (the RNG state included), and history.csv, all but the
columns and keys that hold wall time.  Generic on purpose -- whatever the
optimiser keeps in its checkpoint, a resume that loses or changes it shows.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

#: Keys (at any depth of the checkpoint meta) and history.csv columns that hold wall time.
TIMING = {"seconds"}
#: Output files compared byte for byte: surface.json and every array file but the checkpoint
#: (surface.npz, and whatever else the optimiser saves, such as initial.npz).
JSON_OUTPUTS = ("surface.json",)


def _drop_timing(x):
    if isinstance(x, dict):
        return {k: _drop_timing(v) for k, v in x.items() if k not in TIMING}
    if isinstance(x, list):
        return [_drop_timing(v) for v in x]
    return x


def run_state(folder: str | Path) -> dict:
    """{"arrays": {name: array}, "meta": dict, "history": [[cell]], "files": {name: bytes}}."""
    folder = Path(folder)
    with np.load(folder / "checkpoint.npz", allow_pickle=False) as data:
        arrays = {k: data[k].copy() for k in data.files if k != "meta"}
        meta = json.loads(str(data["meta"])) if "meta" in data.files else {}
    rows = list(csv.reader(io.StringIO((folder / "history.csv").read_text(encoding="utf-8"))))
    keep = [i for i, name in enumerate(rows[0]) if name not in TIMING]
    history = [[row[i] for i in keep] for row in rows]
    names = [p.name for p in sorted(folder.glob("*.npz")) if p.name != "checkpoint.npz"]
    names += [n for n in JSON_OUTPUTS if (folder / n).is_file()]
    files = {name: (folder / name).read_bytes() for name in names}
    return {"arrays": arrays, "meta": _drop_timing(meta), "history": history, "files": files}


def assert_same_state(a: dict, b: dict) -> None:
    """Every array, the meta, the history and the outputs of two run states are identical."""
    assert sorted(a["arrays"]) == sorted(b["arrays"]), "checkpoint arrays differ in name"
    for name in a["arrays"]:
        x, y = a["arrays"][name], b["arrays"][name]
        assert x.dtype == y.dtype and x.shape == y.shape, f"checkpoint array {name}: {x.shape} vs {y.shape}"
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), f"checkpoint array {name} differs"
    assert a["meta"] == b["meta"], "checkpoint meta differs (RNG state, counters, fingerprint)"
    assert a["history"] == b["history"], "history.csv differs (timing aside)"
    assert sorted(a["files"]) == sorted(b["files"]), (sorted(a["files"]), sorted(b["files"]))
    assert {"surface.npz", "surface.json"} <= set(a["files"])
    for name in a["files"]:
        assert a["files"][name] == b["files"][name], f"{name} differs"
