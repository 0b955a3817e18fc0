"""Planes with a ramp up to each wall sensor, at gentler slopes than the skirt: what the family catches.

    python benchmarks/wall_ramps.py DESIGN.toml [DESIGN.toml ...] [--choose 20000] [--photons 100000]

In front of a wall sensor the fabrication limits hold the surface above a
skirt that falls away from the sensor's clearance zone at the steepest
slope (`pipeline.ga.fabrication.sensor_skirts`): every plane the optimiser
screens wears it.  This scans the same planes wearing a skirt at a
fraction of that slope instead, a ramp rising to the zone (every one of
them within the limits: gentler than the steepest, and rounded as the
skirt is).  For each fraction, 25 plane heights from the floor to the box
top are traced on `--choose` common photons; the best is traced again on
`--photons` photons of seed 90210 (`design_zoo.py`'s final photons, so a
zoo design's row compares with its zoo table).  docs/optimizer.md, "A ramp
up to a wall sensor", has what it measured and why the optimiser does not
search this family.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from design_zoo import FINAL_SEED  # noqa: E402  (the zoo's final photons)

from pipeline.design import load_design  # noqa: E402
from pipeline.ga.fabrication import FabricationLimits, sensor_skirts  # noqa: E402
from pipeline.ga.settings import grid_axes  # noqa: E402
from pipeline.trace.kernel import trace_population  # noqa: E402
from pipeline.trace.scene import Scene  # noqa: E402

#: Skirt slopes as fractions of tan(geometry.max_slope); 1 is the optimiser's own skirt.
FRACTIONS = (1.0, 0.75, 0.5, 0.3, 0.15)
HEIGHTS = 25
#: The common photons that choose each fraction's best plane (not the final ones).
CHOOSE_SEED = 77


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("designs", nargs="+")
    ap.add_argument("--choose", type=int, default=20_000, help="photons choosing each fraction's best plane")
    ap.add_argument("--photons", type=int, default=100_000, help="photons tracing each best (the zoo's final seed)")
    args = ap.parse_args(argv)
    print("| design | skirt slope deg | best plane mm | efficiency | within the limits |")
    print("|---|---|---|---|---|")
    for path in args.designs:
        design = load_design(Path(path))
        x, y = grid_axes(design)
        limits = FabricationLimits.from_design(design, x, y)
        scene = Scene.from_design(design)
        heights = np.linspace(limits.floor, design.box.height, HEIGHTS)
        planes = np.broadcast_to(heights[:, None, None], (HEIGHTS, y.size, x.size)).copy()
        for fraction in FRACTIONS:
            slope = fraction * limits.max_slope
            skirts = sensor_skirts(design, x, y, design.geometry.sensor_clearance, slope)
            ramps = FabricationLimits(limits.x, limits.y, limits.floor, skirts, limits.height,
                                      limits.max_slope, limits.min_radius)
            z = ramps.project(planes)
            best = int(np.argmax(trace_population(scene, x, y, z, args.choose, CHOOSE_SEED).efficiency))
            final = trace_population(scene, x, y, z[best:best + 1], args.photons, FINAL_SEED)
            ok = limits.violation(z[best:best + 1])[0] == 0
            print(f"| {design.name} | {math.degrees(math.atan(slope)):.1f} | {heights[best]:.2f} | "
                  f"{final.efficiency[0]:.5f} | {'yes' if ok else 'no'} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
