"""Regression checks on committed designs (`pipeline check`).

A design `DIR/NAME.toml` may have a reference result beside it:
`DIR/NAME/surface.npz` (the reference surface) and `DIR/NAME/expected.json`:

```json
{"efficiency": 0.52, "stderr": 0.0011, "photons": 200000, "seed": 7,
 "tolerance_sigma": 3.0, "verify_photons": 100000}
```

`check_design` re-traces the reference surface with the kernel (same photons
and seed), fails when the efficiency falls more than `tolerance_sigma`
combined standard errors below the expectation, then re-shapes the surface,
verifies the exported part (mesh engine and printability) and fails when the
part stops being valid.  Every failure names the design and the numbers.
"""

from __future__ import annotations

import json
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.errors import InputError

REFERENCE_KEYS = {"efficiency": float, "stderr": float, "photons": int, "seed": int,
                  "tolerance_sigma": float}
OPTIONAL_KEYS = {"verify_photons": int, "verify_seed": int, "note": str, "made_by": dict}


@dataclass
class CheckResult:
    design: str
    status: str                   # "pass" | "fail" | "no reference"
    failures: list[str] = field(default_factory=list)
    numbers: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return self.status != "fail"


def load_expected(path: Path) -> dict:
    """Read and validate expected.json."""
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(str(path), None, "no such reference file") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(str(path), None, f"not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(str(path), None, "must hold a JSON object")
    for key, kind in REFERENCE_KEYS.items():
        if key not in data:
            raise InputError(str(path), key, "missing (required)")
        if not isinstance(data[key], (int, float) if kind is float else kind) or isinstance(data[key], bool):
            raise InputError(str(path), key, f"must be a {kind.__name__}, got {data[key]!r}")
    for key in data:
        if key not in REFERENCE_KEYS and key not in OPTIONAL_KEYS:
            raise InputError(str(path), key, "unknown key")
    if data["photons"] < 1 or data["tolerance_sigma"] <= 0:
        raise InputError(str(path), "photons" if data["photons"] < 1 else "tolerance_sigma",
                         "must be positive")
    return data


def reference_dir(design_path: Path) -> Path:
    return design_path.with_suffix("")


def check_design(design_path: Path) -> CheckResult:
    """Run every regression check of one committed design."""
    from pipeline.design import load_design
    from pipeline.surface_io import load_surface
    from pipeline.trace.kernel import trace_heightfield
    from pipeline.trace.scene import Scene

    design = load_design(design_path)
    ref = reference_dir(design_path)
    if not (ref / "expected.json").is_file():
        return CheckResult(design.name, "no reference")
    expected = load_expected(ref / "expected.json")
    box = design.box
    hf = load_surface(ref / "surface.npz", box.width, box.depth, box.height)
    result = CheckResult(design.name, "pass")

    traced = trace_heightfield(Scene.from_design(design), hf, expected["photons"], expected["seed"])
    combined = math.hypot(expected["stderr"], traced.stderr)
    floor = expected["efficiency"] - expected["tolerance_sigma"] * combined
    result.numbers["efficiency"] = traced.efficiency
    result.numbers["stderr"] = traced.stderr
    result.numbers["expected"] = expected["efficiency"]
    result.numbers["floor"] = floor
    if traced.efficiency < floor:
        result.failures.append(
            f"efficiency {traced.efficiency:.4f} +- {traced.stderr:.4f} is below the expected "
            f"{expected['efficiency']:.4f} - {expected['tolerance_sigma']:g} sigma = {floor:.4f}")

    from pipeline.errors import PipelineError
    from pipeline.geometry.stage import shape
    from pipeline.verify.stage import verify

    with tempfile.TemporaryDirectory(prefix=f"check-{design.name}-") as tmp:
        try:
            shape(design, hf, tmp, source=str(ref / "surface.npz"))
            checked = verify(design, Path(tmp) / "reflector.stl", expected.get("verify_photons"),
                             expected.get("verify_seed"), out_dir=tmp)
        except PipelineError as exc:
            result.failures.append(f"the part could not be made or read: {exc}")
        else:
            result.numbers["part_efficiency"] = checked.get("efficiency")
            result.numbers["part_stderr"] = checked.get("stderr")
            for name, c in checked.get("checks", {}).items():
                if not c.get("pass"):
                    result.failures.append(
                        f"part check {name} failed: value {c.get('value')!r}, limit {c.get('limit')!r}")
    if result.failures:
        result.status = "fail"
    return result


def adopt_reference(design_path: Path, surface_path: Path, *, photons: int = 200_000,
                    seed: int = 7, tolerance_sigma: float = 3.0,
                    verify_photons: int = 100_000, note: str = "") -> dict:
    """Make `surface_path` the reference result of the design at `design_path`.

    Traces it with the kernel and writes `NAME/surface.npz` and
    `NAME/expected.json` beside the design (atomically).  Returns expected.json.
    """
    import shutil

    from pipeline.atomic import write_json, write_with
    from pipeline.design import load_design
    from pipeline.surface_io import load_surface
    from pipeline.trace.kernel import trace_heightfield
    from pipeline.trace.scene import Scene

    design = load_design(design_path)
    box = design.box
    hf = load_surface(surface_path, box.width, box.depth, box.height)
    traced = trace_heightfield(Scene.from_design(design), hf, photons, seed)
    ref = reference_dir(Path(design_path))
    expected = {"efficiency": traced.efficiency, "stderr": traced.stderr, "photons": photons,
                "seed": seed, "tolerance_sigma": tolerance_sigma, "verify_photons": verify_photons}
    if note:
        expected["note"] = note
    if Path(surface_path).resolve() != (ref / "surface.npz").resolve():
        write_with(ref / "surface.npz", lambda tmp: shutil.copyfile(surface_path, tmp))
    write_json(ref / "expected.json", expected)
    return expected


def check_all(folder: str | Path = "designs") -> list[CheckResult]:
    """Check every `*.toml` design in `folder`, in name order."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(str(folder), None, "no such designs folder")
    designs = sorted(folder.glob("*.toml"))
    if not designs:
        raise InputError(str(folder), None, "holds no *.toml design")
    return [check_design(p) for p in designs]
