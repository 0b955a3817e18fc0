"""The realistic cells of docs/results.md: the standard design, the best flat plane, fates.

    python docs/figures/real_cells.py designs/arapuca-cell.toml [--surface S.npz ...]

For a design: traces flat planes from the lowest height the optimiser
allows (`pipeline.ga.bounds.height_floor`: above the guide, every wall
sensor uncovered) to the top of the box, all on the same photons (scan
seed), picks the best, then re-traces the standard design (flat, at the top)
and the best plane -- and each `--surface` given -- on fresh photons (the
report seed), paired: the same photons, so the difference is a paired mean
with its own standard error.  Prints markdown rows: efficiency, the fates,
the paired difference.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

SCAN_PHOTONS = 100_000
SCAN_SEED = 11
REPORT_PHOTONS = 1_000_000
REPORT_SEED = 12


def fates_row(name: str, r) -> str:
    f = r.fates
    n = r.photons
    pct = lambda v: f"{100.0 * v / n:.2f}"
    return (f"| {name} | {r.efficiency:.4f} +- {r.stderr:.4f} | {pct(f.escaped_window)} | {pct(f.absorbed_reflector)} "
            f"| {pct(f.absorbed_walls)} | {pct(f.absorbed_window)} | {pct(f.absorbed_sensors)} "
            f"| {pct(f.absorbed_guide)} | {pct(f.lost_at_cap)} |")


def main(argv=None) -> int:
    from pipeline.design import load_design
    from pipeline.ga.bounds import height_floor
    from pipeline.surface_io import Heightfield, load_surface
    from pipeline.trace.interaction import DETECTED
    from pipeline.trace.kernel import photon_fates, trace_heightfield
    from pipeline.trace.scene import Scene

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("design")
    ap.add_argument("--surface", action="append", default=[], help="an optimised surface.npz to add")
    ap.add_argument("--step", type=float, default=None, help="plane spacing, mm (default: 20 planes)")
    args = ap.parse_args(argv)

    design = load_design(args.design)
    box = design.box
    scene = Scene.from_design(design)
    lowest = float(height_floor(design, np.linspace(0, box.width, 65), np.linspace(0, box.depth, 65)).max())
    step = args.step or (box.height - lowest) / 19
    heights = np.append(np.arange(lowest, box.height, step), box.height)
    print(f"{design.name}: planes {lowest:.3f} .. {box.height:g} mm, {SCAN_PHOTONS} photons each "
          f"(seed {SCAN_SEED})")
    scan = []
    for z in heights:
        r = trace_heightfield(scene, Heightfield.flat(box.width, box.depth, float(z)), SCAN_PHOTONS, SCAN_SEED)
        scan.append(r.efficiency)
        print(f"  z = {z:7.3f} mm: {r.efficiency:.4f} +- {r.stderr:.4f}")
    best = float(heights[int(np.argmax(scan))])

    surfaces = {f"standard: flat at the top, z = {box.height:g} mm": Heightfield.flat(box.width, box.depth, box.height),
                f"best flat plane, z = {best:.3f} mm": Heightfield.flat(box.width, box.depth, best)}
    for path in args.surface:
        surfaces[f"`{path}`"] = load_surface(path, box.width, box.depth, box.height)
    print(f"\nfresh photons: {REPORT_PHOTONS} (seed {REPORT_SEED}), kernel")
    print("| reflector | efficiency | escaped window % | absorbed reflector % | walls % | window % | sensors % "
          "| guide % | lost at cap % |")
    print("|---|---|---|---|---|---|---|---|---|")
    detected = {}
    for name, hf in surfaces.items():
        r = trace_heightfield(scene, hf, REPORT_PHOTONS, REPORT_SEED)
        print(fates_row(name, r))
        detected[name] = photon_fates(scene, hf, REPORT_PHOTONS, REPORT_SEED)[0] >= DETECTED
    names = list(surfaces)
    base = detected[names[0]].astype(np.int8)
    print("\npaired differences against the standard design (same photons):")
    for name in names[1:]:
        d = detected[name].astype(np.int8) - base
        print(f"  {name}: {d.mean():+.5f} +- {d.std(ddof=1) / np.sqrt(d.size):.5f} "
              f"({d.mean() / base.mean() * 100:+.1f} %)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
