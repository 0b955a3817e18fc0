"""How good a plane the default's plane scan chooses on the zoo's diffuse designs.

For every diffuse design of a zoo (`benchmarks/design_zoo.py`'s generator),
the real portfolio (`pipeline.ga.portfolio.Portfolio`) runs its screen and its
two-pass plane scan, at several values of `PLANE_MAX_PHOTONS` (8: the scan's
photons before they followed the light; 64: the default) and several run seeds.
The height it chose is then traced, with 48 heights from the floor to the top,
on `TRUTH_PHOTONS` common photons, and reported as the ratio of its efficiency
to the best of those heights (itself the top of 48 noisy estimates, biased up
by 1-2 % on the faintest designs, so no setting reaches 1.000).

    python benchmarks/plane_scan.py --zoo 5 [--designs 8,12] [--seeds 4] [--max-photons 8,64]

One line per design, then the mean and worst ratio per setting (docs/optimizer.md,
"Faint cells").
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from design_zoo import generate_zoo  # noqa: E402

import pipeline.ga.portfolio as portfolio  # noqa: E402
from pipeline.design import design_from_dict  # noqa: E402
from pipeline.ga.evaluate import LocalEvaluator  # noqa: E402
from pipeline.ga.fabrication import FabricationLimits  # noqa: E402
from pipeline.ga.settings import grid_axes  # noqa: E402
from pipeline.trace.kernel import trace_population  # noqa: E402
from pipeline.trace.scene import Scene  # noqa: E402

TRUTH_PHOTONS = 400_000
TRUTH_SEED = 4242
TRUTH_LEVELS = 48


def chosen_height(design, x, y, seed: int, max_photons: int) -> float:
    """The plane height the portfolio's scan ends on, run seed `seed`, with this cap."""
    design = design.replace(ga=dataclasses.replace(design.ga, seed=seed))
    saved, portfolio.PLANE_MAX_PHOTONS = portfolio.PLANE_MAX_PHOTONS, max_photons
    try:
        opt = portfolio.Portfolio(design, x, y, np.random.default_rng(seed))
        evaluator = LocalEvaluator(Scene.from_design(design), x, y, design.ga.photons, design.ga.batches)
        while opt.phase in ("screen", "planes"):
            req = opt.ask()
            opt.tell(evaluator.samples(req.heights, req.seed, req.photons, req.guides))
        return float(opt.plane_genes[0])
    finally:
        portfolio.PLANE_MAX_PHOTONS = saved


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--zoo", type=int, default=5, help="the zoo's seed")
    ap.add_argument("--designs", default="", help="comma-separated zoo indices (default: every diffuse one)")
    ap.add_argument("--seeds", type=int, default=4, help="run seeds 1..N per design and setting")
    ap.add_argument("--max-photons", default="8,64", help="PLANE_MAX_PHOTONS values to compare")
    args = ap.parse_args(argv)
    caps = [int(c) for c in args.max_photons.split(",")]
    zoo = generate_zoo(args.zoo)
    picks = [int(i) for i in args.designs.split(",")] if args.designs else \
        [i for i, (fam, _) in enumerate(zoo) if not fam.startswith("parallel")]
    ratios = {c: [] for c in caps}
    print(f"zoo {args.zoo}: ratio of the chosen plane to the best of {TRUTH_LEVELS} heights "
          f"({TRUTH_PHOTONS:,} photons), min / mean over {args.seeds} run seeds")
    for i in picks:
        fam, table = zoo[i]
        design = design_from_dict(table)
        x, y = grid_axes(design)
        chosen = {c: [chosen_height(design, x, y, s, c) for s in range(1, args.seeds + 1)] for c in caps}
        limits = FabricationLimits.from_design(design, x, y)
        heights = np.concatenate([np.linspace(float(limits.floor), design.box.height, TRUTH_LEVELS)]
                                 + [np.asarray(v) for v in chosen.values()])
        planes = limits.project(np.broadcast_to(heights[:, None, None], (heights.size, y.size, x.size)).copy())
        eff = trace_population(Scene.from_design(design), x, y, planes, TRUTH_PHOTONS, TRUTH_SEED).efficiency
        best = float(eff[:TRUTH_LEVELS].max())
        cells, k = [], TRUTH_LEVELS
        for c in caps:
            r = eff[k:k + args.seeds] / best
            k += args.seeds
            ratios[c].append(r)
            cells.append(f"{c} x: {r.min():.3f} / {r.mean():.3f}")
        print(f"{table['name']:28s} best plane {best:.4f}  " + "  ".join(cells), flush=True)
    for c in caps:
        r = np.concatenate(ratios[c])
        print(f"PLANE_MAX_PHOTONS = {c}: mean {r.mean():.4f}, worst {r.min():.3f} over {r.size} scans")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
