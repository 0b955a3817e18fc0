"""Designs the zoo does not draw, through `pipeline run` with every default (docs/results.md).

    python benchmarks/outside_zoo.py --out DIR [--designs corner-window,tiny,...]
    python benchmarks/outside_zoo.py --out DIR --summary      # tabulate runs already in DIR

`benchmarks/outside_zoo/*.toml` are boxes a user may bring that
`benchmarks/design_zoo.py` never generates (each file's first line says
how it lies outside): a sensor touching the walls, the window or the wall's
top, several sensors, a strip 25 times longer than high, a tiny box, a
diffuse reflector, a diffuse or a dichroic window, a light guide, the
robust objective, a flat-backed part, a user's own grid.  Each runs
`pipeline run DESIGN --out DIR/NAME --quiet` (optimize, shape, verify,
report, every default), in turn; then one markdown row per design: the
optimised surface's efficiency and the best plane's (`versus_best_plane`,
200,000 fresh photons), the exported part's efficiency by the mesh engine
(verify's 10^6 photons), the run's exit code and verdict, and each stage's
seconds.  A run whose exit code is not 0 is a bug to fix: this is the
sweep that looks for them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = ROOT / "benchmarks" / "outside_zoo"


def run_one(design: Path, out: Path) -> int:
    """`pipeline run` of one design into out/NAME (its output in out/NAME.log); its exit code,
    also kept in out/NAME.rc."""
    folder = out / design.stem
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    with open(out / f"{design.stem}.log", "w", encoding="utf-8") as log:
        rc = subprocess.call([sys.executable, "-m", "pipeline", "run", str(design),
                              "--out", str(folder), "--quiet"], env=env, stdout=log, stderr=subprocess.STDOUT)
    (out / f"{design.stem}.rc").write_text(f"{rc}\n")
    return rc


def row(design: Path, out: Path) -> str:
    folder = out / design.stem
    rc_file = out / f"{design.stem}.rc"
    rc = rc_file.read_text().strip() if rc_file.exists() else "-"
    why = design.read_text().splitlines()[0].removeprefix("# Outside the zoo: ").rstrip(".")
    try:
        surface = json.loads((folder / "surface.json").read_text())
        run = json.loads((folder / "run.json").read_text())
    except (OSError, ValueError):
        return f"| {design.stem} | {why} | - | - | - | - | {rc} | not written | - |"
    plane = surface.get("versus_best_plane") or {}
    seconds = ", ".join(f"{run['seconds'].get(k, 0):.0f}" for k in ("optimize", "shape", "verify", "report"))
    return (f"| {design.stem} | {why} | {surface['efficiency']:.4f} | "
            f"{plane.get('efficiency', float('nan')):.4f} | {plane.get('verdict', '-')} | "
            f"{run['exported']['efficiency']:.4f} | {rc} | {run['verdict']} | {seconds} |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--designs", default="", help="comma-separated names (default: all)")
    ap.add_argument("--summary", action="store_true", help="only tabulate the runs in --out")
    args = ap.parse_args()
    designs = sorted(DESIGNS.glob("*.toml"))
    if args.designs:
        wanted = set(args.designs.split(","))
        unknown = wanted - {d.stem for d in designs}
        if unknown:
            print(f"outside_zoo: --designs: no such design {', '.join(sorted(unknown))}", file=sys.stderr)
            return 2
        designs = [d for d in designs if d.stem in wanted]
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.summary:
        for design in designs:
            run_one(design, args.out)
    print("| design | outside the zoo | surface | best plane | against the plane | part (mesh engine) "
          "| exit | verdict | s: optimize, shape, verify, report |")
    print("|---|---|---|---|---|---|---|---|---|")
    for design in designs:
        print(row(design, args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
