"""Surfaces a user might bring, through the geometry stage on every design of a zoo seed.

    python benchmarks/user_surfaces_shape.py --seed 30 [--grid 64]

The optimiser's surfaces are within the fabrication limits by construction;
a user's are not.  On each of the zoo's 24 designs (`design_zoo.generate_zoo`)
this shapes (STEP included, no efficiency traces) five surfaces on an
n x n grid: a flat plane at the first wall sensor's top edge (where there
is one), a flat plane at 0.6 of the box height, a plane tilted along x from
0.3 to 0.7 of it, a dome clipped at 0.2 of it and a V valley from 0.2 of it
to the top.  It prints one line per refusal (the check and its message) and
a count; a traceback is a crash, counted apart.  A part outside the limits
is shaped with a warning, as `pipeline shape` does, and counts as shaped.
docs/geometry.md, "One flat plane", has what it measured.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from design_zoo import generate_zoo  # noqa: E402
from flat_plane_parts import sensor_top  # noqa: E402

from pipeline.design import design_from_dict  # noqa: E402
from pipeline.errors import CheckFailed, InputError  # noqa: E402
from pipeline.geometry.stage import shape  # noqa: E402
from pipeline.surface_io import Heightfield  # noqa: E402


def user_surfaces(design, n: int) -> dict[str, Heightfield]:
    """The five surfaces on an n x n grid over the design's window, by name."""
    W, D, H = design.box.width, design.box.depth, design.box.height
    x, y = np.linspace(0.0, W, n), np.linspace(0.0, D, n)
    X, Y = np.meshgrid(x, y)
    u, v = (X - W / 2) / (W / 2), (Y - D / 2) / (D / 2)
    heights = {}
    top = sensor_top(design)
    if top is not None:
        heights["flat at the sensor's top edge"] = np.full_like(X, top)
    heights["flat at 0.6 H"] = np.full_like(X, 0.6 * H)
    heights["tilted 0.3-0.7 H"] = 0.3 * H + 0.4 * H * X / W
    heights["dome"] = np.clip(H - 0.3 * H * (u**2 + v**2), 0.2 * H, H)
    heights["valley"] = np.clip(0.2 * H + 0.8 * H * np.abs(u), 0.0, H)
    return {name: Heightfield(x, y, z) for name, z in heights.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, required=True, help="the zoo's seed")
    ap.add_argument("--grid", type=int, default=64, help="nodes per side")
    args = ap.parse_args(argv)
    shaped = refused = crashed = 0
    for _family, table in generate_zoo(args.seed):
        design = design_from_dict(table)
        name = design.name
        design = design.replace(geometry=dataclasses.replace(design.geometry, efficiency_photons=0))
        for surface, hf in user_surfaces(design, args.grid).items():
            with tempfile.TemporaryDirectory() as out:
                try:
                    shape(design, hf, out, source=surface)
                    shaped += 1
                except (CheckFailed, InputError) as e:
                    refused += 1
                    print(f"{name}, {surface}: refused: {e}", flush=True)
                except Exception as e:   # noqa: BLE001  (a crash is what this looks for)
                    crashed += 1
                    print(f"{name}, {surface}: crashed: {type(e).__name__}: {e}", flush=True)
    print(f"zoo seed {args.seed}, {args.grid} x {args.grid}: {shaped} shaped, {refused} refused, "
          f"{crashed} crashed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
