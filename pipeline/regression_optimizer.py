"""The optimiser's regression check: a short run with a fixed seed, compared with its reference.

`pipeline check` runs the design's own optimiser (`pipeline.ga.run.optimize`,
its public function) with the design's settings except a small budget
(`SHORT`: a few generations of a small population) and compares, against
`designs/NAME/optimizer.json`:

- every column of history.csv except the timing ones (`TIMING_COLUMNS`),
  cell by cell, as written;
- the result in surface.json (`RESULT_KEYS`) and the SHA-256 of the
  surface's heights; where only that hash differs, the heights' weighted
  means (`surface_probes`) to within PROBE_TOLERANCE_MM.

Same seed, same code, same machine: the run is bit-identical, so any change
of the optimiser (an operator, a default, a seed) or of the tracer under it
shows up.  On another CPU the heights may differ in a last bit (on an AMD
EPYC every history line and surface.json number of two references made on
an Intel Rocket Lake was equal, the heights' hash not; most likely the
linear algebra, as OpenBLAS picks its kernels per CPU), so the
heights then count as equal when every probe is within a micrometre's
thousandth: an optimiser that changed moves a height by far more.

When the optimiser is changed on purpose, re-adopt:

    pipeline check --adopt-optimizer designs/NAME.toml [designs/OTHER.toml ...]

The history is chaotic in single photons (one photon can reorder two
individuals and so every generation after), so a tracer that is not
bit-identical to the reference machine's (the ``trace`` check saw a
difference) makes this check "not run", never a false failure.  NumPy does
not promise its Generator streams across versions: after an upgrade that
changes them the mismatch names both versions.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import tempfile
from pathlib import Path

import numpy as np

from pipeline import verdict as rule
from pipeline.errors import InputError

NAME = "optimizer.json"
#: The small budget: generations after the initial one, individuals, photons per
#: evaluation per sign-test batch.  60 evaluations of 1,000 photons: ~1 s a design.
SHORT = {"generations": 4, "population": 12, "photons_per_batch": 100, "retrace_photons": 20_000}
#: history.csv columns that hold wall time, not results.
TIMING_COLUMNS = ("seconds",)
#: surface.json keys compared.
RESULT_KEYS = ("efficiency", "stderr", "photons", "generation", "evaluations")
#: The heights' probes: this many weighted means, each with its own fixed weights, and the
#: largest difference (mm) at which two surfaces' probes count as equal.  A weight is at
#: least half the mean weight, so one of n nodes moved by d moves every probe by at least
#: d / (2 n): on a 64 x 64 grid one node moved by 8.2e-6 mm shows.
PROBES = 8
PROBE_TOLERANCE_MM = 1e-9


def short_design(design, short: dict = SHORT):
    """`design` with the optimiser's budget made small (settings checked as the CLI checks them).

    Every budget setting the optimiser has is set: generations and population, the
    photons per evaluation and of the final re-trace, and a total evaluation budget
    (``evaluations``, where the optimiser has one) of population x (generations + 1).
    """
    from pipeline.ga.settings import override

    budget = {"generations": short["generations"], "population": short["population"],
              "photons": short["photons_per_batch"] * design.ga.batches,
              "retrace_photons": short["retrace_photons"],
              "evaluations": short["population"] * (short["generations"] + 1)}
    known = {f.name for f in dataclasses.fields(design.ga)}
    ga = override(design.ga, source="pipeline check", **{k: v for k, v in budget.items() if k in known})
    return design.replace(ga=ga)


def fingerprint(design) -> str:
    """SHA-256 of the settings the run depends on (all but the design's name and paths)."""
    doc = {k: dataclasses.asdict(getattr(design, k)) for k in ("box", "source", "optics", "surface", "ga")}
    doc["sensors"] = [dataclasses.asdict(s) for s in getattr(design, "sensors", (design.sensor,))]
    text = json.dumps(doc, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def surface_probes(z: np.ndarray) -> list[float]:
    """`PROBES` weighted means of the heights ``(ny, nx)``, mm: weights in [1/2, 3/2], fixed per probe.

    The weights are a closed formula of the node's indices (no random stream,
    so they are the same under every NumPy).
    """
    z = np.asarray(z, dtype=np.float64)
    j, i = np.meshgrid(np.arange(z.shape[0]), np.arange(z.shape[1]), indexing="ij")
    out = []
    for k in range(1, PROBES + 1):
        w = 1.0 + 0.5 * np.sin(1.7 * k * i + 2.9 * k * j + k)
        out.append(float(np.sum(w * z) / np.sum(w)))
    return out


def run_short(design, short: dict = SHORT) -> dict:
    """Run the optimiser on the short budget in a temporary folder; what the reference holds."""
    from pipeline.ga.run import optimize

    small = short_design(design, short)
    with tempfile.TemporaryDirectory(prefix=f"check-optimizer-{design.name}-") as tmp:
        optimize(small, tmp)
        text = (Path(tmp) / "history.csv").read_text(encoding="utf-8")
        surface = json.loads((Path(tmp) / "surface.json").read_text(encoding="utf-8"))
        with np.load(Path(tmp) / "surface.npz", allow_pickle=False) as data:
            z = np.ascontiguousarray(data["z"], dtype=np.float64)
    rows = list(csv.reader(io.StringIO(text)))
    header, body = rows[0], rows[1:]
    keep = [i for i, name in enumerate(header) if name not in TIMING_COLUMNS]
    return {
        "short": dict(short),
        "fingerprint": fingerprint(small),
        "columns": [header[i] for i in keep],
        "history": [[row[i] for i in keep] for row in body],
        "result": {k: surface.get(k) for k in RESULT_KEYS},
        "surface_sha256": hashlib.sha256(z.tobytes()).hexdigest(),
        "surface_probes": surface_probes(z),
    }


def adopt_optimizer(design_path: str | Path, note: str = "") -> dict:
    """Run the short optimiser on the design and write `NAME/optimizer.json` beside it."""
    from pipeline.atomic import write_json
    from pipeline.design import load_design
    from pipeline.regression import machine, reference_dir

    design = load_design(design_path)
    doc = run_short(design) | {"made_by": machine()}
    if note:
        doc["note"] = note
    write_json(reference_dir(Path(design_path)) / NAME, doc)
    return doc


def load_reference(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(str(path), None, f"not a readable JSON file ({exc})") from None
    for key in ("short", "columns", "history", "result", "surface_sha256"):
        if key not in doc:
            raise InputError(str(path), key, "missing (required)")
    if not isinstance(doc["short"], dict) or set(doc["short"]) != set(SHORT):
        raise InputError(str(path), "short", f"must hold {', '.join(SHORT)}")
    return doc


def _first_difference(ref: dict, now: dict) -> str | None:
    if ref["columns"] != now["columns"]:
        return f"history columns {now['columns']} differ from the reference's {ref['columns']}"
    if len(ref["history"]) != len(now["history"]):
        return f"{len(now['history'])} history lines, the reference has {len(ref['history'])}"
    for a, b in zip(ref["history"], now["history"]):
        for col, x, y in zip(now["columns"], a, b):
            if x != y:
                return f"history line of generation {b[0]}, column {col}: {y}, reference {x}"
    for key in RESULT_KEYS:
        if ref["result"].get(key) != now["result"].get(key):
            return f"surface.json {key}: {now['result'].get(key)}, reference {ref['result'].get(key)}"
    if ref["surface_sha256"] != now["surface_sha256"] and not _probes_equal(ref, now):
        return "the resulting surface's heights differ from the reference's (same history)"
    return None


def _probes_equal(ref: dict, now: dict) -> bool:
    """Whether the heights' probes agree to PROBE_TOLERANCE_MM (a reference without probes: no)."""
    a = ref.get("surface_probes")
    if not isinstance(a, list) or len(a) != PROBES:
        return False
    return all(abs(float(x) - y) <= PROBE_TOLERANCE_MM for x, y in zip(a, now["surface_probes"]))


def _versions_note(ref: dict) -> str:
    from pipeline.regression import machine

    then, now = ref.get("made_by", {}), machine()
    changed = [f"{k} {then[k]} -> {now[k]}" for k in ("numpy", "numba", "cpu", "python")
               if k in then and then[k] != now.get(k)]
    return f" (since the reference: {', '.join(changed)})" if changed else ""


def check_optimizer(design, design_path: Path, trace_difference: int | None) -> tuple[str, str, dict]:
    """Run the short optimiser and compare it with `NAME/optimizer.json`: (status, message, numbers).

    `trace_difference` is the ``trace`` check's photon difference on the
    reference surface (None when it did not run): a non-zero one means this
    machine's tracer is not bit-identical to the reference machine's.
    """
    from pipeline.regression import reference_dir

    design_path = Path(design_path)
    path = reference_dir(design_path) / NAME
    adopt = f"pipeline check --adopt-optimizer {design_path}"
    if not path.is_file():
        return rule.NOT_RUN, f"no reference {path} (make one: {adopt})", {}
    if trace_difference:
        return rule.NOT_RUN, (
            f"this machine's tracer differs from the reference machine's by {trace_difference:+d} photons "
            "on the reference surface, so the optimiser's history (one photon can reorder it) cannot be "
            f"compared bit for bit; re-adopt on this machine ({adopt}) or --skip optimizer"), {}
    ref = load_reference(path)          # there but not valid: bad input (InputError)
    now = run_short(design, ref["short"])
    generations = len(now["history"])
    numbers = {"generations": generations, "evaluations": now["result"].get("evaluations")}
    diff = _first_difference(ref, now)
    if diff is None:
        heights = "" if ref["surface_sha256"] == now["surface_sha256"] else (
            f", the heights equal to {PROBE_TOLERANCE_MM:g} mm but not bit for bit{_versions_note(ref)}")
        return rule.PASS, (f"{generations} history lines, {numbers['evaluations']} evaluations: history and "
                           f"result identical to {path}{heights}"), numbers
    why = ""
    if ref.get("fingerprint") and ref["fingerprint"] != now["fingerprint"]:
        why = " (the design's settings changed since the reference was adopted)"
    return rule.FAIL, (f"{diff}{why}{_versions_note(ref)}; if the optimiser changed on purpose, "
                       f"re-adopt: {adopt}"), numbers
