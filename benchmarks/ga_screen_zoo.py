"""The GA's screened default against the paper's exact GA on a generated zoo, paired.

    python benchmarks/ga_screen_zoo.py --seed 2 [--out exports/ga-screen-zoo] [--screen 0.1]

Runs `--optimizer ga` on every design of `design_zoo.generate_zoo(SEED)` (on
ours' grid, optimiser seed 1, the zoo's 5,000 evaluations) twice: with
``screen = 1``, the paper's GA exactly (every individual on all its photons,
the zoo's `paper_ga` baseline), and with the screening share ``--screen``
(the GA's default, docs/optimizer.md "Screened generations").  Both results
are traced on the zoo's same fresh photons.  Per design it prints both
efficiencies, both wall times, whether the two surfaces are the same bytes,
and whether the exact run ended on its generation 0's best surface (where it
did not, a later decision of the GA reached the result, and the screened run
had to make it too).  A finished design is not re-run (its JSON record stays
in --out).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import pipeline  # noqa: E402,F401  (before numpy: its BLAS thread pin)
import numpy as np  # noqa: E402

import design_zoo  # noqa: E402
from pipeline.design import design_from_dict  # noqa: E402
from pipeline.ga.run import optimize  # noqa: E402


def run_design(table: dict, screen: float, out: Path) -> dict:
    design = design_zoo.on_ours_grid(design_from_dict(table, table["name"]))
    rec, surfaces = {}, []
    for label, share in (("exact", 1.0), ("screened", screen)):
        d = design.replace(ga=dataclasses.replace(design.ga, optimizer="ga", screen=share))
        t0 = time.perf_counter()
        res = optimize(d, out / table["name"] / label)
        rec[f"{label}_seconds"] = time.perf_counter() - t0
        surfaces.append(res.surface.z)
    initial = np.load(out / table["name"] / "exact" / "initial.npz")["z"]
    eff, err = design_zoo.final_efficiencies(design, np.stack(surfaces))
    rec.update(exact=float(eff[0]), screened=float(eff[1]), stderr=float(err.max()),
               same_surface=bool(np.array_equal(surfaces[0], surfaces[1])),
               exact_is_initial=bool(np.array_equal(surfaces[0], initial)))
    return rec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--screen", type=float, default=0.1)
    ap.add_argument("--out", type=Path, default=ROOT / "exports" / "ga-screen-zoo")
    args = ap.parse_args(argv)
    out = args.out / str(args.seed)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for family, table in design_zoo.generate_zoo(args.seed):
        path = out / f"{table['name']}.json"
        if not path.is_file():
            rec = run_design(table, args.screen, out) | {"family": family}
            path.write_text(json.dumps(rec, indent=1))
        rec = json.loads(path.read_text())
        rows.append(rec)
        print(f"{table['name']:28s} exact {rec['exact']:.4f} screened {rec['screened']:.4f} "
              f"+- {rec['stderr']:.4f}  {rec['exact_seconds']:6.1f} s -> {rec['screened_seconds']:6.1f} s  "
              f"same surface: {rec['same_surface']}  exact ends on its initial best: "
              f"{rec['exact_is_initial']}", flush=True)
    ratio = np.array([r["screened_seconds"] / r["exact_seconds"] for r in rows])
    print(json.dumps({
        "designs": len(rows), "same_surface": sum(r["same_surface"] for r in rows),
        "exact_not_on_initial_best": sum(not r["exact_is_initial"] for r in rows),
        "time_ratio_min_median_max": [round(float(v), 3) for v in
                                      (ratio.min(), np.median(ratio), ratio.max())],
        "seconds_exact": round(sum(r["exact_seconds"] for r in rows), 1),
        "seconds_screened": round(sum(r["screened_seconds"] for r in rows), 1)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
