"""Convergence plots and before/after surfaces for docs/results.md, from run folders.

    python docs/figures/make_figures.py FIGURE TITLE LABEL=RUN_DIR [LABEL=RUN_DIR ...]

Writes ``docs/figures/FIGURE-convergence.png`` (the selection best and the
population mean per generation against evaluations, from each run's
history.csv) and ``docs/figures/FIGURE-surfaces.png`` (the best initial
individual and the final surface.npz of the first run, as height maps).
The best initial individual is rebuilt from the design in the run's
surface.json (its [surface]/[ga] settings) and traced on 20,000 photons.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def _initial_best(run: Path):
    import dataclasses

    from pipeline.design import load_design
    from pipeline.ga.run import Problem
    from pipeline.ga.settings import GASettings, SurfaceSettings
    from pipeline.trace.kernel import trace_population
    from pipeline.trace.scene import Scene

    meta = json.loads((run / "surface.json").read_text())
    design = load_design(ROOT / "designs" / f"{meta['design']}.toml")
    made = meta["made_by"]
    design = design.replace(surface=SurfaceSettings(**made["surface"]),
                            ga=dataclasses.replace(GASettings(**made["ga"])))
    problem = Problem.from_design(design)
    zs = problem.heights(problem.initial_genes(design.ga.population))
    res = trace_population(Scene.from_design(design), problem.x, problem.y, zs, 20000, 12345)
    i = int(np.argmax(res.efficiency))
    return problem.x, problem.y, zs[i], float(res.efficiency[i]), design.box.height


def main(argv: list[str]) -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipeline.ga import history
    from pipeline.surface_io import load_surface

    figure, title, runs = argv[0], argv[1], [a.rsplit("=", 1) for a in argv[2:]]
    out = ROOT / "docs" / "figures"
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=90)
    for label, run in runs:
        rows = history.read(Path(run) / "history.csv")
        ev = [r["evaluations"] for r in rows]
        line, = ax.plot(ev, [r["best"] for r in rows], label=f"{label}: best")
        ax.plot(ev, [r["mean"] for r in rows], color=line.get_color(), alpha=0.4, lw=0.8)
    ax.set_xlabel("evaluations")
    ax.set_ylabel("efficiency (selection photons)")
    ax.set_title(f"{title}: best (solid) and population mean (faint)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / f"{figure}-convergence.png")
    plt.close(fig)

    run = Path(runs[0][1])
    x, y, z0, e0, height = _initial_best(run)
    meta = json.loads((run / "surface.json").read_text())
    hf = load_surface(run / "surface.npz", x[-1], y[-1], height)
    fig, axes = plt.subplots(1, 2, figsize=(7.2, 3.0), dpi=90)
    for a, z, name in ((axes[0], z0, f"best initial: {e0:.3f}"),
                       (axes[1], hf.z, f"final: {meta['efficiency']:.3f} +- {meta['stderr']:.3f}")):
        im = a.imshow(z, origin="lower", extent=(x[0], x[-1], y[0], y[-1]), vmin=0, vmax=height,
                      cmap="viridis")
        a.set_title(name, fontsize=9)
        a.set_xlabel("x, mm")
    axes[0].set_ylabel("y, mm")
    fig.colorbar(im, ax=axes, label="z, mm", shrink=0.9)
    fig.suptitle(f"{title} ({runs[0][0]})", fontsize=9)
    fig.savefig(out / f"{figure}-surfaces.png")
    plt.close(fig)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
