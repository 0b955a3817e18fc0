"""The exact fit's sparse solves on a face with plateaus: SuperLU's symmetric mode against partial pivoting.

    python benchmarks/censored_fit_solve.py [--design benchmarks/outside_zoo/wall-top.toml]
        [--surface S] [--repeats 3]

The censored fit (`pipeline.geometry.smoothing._censored_fit`) factors one
sparse symmetric positive definite system per try.  This runs the stage's
smoothing (`smooth_for_part`) on the surface once, keeps the first system
it solves, and times on it, best of `--repeats`: what the stage does
(`smoothing.solve_spd`: SuperLU's symmetric mode, diagonal pivots, a
minimum-degree ordering of A + A^T) against `spsolve` with the same ordering and partial
pivoting (what it did before), with both residuals and how far apart the
two solutions are (spline coefficients, mm).  Then the whole smoothing's seconds and factorisations.
Without `--surface` the design is optimised first (`pipeline optimize`
with every default, into a temporary folder): the default design,
wall-top, is the costliest exact fit measured (a plateau along the top,
255 x 255 nodes, 66,049 unknowns).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def best_of(repeats: int, fn):
    best, out = np.inf, None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--design", default=str(ROOT / "benchmarks" / "outside_zoo" / "wall-top.toml"))
    ap.add_argument("--surface")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    import scipy.sparse.linalg as sla

    import pipeline.geometry.smoothing as smoothing
    from pipeline.design import load_design
    from pipeline.geometry.stage import smooth_for_part
    from pipeline.surface_io import load_surface

    design = load_design(args.design)
    with tempfile.TemporaryDirectory() as tmp:
        surface = args.surface
        if surface is None:
            subprocess.run([sys.executable, "-m", "pipeline", "optimize", args.design, "--out", tmp,
                            "--quiet"], check=True)
            surface = str(Path(tmp) / "surface.npz")
        box = design.box
        hf = load_surface(surface, box.width, box.depth, box.height)

        first, solves = [], [0]
        stage_solve = smoothing.solve_spd

        def recording_solve(A, b):
            if not first:
                first.append((A.copy(), b.copy()))
            solves[0] += 1
            return stage_solve(A, b)

        # the censored fit looks solve_spd up in its module at each call
        smoothing.solve_spd = recording_solve
        try:
            t = time.perf_counter()
            smooth_for_part(design, hf)
            seconds = time.perf_counter() - t
        finally:
            smoothing.solve_spd = stage_solve
    if not first:
        print(f"{design.name}: its face has no plateau, so no censored fit ran ({seconds:.1f} s)")
        return 0
    A, b = first[0]
    t_sym, x_sym = best_of(args.repeats, lambda: stage_solve(A, b))
    t_piv, x_piv = best_of(args.repeats, lambda: sla.spsolve(A, b, permc_spec="MMD_AT_PLUS_A"))
    print(f"{design.name}: {A.shape[0]} unknowns, {A.nnz} non-zeros")
    print(f"symmetric mode (the stage's)  {t_sym:6.2f} s  residual {np.abs(A @ x_sym - b).max():.1e}")
    print(f"partial pivoting (before)     {t_piv:6.2f} s  residual {np.abs(A @ x_piv - b).max():.1e}")
    print(f"ratio {t_piv / t_sym:.1f}x; the two solutions within {np.abs(x_sym - x_piv).max():.1e} mm")
    print(f"the stage's whole smoothing: {seconds:.1f} s, {solves[0]} factorisations")
    return 0


if __name__ == "__main__":
    sys.exit(main())
