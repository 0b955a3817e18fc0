"""One markdown row per run folder for docs/results.md.

    python docs/figures/summarize.py RUN_DIR [RUN_DIR ...]

Columns: run, the best initial individual (every generation-0 individual
re-traced on 20,000 photons of seed 12345, the max), the final efficiency +-
stderr (surface.json: the best re-traced on fresh photons), generations,
evaluations, wall seconds (history.csv).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def main(argv: list[str]) -> int:
    import json


    from make_figures import _initial_best
    from pipeline.ga import history

    for run in map(Path, argv):
        meta = json.loads((run / "surface.json").read_text())
        rows = history.read(run / "history.csv")
        _, _, _, e0, _ = _initial_best(run)
        print(f"| {run.name} | {e0:.3f} | {meta['efficiency']:.4f} +- {meta['stderr']:.4f} "
              f"| {meta['generation']} | {meta['evaluations']} | {rows[-1]['seconds']:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
