"""What BLAS's spinning threads cost the tracer: a population's kernel call after a BLAS call.

    python benchmarks/blas_spin.py [--rounds 20] [--photons 2000]

The optimiser's step alternates small BLAS calls (its genes decoded to
heights, a (P, genes) x (genes, nodes) product; CMA-ES's eigendecomposition)
with numba's parallel tracing.  This does the same, 14 random smooth
surfaces of 64 x 64 nodes in the isotropic ARAPUCA cell, `--photons` each:
each round a decode-sized product and a 36 x 36 `eigh`, then the population's
kernel call (`trace_population`), timed, then the same call again at once.
Run twice in fresh interpreters: as `pipeline` sets it (one BLAS thread,
pipeline/blas_threads.py), and with `OPENBLAS_NUM_THREADS` set to the CPU
count (what numpy does by itself).  Prints the median seconds of each
and a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def measure(rounds: int, photons: int) -> dict:
    """In this process: median seconds of a kernel call after a BLAS call, and repeated at once."""
    sys.path.insert(0, str(ROOT / "tests"))
    import numpy as np
    from threadpoolctl import threadpool_info

    from helpers import arapuca_scene, random_smooth
    from pipeline.trace.kernel import trace_population

    scene = arapuca_scene("isotropic")
    surfaces = [random_smooth(k) for k in range(14)]
    x, y = surfaces[0].x, surfaces[0].y
    zs = np.stack([hf.z for hf in surfaces])
    rng = np.random.default_rng(0)
    genes, basis = rng.normal(size=(14, 36)), rng.normal(size=(36, x.size * y.size))
    cov = np.cov(rng.normal(size=(36, 100)))
    trace_population(scene, x, y, zs, photons, 0, 10)  # compile / load the cache
    after, again = [], []
    for r in range(rounds):
        (genes @ basis).sum()
        np.linalg.eigh(cov)
        t = time.perf_counter()
        trace_population(scene, x, y, zs, photons, r, 10)
        after.append(time.perf_counter() - t)
        t = time.perf_counter()
        trace_population(scene, x, y, zs, photons, r, 10)
        again.append(time.perf_counter() - t)
    threads = [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]
    return {"blas_threads": threads, "after_blas_s": statistics.median(after),
            "repeated_s": statistics.median(again)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--photons", type=int, default=2000)
    ap.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.inner:
        print(json.dumps(measure(args.rounds, args.photons)))
        return 0
    sys.path.insert(0, str(ROOT))
    from pipeline.blas_threads import BLAS_THREAD_VARIABLES

    base = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    settings = {"pipeline (one BLAS thread)": {},
                f"OPENBLAS_NUM_THREADS={os.cpu_count()}": {"OPENBLAS_NUM_THREADS": str(os.cpu_count())}}
    summary = {}
    print(f"{'setting':32s} {'BLAS threads':>12s} {'after BLAS (s)':>14s} {'repeated (s)':>12s}")
    for label, extra in settings.items():
        out = subprocess.run([sys.executable, __file__, "--inner", "--rounds", str(args.rounds),
                              "--photons", str(args.photons)], capture_output=True, text=True,
                             check=True, env={**base, **extra})
        row = json.loads(out.stdout.strip().splitlines()[-1])
        summary[label] = row
        print(f"{label:32s} {str(row['blas_threads']):>12s} {row['after_blas_s']:14.3f} {row['repeated_s']:12.3f}")
    print(json.dumps({"cpus": os.cpu_count(), "rounds": args.rounds, "photons": args.photons,
                      "settings": summary}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
