"""What a paper-GA population costs the kernel, against planes at the same heights.

    python benchmarks/ga_surface_cost.py [--generations 30] [--design designs/arapuca-isotropic.toml]
        [--threads 2] [--rounds 3]

Runs the paper's GA (`optimizer = "ga"`: FFT chromosome, every mode of the
64 x 64 grid, 200 individuals, 2,000 photons) for `--generations`
generations, then traces its last population on 2,000 photons each, and
the same number of flat planes at each individual's mean height, on the
same photons: best of `--rounds`, after a warm-up.  Prints photons/s,
segments per photon and ns per segment per core for both, and what 1,000
generations would take at each rate (tracing only).  The difference is the
heightfield walk: a plane's cells are skipped block by block, a GA
surface's are walked one by one.

Then whether racing could save photons: the population is traced on 8,000
common photons in 40 batches of 200, and after each of 200, 400, 600 and
1,000 photons every individual is tested against the one at the survival
cut (the 60th of 200) on the same photons, paired batch by batch (the
spread of the batch differences over the first 10 batches, as a
sequential test would estimate it): `decided_out` counts those more than 3
paired standard errors below it, whose remaining photons a race would save.

And where the walk's time goes: per segment, the blocks and cells the
search steps through and the cells whose heights the ray's z-range overlaps
(each then tested against both its triangles), counted by the kernel's
counting copy (`benchmarks/kernel_floor.py`) on the first 40 individuals
and 40 planes, one core.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))       # kernel_floor's counting copy of the kernel


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--design", default=str(ROOT / "designs" / "arapuca-isotropic.toml"))
    ap.add_argument("--generations", type=int, default=30)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()

    import numba

    from pipeline.design import load_design
    from pipeline.ga.run import Problem, optimize
    from pipeline.trace.kernel import trace_population
    from pipeline.trace.scene import Scene

    design = load_design(args.design)
    design = design.replace(ga=dataclasses.replace(
        design.ga, optimizer="ga", population=200, photons=2000, generations=args.generations,
        retrace_photons=1000, screen=1.0))        # the paper's GA exactly
    with tempfile.TemporaryDirectory() as tmp:
        optimize(design, Path(tmp) / "run")
        genes = np.load(Path(tmp) / "run" / "checkpoint.npz")["genes"]
    problem = Problem.from_design(design)
    zs = problem.heights(genes)
    planes = np.broadcast_to(zs.mean(axis=(1, 2))[:, None, None], zs.shape).copy()
    scene = Scene.from_design(design)
    numba.set_num_threads(args.threads)
    summary = {"design": design.name, "generations_run": args.generations, "threads": args.threads,
               "relief_mm_median": float(np.median(zs.max(axis=(1, 2)) - zs.min(axis=(1, 2))))}
    photons = 2000
    for name, z in (("ga_population", zs), ("planes", planes)):
        trace_population(scene, problem.x, problem.y, z[:4], photons, 1, 10)      # compile, warm
        best = np.inf
        for _ in range(args.rounds):
            t = time.perf_counter()
            res = trace_population(scene, problem.x, problem.y, z, photons, 5, 10)
            best = min(best, time.perf_counter() - t)
        n = z.shape[0] * photons
        row = {"seconds": round(best, 3), "photons_per_s": round(n / best),
               "segments_per_photon": round(res.segments / n, 1),
               "ns_per_segment_per_core": round(best / res.segments * 1e9 * args.threads, 1),
               "projected_1000_generations_min": round(1000 * best / 60, 1)}
        row.update(visits(scene, problem, z[:40], photons))
        summary[name] = row
        print(f"{name}: " + ", ".join(f"{k} {v}" for k, v in row.items()))
    summary["race"] = race(scene, problem, zs)
    print(json.dumps(summary, indent=2))
    return 0


def _counting_tests(src: str) -> str:
    """kernel_floor's counting copy, with a third counter: cells tested against their triangles."""
    import kernel_floor

    return kernel_floor.counting(src).replace(
        "                                base = 2 * (j * nx1 + i)\n",
        "                                base = 2 * (j * nx1 + i)\n"
        "                                cnt[2] += 1\n")


def visits(scene, problem, zs: np.ndarray, photons: int) -> dict:
    """Blocks, cells and cells tested per segment, summed over the surfaces `zs`."""
    import kernel_floor
    import pipeline.trace.kernel as K
    from pipeline.surface_io import Heightfield

    counting = kernel_floor.variant(_counting_tests)
    key = np.uint64(K.stream_key(5))
    counts, segments = np.zeros(3, np.int64), 0
    for z in zs:
        outcome, reflections, seg = kernel_floor._arrays(photons)
        cnt = np.zeros(3, np.int64)
        counting(scene.params, *K.prepare(Heightfield(problem.x, problem.y, z)), key, 0, photons,
                 outcome, reflections, seg, np.empty((0, 3)), cnt)
        counts += cnt
        segments += int(seg.sum())
    blocks, cells, tested = counts / segments
    return {"blocks_per_segment": round(blocks, 2), "cells_per_segment": round(cells, 2),
            "cells_tested_per_segment": round(tested, 2)}


def race(scene, problem, zs: np.ndarray, survival: float = 0.3) -> list[dict]:
    """How many individuals a paired sequential test would drop early, and the photons it saves."""
    from pipeline.trace.kernel import trace_population

    batches, per_batch, full = 40, 200, 10                  # 10 batches: one 2,000-photon evaluation
    d = trace_population(scene, problem.x, problem.y, zs, batches * per_batch, 9, batches).detected_by_batch
    d = np.asarray(d, dtype=np.float64)
    P = d.shape[0]
    keep = int(survival * P)
    survivors = set(np.argsort(-d[:, :full].mean(axis=1))[:keep].tolist())
    rows = []
    for k in (1, 2, 3, 5):
        cut = int(np.argsort(-d[:, :k].mean(axis=1))[keep - 1])
        spread = (d[:, :full] - d[cut, :full]).std(axis=1, ddof=1)
        z = (d[:, :k] - d[cut, :k]).mean(axis=1) / np.maximum(spread / np.sqrt(k), 1e-12)
        out = np.nonzero(z < -3.0)[0]
        rows.append({"photons": k * per_batch, "decided_out": int(out.size),
                     "of_them_survivors": sum(int(i) in survivors for i in out),
                     "photons_saved": round(out.size * (full - k) / (full * P), 4)})
        print(f"race after {k * per_batch} photons: {out.size} of {P} decided out "
              f"({rows[-1]['of_them_survivors']} of them survivors at 2,000), "
              f"{100 * rows[-1]['photons_saved']:.1f} % of the photons saved")
    return rows


if __name__ == "__main__":
    sys.exit(main())
