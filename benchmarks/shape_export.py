"""Seconds of `pipeline shape` for a 64 x 64 surface, each format separately.

    python benchmarks/shape_export.py [--design designs/arapuca-parallel.toml]
        [--n 64] [--repeats 3] [--seed 7]

The surface is a GA-like individual: 8 x 8 random Fourier modes (the GA's own
chromosome, `pipeline.ga.chromosome`) around 10 mm, clipped into (0.5, H] as
the GA clips, so it has the plateaus and kinks a real optimum has.  Runs the
real command (`python -m pipeline shape`, a fresh process: imports included)
`--repeats` times, and reports the median wall time and the median of each
stage's time from geometry.json (smoothing, solid, checks, STL, 3MF, print
copy, STEP, efficiency).  Target (issue 4): <= 10 s in all.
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--design", default=str(ROOT / "designs" / "arapuca-parallel.toml"))
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()

    from pipeline.design import load_design
    from pipeline.surface_io import save_surface

    design = load_design(args.design)
    walls, stages, info = [], {}, None
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        surface = tmp / "surface.npz"
        save_surface(surface, ga_like_surface(design, args.n, args.seed))
        for k in range(args.repeats):
            out = tmp / f"out{k}"
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "pipeline", "shape", args.design,
                            "--surface", str(surface), "--out", str(out)],
                           check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
            walls.append(time.perf_counter() - t0)
            info = json.loads((out / "geometry.json").read_text())
            for key, sec in info["timings_s"].items():
                stages.setdefault(key, []).append(sec)
            print(f"run {k + 1}: {walls[-1]:.2f} s", flush=True)
    summary = {
        "design": Path(args.design).name, "grid": [args.n, args.n], "repeats": args.repeats,
        "wall_s_median": statistics.median(walls),
        "stages_s_median": {k: statistics.median(v) for k, v in stages.items()},
        "triangles": info["triangles"], "mesh_grid": info["mesh_grid"],
        "volume_mm3": info["volume_mm3"], "step_volume_vs_stl_rel": info["step"]["volume_vs_stl_rel"],
        "smoothing_departure_max_mm": info["smoothing"]["departure_max_mm"],
        "smoothing_departure_rms_mm": info["smoothing"]["departure_rms_mm"],
        "optical_face_departure_max_mm": info["optical_face_departure"]["max_mm"],
        "thickness_min_mm": info["thickness"]["min_measured_mm"],
        "efficiency": info["efficiency"],
        "bytes": {v["file"]: v["bytes"] for v in info["files"].values()},
    }
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
