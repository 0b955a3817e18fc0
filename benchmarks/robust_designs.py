"""Nominal against robust designs under the same tolerance analysis (docs/results.md, issue 12).

    python benchmarks/robust_designs.py                       # arapuca-parallel and antenna
    python benchmarks/robust_designs.py --designs antenna     # one (any committed design)
    python benchmarks/robust_designs.py --reuse               # skip runs already in exports/robust/

For each committed design: `pipeline optimize` with `[ga] objective =
"nominal"` (the default) and `"robust"`, every other setting the design's
(seed 1), each timed; `pipeline shape` of both; then `pipeline tolerance`
of both parts with the default `[tolerance]` (an FDM print: 0.2 mm layers
face up) and with `layer = 0` (a face smoothed after printing, or milled, or
covered with foil), the same photons (20,000 per part, seed 3) for every
part of a design.  Run folders go to exports/robust/DESIGN-OBJECTIVE/; the
table (markdown) to stdout.  The machine's load is printed beside the
timings: they are wall times on whatever else runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.design import load_design  # noqa: E402

DESIGNS = ("arapuca-parallel", "antenna")
OBJECTIVES = ("nominal", "robust")


def _load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def run_one(name: str, objective: str, out: Path, reuse: bool) -> dict:
    from pipeline.ga.run import optimize
    from pipeline.geometry.stage import shape
    from pipeline.tolerance.settings import ToleranceSettings
    from pipeline.tolerance.stage import tolerance

    design = load_design(ROOT / "designs" / f"{name}.toml")
    design = design.replace(ga=dataclasses.replace(design.ga, objective=objective))
    row = {"design": name, "objective": objective}
    if not (reuse and (out / "surface.json").is_file()):
        t0 = time.perf_counter()
        optimize(design, out)
        row["optimize_s"] = time.perf_counter() - t0
        row["load_after_optimize"] = _load()
    if not (reuse and (out / "reflector.stl").is_file()):
        # the analysis traces the STL (and reads the print copy's transform from geometry.json):
        # no STEP or GDML needed, so none is built (they are the slow part of shape)
        part = design.replace(export=dataclasses.replace(design.export, step=False, gdml=False))
        shape(part, optimized_surface(design, out), out, source=str(out / "surface.npz"))
    history = (out / "history.csv").read_text().strip().splitlines()
    row["search_s"] = float(history[-1].split(",")[-1])   # the optimiser's own clock (history.csv)
    sj = json.loads((out / "surface.json").read_text())
    row |= {"surface": sj["efficiency"], "surface_stderr": sj["stderr"],
            "selection_fitness": sj["made_by"]["selection_fitness"]}
    for label, settings in (("printed", ToleranceSettings()), ("smoothed", ToleranceSettings(layer=0.0))):
        doc = tolerance(design.replace(tolerance=settings), out / "reflector.stl", out_dir=out / label)
        worst = min(doc["cases"], key=lambda c: c["efficiency"] if c["kind"] != "layer" else 2.0)
        row[label] = {"nominal": doc["nominal"]["efficiency"], "p5": doc["p5"], "median": doc["median"],
                      "worst": doc["worst"], "worst_case": worst, "seconds": doc["timings_s"]["total"],
                      "cases": {f"{c['kind']} {c['value']:+.3g}": c["efficiency"] for c in doc["cases"]}}
    return row


def optimized_surface(design, out: Path):
    from pipeline.surface_io import load_surface

    b = design.box
    return load_surface(out / "surface.npz", b.width, b.depth, b.height)


def table(rows: list[dict]) -> str:
    lines = ["| design | objective | surface (200k fresh photons) | part, as designed | worst mounting/warp/finish case | "
             "random parts, smoothed face: p5 / median / worst | random parts, printed 0.2 mm face up: median | optimize, s (search loop) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s, p = r["smoothed"], r["printed"]
        w = s["worst_case"]
        lines.append(
            f"| {r['design']} | {r['objective']} | {r['surface']:.4f} +- {r['surface_stderr']:.4f} | "
            f"{s['nominal']:.4f} | {w['kind']} {w['value']:+.3g} {w['unit']}: {w['efficiency']:.4f} | "
            f"{s['p5']:.4f} / {s['median']:.4f} / {s['worst']:.4f} | {p['median']:.4f} | "
            f"{r.get('optimize_s', float('nan')):.0f} ({r['search_s']:.0f}) |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    committed = sorted(f.stem for f in (ROOT / "designs").glob("*.toml"))
    p.add_argument("--designs", nargs="+", default=list(DESIGNS), choices=committed)
    p.add_argument("--out", default=str(ROOT / "exports" / "robust"))
    p.add_argument("--reuse", action="store_true", help="keep optimiser runs and parts already there")
    args = p.parse_args(argv)
    print(f"machine: {os.cpu_count()} cpus, load {_load()} (1/5/15 min) at start", flush=True)
    rows = []
    for name in args.designs:
        for objective in OBJECTIVES:
            row = run_one(name, objective, Path(args.out) / f"{name}-{objective}", args.reuse)
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(f"load at the end: {_load()}")
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
