"""The final race's regret: every candidate of a finished run's final race, traced on many photons.

    python benchmarks/final_race_regret.py RUN [RUN ...] [--photons 400000] [--design FILE]

RUN is a `pipeline optimize --out` folder of the default optimiser (the
portfolio), finished; its design is RUN.toml beside it (how
`benchmarks/zoo_runs.py` lays its runs out) unless `--design` names it.
Each candidate the final race held (its checkpoint's `cand_genes`, decoded
on the optimiser's grid) is traced on the same `--photons` fresh photons
(seed 4242, no photon the race saw).  A line per run: the race's pick, the
best candidate on these photons, the regret (how far the pick is below
that best) and the pick's rank.  The best of n on common photons is itself
a little lucky, so the regret measured is an upper bound.
docs/optimizer.md, "A ramp up to a wall sensor", has what it measured.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from pipeline.design import load_design  # noqa: E402
from pipeline.ga.portfolio import Portfolio  # noqa: E402
from pipeline.ga.settings import grid_axes  # noqa: E402
from pipeline.trace.kernel import trace_population  # noqa: E402
from pipeline.trace.scene import Scene  # noqa: E402

SEED = 4242


def regret(run: Path, design_file: Path, photons: int) -> dict:
    design = load_design(design_file)
    saved = np.load(run / "checkpoint.npz", allow_pickle=False)
    state = json.loads(str(saved["meta"]))["state"]
    labels = state["cand_labels"]
    final = [e for e in state["log"] if e.get("phase") == "final"][-1]
    x, y = grid_axes(design)
    z = Portfolio(design, x, y, np.random.default_rng(0)).heights(saved["cand_genes"])
    e = trace_population(Scene.from_design(design), x, y, z, photons, SEED).efficiency
    pick = labels.index(final["winner"])
    order = np.argsort(-e, kind="stable")
    return {"run": run.name, "candidates": int(e.size), "pick": float(e[pick]), "best": float(e.max()),
            "regret": float(1.0 - e[pick] / e.max()) if e.max() > 0 else 0.0,
            "rank": int(np.flatnonzero(order == pick)[0]) + 1, "best_label": labels[int(order[0])]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--photons", type=int, default=400_000)
    ap.add_argument("--design", type=Path, default=None, help="the design file (default RUN.toml)")
    args = ap.parse_args(argv)
    rows = []
    for run in args.runs:
        r = regret(run, args.design or run.with_name(run.name + ".toml"), args.photons)
        rows.append(r)
        print(f"{r['run']:28s} {r['candidates']:2d} candidates: pick {r['pick']:.5f}, best {r['best']:.5f} "
              f"({r['best_label']}), regret {100 * r['regret']:.2f} %, rank {r['rank']}", flush=True)
    if len(rows) > 1:
        g = np.array([r["regret"] for r in rows])
        print(f"{len(rows)} runs: regret mean {100 * g.mean():.2f} %, median {100 * np.median(g):.2f} %, "
              f"max {100 * g.max():.2f} %; the pick the best on {int((g == 0).sum())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
