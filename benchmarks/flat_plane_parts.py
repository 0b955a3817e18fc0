"""One flat plane through `pipeline shape`: does its STEP keep the STL's volume?

    python benchmarks/flat_plane_parts.py DESIGN.toml:HEIGHT [DESIGN.toml:HEIGHT ...] [--grids 16,48,64]

A flat reflector (not the optimiser's planes, which wear a skirt at a wall
sensor) has every node inside the floor plateau of the exact fit.  For each
design, height (mm; `top` is the first wall sensor's top edge) and grid, the
part is shaped (STEP included, no efficiency traces) and one line printed:
the STEP's volume against the STL's, or the check that refused the part.
docs/geometry.md, "One flat plane", has what it measured.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.design import load_design  # noqa: E402
from pipeline.errors import CheckFailed  # noqa: E402
from pipeline.geometry.stage import shape  # noqa: E402
from pipeline.surface_io import Heightfield  # noqa: E402


def sensor_top(design) -> float | None:
    """The top edge (z, mm) of the first sensor on a wall; None without one."""
    for s in design.sensors:
        if s.face != "window":
            return float(s.center[1] + s.size[1] / 2)
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="+", help="DESIGN.toml:HEIGHT (HEIGHT in mm, or 'top')")
    ap.add_argument("--grids", default="16,48,64", help="nodes per side, comma-separated")
    args = ap.parse_args(argv)
    grids = [int(n) for n in args.grids.split(",")]
    for case in args.cases:
        path, _, height = case.rpartition(":")
        design = load_design(path)
        design = design.replace(geometry=dataclasses.replace(design.geometry, efficiency_photons=0))
        z = sensor_top(design) if height == "top" else float(height)
        if z is None:
            raise SystemExit(f"{path}: no wall sensor, give a height instead of 'top'")
        for n in grids:
            hf = Heightfield.flat(design.box.width, design.box.depth, z, n, n)
            t0 = time.perf_counter()
            with tempfile.TemporaryDirectory() as out:
                try:
                    info = shape(design, hf, out, source=f"flat {z:g} mm")
                    verdict = f"STEP / STL - 1 = {info['step']['volume_vs_stl_rel']:+.2e}"
                except CheckFailed as e:
                    verdict = f"refused: {e}"
            print(f"{design.name}  z {z:.4f} mm  {n} x {n}  {verdict}  ({time.perf_counter() - t0:.1f} s)",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
