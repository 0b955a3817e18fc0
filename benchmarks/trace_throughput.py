"""Throughput of the two tracers on the same scenes, in one process.

Scenes (the foundation issue's):
- "isotropic": 64 x 64 random smooth surface (a GA-like individual), isotropic
  source, 6 x 6 mm SiPM on the wall x = 0 of a 100 x 80 x 15 mm cell;
- "antenna": the paraboloid z = f - r^2/(4f), f = 40 mm, 128 x 128 grid, over
  a 100 x 100 mm window with a 6 x 6 mm sensor at its centre, parallel beam.

Both engines use every core (numba prange; Embree queries split over threads).
Each number is the best of `--repeat` runs after a warm-up (compilation and
Embree scene build are excluded; the scene build is timed separately).

`--designs` instead times the kernel alone on the committed designs
(designs/NAME.toml with its reference surface designs/NAME/surface.npz): the
paper's three experiments, the speed the optimiser sees.  It uses only the
public tracing API, so the same script measures an older checkout
(``PYTHONPATH=OLD python benchmarks/trace_throughput.py --designs``).

    python benchmarks/trace_throughput.py [--kernel-photons N] [--mesh-photons N]
    python benchmarks/trace_throughput.py --designs [--cpu] [--kernel-photons N] [--repeat R]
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

from pipeline.trace.kernel import trace_heightfield  # noqa: E402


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
    ap.add_argument("--designs", action="store_true",
                    help="time the kernel on the committed designs' reference surfaces instead")
    ap.add_argument("--cpu", action="store_true",
                    help="with --designs: CPU seconds of this process instead of wall seconds (steadier "
                         "on a shared machine; with NUMBA_NUM_THREADS=1, the speed of one core)")
    args = ap.parse_args()
    if args.designs:
        return committed_designs(args)
    from helpers import antenna_scene, arapuca_scene, paraboloid, random_smooth

    from pipeline.trace.mesh import MeshScene, trace_mesh
    from pipeline.trace.surface_mesh import heightfield_triangles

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
        run = lambda: trace_heightfield(scene, hf, args.kernel_photons, args.seed)  # noqa: E731
        k = best_of((lambda: _cpu_timed(run)) if args.cpu else run, args.repeat)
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


def _cpu_timed(fn):
    """Run fn; return its result with .seconds replaced by the CPU seconds it took."""
    t0 = time.process_time()
    r = fn()
    r.seconds = time.process_time() - t0
    return r


def committed_designs(args) -> None:
    """The kernel on each committed design's reference surface: photons/s and segments/s."""
    from pipeline.design import load_design
    from pipeline.surface_io import load_surface
    from pipeline.trace.scene import Scene

    root = Path(__file__).resolve().parents[1] / "designs"
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
          f"numba threads {numba.get_num_threads()}, python {platform.python_version()}, "
          f"load {os.getloadavg()[0]:.2f}")
    clock = "CPU seconds" if args.cpu else "seconds"
    print(f"{'design':18s} {'photons':>9s} {clock:>8s} {'photons/s':>12s} {'segments/s':>12s} "
          f"{'efficiency':>18s}")
    for path in sorted(root.glob("*.toml")):
        ref = path.with_suffix("") / "surface.npz"
        if not ref.is_file():
            continue
        design = load_design(path)
        hf = load_surface(ref, design.box.width, design.box.depth, design.box.height)
        scene = Scene.from_design(design)
        trace_heightfield(scene, hf, 1000, args.seed)  # compile / warm
        run = lambda: trace_heightfield(scene, hf, args.kernel_photons, args.seed)  # noqa: E731
        k = best_of((lambda: _cpu_timed(run)) if args.cpu else run, args.repeat)
        print(f"{design.name:18s} {k.photons:9d} {k.seconds:8.3f} {k.photons / k.seconds:12.4g} "
              f"{k.segments / k.seconds:12.4g} {k.efficiency:8.4f} +- {k.stderr:.4f}")


if __name__ == "__main__":
    main()
