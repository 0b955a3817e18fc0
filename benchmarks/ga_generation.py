"""Seconds per GA generation: 200 individuals at 2,000 photons, isotropic design, local.

    python benchmarks/ga_generation.py [--generations 5] [--population 200]
        [--photons 2000] [--design designs/arapuca-isotropic.toml] [--workers 1]
        [--screen 1.0] [--finalists 0.05]

Times whole generations of the real loop (decode + clip, trace with the
sign-test batches, rank, breed, history and checkpoint writes) after one
warm-up generation (numba compilation), and splits out the tracing share.
``--screen S`` screens each generation (`[ga] screen`, pipeline/ga/screen.py):
every individual on S x photons first, the carried rows and the best
``--finalists`` share on all of them.  The benchmark's default is 1, the
paper's GA exactly; the GA's own default is ``screen = 0.1``.
Prints one line per measurement and a JSON summary.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--design", default=str(ROOT / "designs" / "arapuca-isotropic.toml"))
    ap.add_argument("--generations", type=int, default=5)
    ap.add_argument("--population", type=int, default=200)
    ap.add_argument("--photons", type=int, default=2000)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--screen", type=float, default=1.0)
    ap.add_argument("--finalists", type=float, default=0.05)
    args = ap.parse_args()

    from pipeline.design import load_design
    from pipeline.ga import evaluate
    from pipeline.ga.run import optimize

    design = load_design(args.design)
    design = design.replace(ga=dataclasses.replace(
        design.ga, optimizer="ga", population=args.population, photons=args.photons,
        generations=args.generations, retrace_photons=1000, screen=args.screen,
        finalists=args.finalists))

    traced, counted = [], []     # seconds and photons of each kernel call
    inner = evaluate.LocalEvaluator.detected

    def timed(self, zs, seed, photons, scene=None, first=0):
        # first: the finalists' photons the screening traced already (not traced again)
        t = time.perf_counter()
        out = inner(self, zs, seed, photons, scene, first)
        traced.append(time.perf_counter() - t)
        counted.append(zs.shape[0] * (photons - first))
        return out

    evaluate.LocalEvaluator.detected = timed
    stamps, trace_gen, photons_gen = [], [], []

    def on_generation(record, seconds):
        stamps.append(seconds)
        trace_gen.append(sum(traced))   # this generation's kernel calls (two when screened)
        photons_gen.append(sum(counted))
        traced.clear()
        counted.clear()

    with tempfile.TemporaryDirectory() as tmp:
        optimize(design.replace(ga=dataclasses.replace(design.ga, generations=0, population=8)),
                 Path(tmp) / "warm", workers=args.workers)  # compile
        traced.clear()
        counted.clear()
        optimize(design, Path(tmp) / "run", workers=args.workers, on_generation=on_generation)
    per_gen = [b - a for a, b in zip(stamps, stamps[1:])]
    trace_gen = trace_gen[1:len(per_gen) + 1]
    photons_gen = photons_gen[1:len(per_gen) + 1]
    s_gen = sorted(per_gen)[len(per_gen) // 2]
    s_trace = sorted(trace_gen)[len(trace_gen) // 2]
    summary = {
        "design": design.name, "population": args.population, "photons": args.photons,
        "workers": args.workers, "screen": args.screen, "finalists": args.finalists,
        "generations_timed": len(per_gen),
        "s_per_generation_median": round(s_gen, 3),
        "s_tracing_median": round(s_trace, 3),
        "s_ga_overhead_median": round(s_gen - s_trace, 3),
        "photons_traced_per_generation": int(sorted(photons_gen)[len(photons_gen) // 2]),
        "photons_per_s": round(sum(photons_gen) / sum(trace_gen)),
        "projected_1000_generations_min": round(1000 * s_gen / 60, 1),
        "cpus": os.cpu_count(),
    }
    for g, (a, b) in enumerate(zip(per_gen, trace_gen), start=1):
        print(f"generation {g}: {a:.3f} s (tracing {b:.3f} s)")
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
