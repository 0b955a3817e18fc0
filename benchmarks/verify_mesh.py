"""Seconds of `pipeline verify` on an exported 64 x 64 part with 1e6 photons.

    python benchmarks/verify_mesh.py [--design designs/arapuca-parallel.toml]
        [--n 64] [--photons 1000000] [--repeats 3] [--seed 7] [--step]

Shapes a GA-like 64 x 64 surface (8 x 8 random Fourier modes around 10 mm,
clipped as the GA clips: the same surface as benchmarks/shape_export.py) once
with the geometry stage, then runs the real command
(`python -m pipeline verify DESIGN --mesh reflector.stl --photons N --json`,
a fresh process: imports included) `--repeats` times and reports the median
wall time and the median of each part of verify.json's timings (load,
printability checks, re-trace).  `--step` also times reflector.step.
Target (issue 5): <= 30 s.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from helpers import ga_like_surface  # noqa: E402


def time_verify(design_path: str, mesh: Path, photons: int, repeats: int) -> dict:
    walls, parts, doc = [], {}, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-m", "pipeline", "verify", design_path, "--mesh", str(mesh),
                              "--photons", str(photons), "--json"], cwd=ROOT, capture_output=True, text=True)
        walls.append(time.perf_counter() - t0)
        if out.returncode not in (0, 1):
            raise SystemExit(f"verify failed ({out.returncode}): {out.stderr}")
        doc = json.loads(out.stdout)
        for k, v in doc["timings_s"].items():
            parts.setdefault(k, []).append(v)
    return {"wall_s": statistics.median(walls), "walls_s": walls,
            "parts_s": {k: statistics.median(v) for k, v in parts.items()},
            "triangles": doc["part"]["triangles"], "efficiency": doc["efficiency"], "stderr": doc["stderr"],
            "pass": doc["pass"], "failures": doc["failures"], "z": doc["z"],
            "engines_agree_z": doc["checks"]["engines_agree"]["value"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--design", default=str(ROOT / "designs" / "arapuca-parallel.toml"))
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--photons", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--step", action="store_true", help="also time reflector.step")
    args = ap.parse_args()

    from pipeline.design import load_design
    from pipeline.geometry.stage import shape

    design = load_design(args.design)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        shape(design, ga_like_surface(design, args.n, args.seed), tmp)
        print(f"shape: {time.perf_counter() - t0:.1f} s (not timed below)")
        files = [tmp / "reflector.stl"] + ([tmp / "reflector.step"] if args.step else [])
        for mesh in files:
            r = time_verify(args.design, mesh, args.photons, args.repeats)
            parts = ", ".join(f"{k} {v:.2f}" for k, v in r["parts_s"].items())
            print(f"{mesh.name}: {r['triangles']} triangles, {args.photons} photons: median {r['wall_s']:.2f} s "
                  f"(runs {', '.join(f'{w:.2f}' for w in r['walls_s'])}); {parts}")
            print(f"  efficiency {r['efficiency']:.5f} +- {r['stderr']:.5f}, z vs claim {r['z']}, "
                  f"engines_agree z {r['engines_agree_z']}, pass {r['pass']} {r['failures']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
