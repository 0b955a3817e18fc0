"""Throughput of the two tracers on the same scenes, in one process.

Scenes (the foundation issue's):
- "isotropic": 64 x 64 random smooth surface (a GA-like individual), isotropic
  source, 6 x 6 mm SiPM on the wall x = 0 of a 100 x 80 x 15 mm cell;
- "antenna": the paraboloid z = f - r^2/(4f), f = 40 mm, 128 x 128 grid, over
  a 100 x 100 mm window with a 6 x 6 mm sensor at its centre, parallel beam.

Both engines use every core (numba prange; Embree queries split over threads).
Each number is the best of `--repeat` runs after a warm-up (compilation and
Embree scene build are excluded; the scene build is timed separately).

    python benchmarks/trace_throughput.py [--kernel-photons N] [--mesh-photons N]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numba

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from helpers import antenna_scene, arapuca_scene, paraboloid, random_smooth  # noqa: E402

from pipeline.trace.kernel import trace_heightfield  # noqa: E402
from pipeline.trace.mesh import MeshScene, trace_mesh  # noqa: E402
from pipeline.trace.surface_mesh import heightfield_triangles  # noqa: E402


def best_of(fn, repeat):
    best = None
    for _ in range(repeat):
        r = fn()
        if best is None or r.seconds < best.seconds:
            best = r
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kernel-photons", type=int, default=400_000)
    ap.add_argument("--mesh-photons", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()

    scenes = {
        "isotropic": (arapuca_scene("isotropic", "x0"), random_smooth(3, n=64)),
        "antenna": (antenna_scene("parallel"), paraboloid(128)),
    }
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
          f"numba threads {numba.get_num_threads()}, python {platform.python_version()}")
    print(f"{'scene':10s} {'engine':7s} {'photons':>9s} {'seconds':>8s} {'photons/s':>12s} "
          f"{'segments/s':>12s} {'efficiency':>18s}")
    for name, (scene, hf) in scenes.items():
        trace_heightfield(scene, hf, 1000, args.seed)  # compile / warm
        k = best_of(lambda: trace_heightfield(scene, hf, args.kernel_photons, args.seed), args.repeat)
        t0 = time.perf_counter()
        ms = MeshScene(*heightfield_triangles(hf))
        build = time.perf_counter() - t0
        trace_mesh(scene, ms, 1000, args.seed)
        m = best_of(lambda: trace_mesh(scene, ms, args.mesh_photons, args.seed), args.repeat)
        ms.close()
        for r in (k, m):
            print(f"{name:10s} {r.engine:7s} {r.photons:9d} {r.seconds:8.3f} "
                  f"{r.photons / r.seconds:12.4g} {r.segments / r.seconds:12.4g} "
                  f"{r.efficiency:8.4f} +- {r.stderr:.4f}")
        print(f"{name:10s} ratio kernel/mesh: photons/s {(k.photons / k.seconds) / (m.photons / m.seconds):.1f}x, "
              f"segments/s {(k.segments / k.seconds) / (m.segments / m.seconds):.1f}x; "
              f"Embree scene build {build * 1e3:.1f} ms; "
              f"segments per photon {k.segments / k.photons:.1f}")


if __name__ == "__main__":
    main()
