"""Regression checks on committed designs (`pipeline check`).

A design `DIR/NAME.toml` has its references beside it in `DIR/NAME/`:

- `surface.npz`, the reference surface, and `expected.json`, what it gave:

  ```json
  {"efficiency": 0.09336, "stderr": 0.00065, "photons": 200000, "seed": 7,
   "detected": 18672, "tolerance_photons": 127,
   "part": {"efficiency": 0.0948, "stderr": 0.0009, "photons": 100000, "seed": 2,
            "detected": 9480, "tolerance_photons": 90}}
  ```
- `optimizer.json`, a short optimiser run (`pipeline.regression_optimizer`).

Three checks per design (the names `--skip` takes):

- ``trace``: the kernel re-traces the reference surface with the same photons
  and seed.  The answer is deterministic, so the check is two-sided and
  counts photons: it fails when the detected count moves by more than
  `tolerance_photons` either way (a loss, or a leak counted as detections).
  The tolerance is `pipeline.tolerances.PAIRED.detected(photons)`, what a
  rounding difference on another CPU could flip; on the machine that made
  the reference the count is bit-identical, and the line says so.
- ``part``: the surface is shaped again, and the exported part verified
  (`pipeline.verify.stage.verify`): every verify check must run and pass, and
  the mesh engine's detected count on the part must stay within its own
  two-sided tolerance.
- ``optimizer``: a few generations of the optimiser with a fixed seed; the
  history (all but its timing column) and the resulting surface must be
  identical to the reference (`pipeline.regression_optimizer`).

A design without references is "not run" and makes the verdict incomplete
(`pipeline.verdict`); a reference that is there but not valid is bad input.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from pipeline import verdict as rule
from pipeline.errors import InputError, PipelineError
from pipeline.tolerances import PAIRED

#: The checks of one design, in the order they run (`--skip` takes these names).
CHECKS = ("trace", "part", "optimizer")

EXPECTED = "expected.json"
REQUIRED_KEYS = {"efficiency": float, "stderr": float, "photons": int, "seed": int,
                 "detected": int, "tolerance_photons": int}
OPTIONAL_KEYS = {"part": dict, "note": str, "made_by": dict}
PART_KEYS = {"efficiency": float, "stderr": float, "photons": int, "seed": int,
             "detected": int, "tolerance_photons": int}
#: Keys of the earlier one-sided format, refused with a way forward.
OLD_KEYS = ("tolerance_sigma", "verify_photons", "verify_seed")


@dataclass
class CheckResult:
    """The checks of one design: name -> {"status", "message", ...numbers}."""

    design: str
    path: str
    checks: dict = field(default_factory=dict)

    def add(self, name: str, status: str, message: str, **numbers) -> None:
        self.checks[name] = {"status": status, "message": message, **numbers}

    @property
    def verdict(self) -> str:
        return rule.summarise(self.checks)["verdict"]

    @property
    def passed(self) -> bool:
        return self.verdict == rule.PASS


def repository_designs() -> Path | None:
    """The repository's designs/ folder (next to the package), or None when not installed from a checkout."""
    folder = Path(__file__).resolve().parents[1] / "designs"
    return folder if folder.is_dir() else None


def reference_dir(design_path: Path) -> Path:
    return Path(design_path).with_suffix("")


def _typed(data: dict, keys: dict, source: str, prefix: str = "") -> None:
    for key, kind in keys.items():
        if key not in data:
            raise InputError(source, prefix + key, "missing (required)")
        value = data[key]
        ok = isinstance(value, (int, float) if kind is float else kind) and not isinstance(value, bool)
        if not ok:
            raise InputError(source, prefix + key, f"must be a {kind.__name__}, got {value!r}")
    for key in ("photons", "tolerance_photons", "detected"):
        if key in keys and (data[key] < (1 if key == "photons" else 0)):
            raise InputError(source, prefix + key, f"must be {'positive' if key == 'photons' else '>= 0'}, "
                                                   f"got {data[key]}")
    if "detected" in keys and data["detected"] > data["photons"]:
        raise InputError(source, prefix + "detected", f"{data['detected']} exceeds photons {data['photons']}")


def load_expected(path: Path) -> dict:
    """Read and validate expected.json (`InputError` naming the file and the key)."""
    source = str(path)
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(source, None, "no such reference file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(source, None, f"not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(source, None, "must hold a JSON object")
    for key in OLD_KEYS:
        if key in data:
            raise InputError(source, key, "the one-sided format is no longer read: re-adopt the reference "
                             "(pipeline check --adopt DESIGN SURFACE) to get the two-sided one")
    for key in data:
        if key not in REQUIRED_KEYS and key not in OPTIONAL_KEYS:
            raise InputError(source, key, "unknown key")
    _typed(data, REQUIRED_KEYS, source)
    if "part" in data:
        if not isinstance(data["part"], dict):
            raise InputError(source, "part", "must be a table")
        for key in data["part"]:
            if key not in PART_KEYS:
                raise InputError(source, f"part.{key}", "unknown key")
        _typed(data["part"], PART_KEYS, source, "part.")
    return data


# ---- the three checks ---------------------------------------------------------

def _paired_line(what: str, detected: int, photons: int, expected: int, allowed: int) -> str:
    diff = detected - expected
    same = "bit-identical" if diff == 0 else f"{diff:+d} photons"
    return (f"{what} {detected} of {photons} detected ({detected / photons:.5f}), reference {expected}: "
            f"{same} (allowed +-{allowed})")


def check_trace(design, hf, expected: dict) -> tuple[str, str, dict]:
    """The kernel on the reference surface, same photons and seed: (status, message, numbers)."""
    from pipeline.trace.kernel import trace_heightfield
    from pipeline.trace.scene import Scene

    r = trace_heightfield(Scene.from_design(design), hf, expected["photons"], expected["seed"])
    diff = r.detected - expected["detected"]
    allowed = expected["tolerance_photons"]
    numbers = {"detected": r.detected, "expected": expected["detected"], "difference": diff,
               "allowed": allowed, "efficiency": r.efficiency, "stderr": r.stderr}
    line = _paired_line("kernel", r.detected, r.photons, expected["detected"], allowed)
    if abs(diff) > allowed:
        way = "lost" if diff < 0 else "gained (a leak counted as detections?)"
        return rule.FAIL, f"{line}: {abs(diff)} photons {way}", numbers
    return rule.PASS, line, numbers


def check_part(design, hf, expected: dict, surface_path: Path) -> tuple[str, str, dict]:
    """Shape the reference surface again and verify the part: (status, message, numbers)."""
    from pipeline.geometry.stage import shape
    from pipeline.verify.stage import verify

    part = expected.get("part")
    if part is None:
        return rule.NOT_RUN, "expected.json has no part reference (re-adopt to add one)", {}
    with tempfile.TemporaryDirectory(prefix=f"check-{design.name}-") as tmp:
        try:
            shape(design, hf, tmp, source=str(surface_path))
            doc = verify(design, Path(tmp) / "reflector.stl", part["photons"], part["seed"], out_dir=tmp)
        except PipelineError as exc:
            return rule.FAIL, f"the part could not be made or read: {exc}", {}
    diff = doc["detected"] - part["detected"]
    numbers = {"detected": doc["detected"], "expected": part["detected"], "difference": diff,
               "allowed": part["tolerance_photons"], "efficiency": doc["efficiency"],
               "stderr": doc["stderr"], "verify": {k: doc[k] for k in ("verdict", "failures", "not_run")}}
    line = _paired_line("mesh engine on the exported part", doc["detected"], doc["photons"],
                        part["detected"], part["tolerance_photons"])
    problems = []
    if abs(diff) > part["tolerance_photons"]:
        problems.append(f"{abs(diff)} photons {'lost' if diff < 0 else 'gained'}")
    problems += [f"verify check {n} failed: value {doc['checks'][n].get('value')!r}, "
                 f"limit {doc['checks'][n].get('limit')!r}" for n in doc["failures"]]
    if problems:
        return rule.FAIL, f"{line}; " + "; ".join(problems), numbers
    if doc["not_run"]:
        return rule.NOT_RUN, f"{line}; verify checks not run: " + ", ".join(
            f"{n} ({doc['checks'][n].get('skipped')})" for n in doc["not_run"]), numbers
    return rule.PASS, f"{line}; every verify check passed", numbers


def check_design(design_path: Path, skip=()) -> CheckResult:
    """Run every regression check of one committed design that is not in `skip`.

    Raises
    ------
    InputError
        The design file does not validate (a committed design must).
    """
    from pipeline.design import load_design
    from pipeline.regression_optimizer import check_optimizer
    from pipeline.surface_io import load_surface

    design_path = Path(design_path)
    design = load_design(design_path)
    result = CheckResult(design.name, str(design_path))
    ref = reference_dir(design_path)
    adopt = f"pipeline check --adopt {design_path} SURFACE"
    hf = expected = None
    why = f"no reference {ref / EXPECTED} (make one: {adopt})"
    if (ref / EXPECTED).is_file():   # a reference that is there must be valid: bad input otherwise
        expected = load_expected(ref / EXPECTED)
        box = design.box
        hf = load_surface(ref / "surface.npz", box.width, box.depth, box.height)

    trace_diff = None
    for name in CHECKS:
        if name in skip:
            result.add(name, rule.SKIPPED, "skipped on request (--skip)")
            continue
        if name == "optimizer":
            status, message, numbers = check_optimizer(design, design_path, trace_diff)
        elif expected is None:
            status, message, numbers = rule.NOT_RUN, why, {}
        elif name == "trace":
            status, message, numbers = check_trace(design, hf, expected)
            trace_diff = numbers["difference"]
        else:
            status, message, numbers = check_part(design, hf, expected, ref / "surface.npz")
        result.add(name, status, message, **numbers)
    return result


def find_designs(folder: str | Path | None) -> list[Path]:
    """The `*.toml` designs of `folder` (default: the repository's designs/), in name order."""
    if folder is None:
        folder = repository_designs()
        if folder is None:
            raise InputError("command line", "DIR", "no designs folder found next to the package: "
                             "pass the folder of designs (the repository's designs/)")
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(str(folder), None, "no such designs folder")
    designs = sorted(folder.glob("*.toml"))
    if not designs:
        raise InputError(str(folder), None, "holds no *.toml design")
    return designs


def check_all(folder: str | Path | None = None, skip=()) -> list[CheckResult]:
    """Check every design of `folder` (default: the repository's designs/), in name order."""
    designs = find_designs(folder)
    from pipeline.design import load_design

    for p in designs:          # every committed design must validate before any work starts
        load_design(p)
    return [check_design(p, skip) for p in designs]


# ---- adopting a reference ---------------------------------------------------------

def adopt_reference(design_path: Path, surface_path: Path, *, photons: int = 200_000,
                    seed: int = 7, part_photons: int = 100_000, part_seed: int | None = None,
                    note: str = "") -> dict:
    """Make `surface_path` the reference of the design at `design_path`.

    Traces it with the kernel, shapes and verifies its part (which must pass
    every verify check), and writes `NAME/surface.npz` and `NAME/expected.json`
    beside the design (atomically).  Returns expected.json.

    Raises
    ------
    CheckFailed
        The part does not pass verification: a reference must.
    """
    import shutil

    from pipeline.atomic import write_json, write_with
    from pipeline.design import load_design
    from pipeline.errors import CheckFailed
    from pipeline.geometry.stage import shape
    from pipeline.surface_io import load_surface
    from pipeline.trace.kernel import trace_heightfield
    from pipeline.trace.scene import Scene
    from pipeline.verify.stage import verify

    design = load_design(design_path)
    box = design.box
    hf = load_surface(surface_path, box.width, box.depth, box.height)
    traced = trace_heightfield(Scene.from_design(design), hf, photons, seed)
    part_seed = design.verify.seed if part_seed is None else part_seed
    with tempfile.TemporaryDirectory(prefix=f"adopt-{design.name}-") as tmp:
        shape(design, hf, tmp, source=str(surface_path))
        doc = verify(design, Path(tmp) / "reflector.stl", part_photons, part_seed, out_dir=tmp)
    if doc["verdict"] != rule.PASS:
        raise CheckFailed(f"{surface_path}: its part does not pass verification "
                          f"({rule.describe(doc)}): not adopted")
    expected = {
        "efficiency": traced.efficiency, "stderr": traced.stderr, "photons": photons, "seed": seed,
        "detected": int(traced.detected), "tolerance_photons": PAIRED.detected(photons),
        "part": {"efficiency": doc["efficiency"], "stderr": doc["stderr"], "photons": part_photons,
                 "seed": part_seed, "detected": doc["detected"],
                 "tolerance_photons": PAIRED.detected(part_photons)},
        "made_by": machine(),
    }
    if note:
        expected["note"] = note
    ref = reference_dir(Path(design_path))
    if Path(surface_path).resolve() != (ref / "surface.npz").resolve():
        write_with(ref / "surface.npz", lambda tmp: shutil.copyfile(surface_path, tmp))
    write_json(ref / EXPECTED, expected)
    return expected


def machine() -> dict:
    """Where a reference was made: versions and CPU, for the messages of a later mismatch."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    import pipeline

    out = {"pipeline": pipeline.__version__, "python": platform.python_version(),
           "machine": platform.machine(), "cpu": _cpu_name()}
    for dist in ("numpy", "numba", "scipy", "embreex", "manifold3d"):
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            pass
    return out


def _cpu_name() -> str:
    try:
        import llvmlite.binding as llvm

        return llvm.get_host_cpu_name()
    except Exception:  # noqa: BLE001 - informative only
        import platform

        return platform.processor() or "unknown"
