"""Peak memory of the commands against their size, the source of `pipeline.resources`' estimates.

    python benchmarks/memory_use.py

Each command runs in a fresh process; its peak resident memory (ru_maxrss)
is read at two sizes, and the slope (bytes per photon, per grid node) is
printed next to the constant `pipeline/resources.py` uses, which must not
exceed it (the estimates are lower bounds: a job that would fit is never
refused).
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from pipeline import resources  # noqa: E402


def peak_mb(*args) -> float:
    """Peak resident memory (MB) of `pipeline ARGS` in a fresh process."""
    code = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True, "
            "stdout=subprocess.DEVNULL); print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, "-c", code, sys.executable, "-m", "pipeline", *map(str, args)],
                       capture_output=True, text=True, env=env, check=True)
    return int(p.stdout.strip()) / 1024.0


def slope(label, sizes, run, unit, constant) -> None:
    a, b = (peak_mb(*run(s)) for s in sizes)
    per = (b - a) * 2**20 / (sizes[1] - sizes[0])
    print(f"{label:42s} {sizes[0]:>10,} -> {sizes[1]:>10,} {unit:8s}: {a:7.0f} -> {b:7.0f} MB, "
          f"{per:8.1f} B/{unit}; resources.py: {constant}")


def main() -> None:
    from helpers import ga_like_surface

    from pipeline.design import load_design
    from pipeline.surface_io import Heightfield, save_surface

    design = ROOT / "designs" / "arapuca-isotropic.toml"
    surface = ROOT / "designs" / "arapuca-isotropic" / "surface.npz"
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        kernel_batch = resources.photons_held("kernel", 10**12)
        mesh_batch = resources.photons_held("mesh", 10**12)
        print(f"photons held at once: kernel {kernel_batch:,}, mesh {mesh_batch:,} "
              f"({'batches' if kernel_batch < 10**12 else 'all of them'})")
        kernel_run = lambda n: ("trace", design, "--surface", surface, "--photons", n, "--json")
        mesh_run = lambda n: ("trace", design, "--surface", surface, "--engine", "mesh", "--photons", n, "--json")
        # per photon held: below one batch; then flat (or not) beyond it
        slope("pipeline trace --surface (kernel), photons", (min(10**5, kernel_batch // 10),
                                                             min(10**6, kernel_batch)),
              kernel_run, "photon", resources.BYTES_PER_PHOTON["kernel"])
        slope("  beyond one batch", (min(10**6, kernel_batch), 10**7), kernel_run, "photon", "0 when batched")
        slope("pipeline trace --engine mesh, photons", (min(2 * 10**4, mesh_batch // 10), min(2 * 10**5, mesh_batch)),
              mesh_run, "photon", resources.BYTES_PER_PHOTON["mesh"])
        slope("  beyond one batch", (min(2 * 10**5, mesh_batch), 2 * 10**6), mesh_run, "photon", "0 when batched")
        for n in (500, 1500):
            save_surface(tmp / f"plane{n}.npz",
                         Heightfield.from_function(100.0, 80.0, n, n, lambda X, Y: 10 + 0.01 * X))
        slope("pipeline trace --surface, grid nodes", (500**2, 1500**2),
              lambda nodes: ("trace", design, "--surface", tmp / f"plane{round(nodes ** 0.5)}.npz",
                             "--photons", 1000, "--json"), "node", resources.KERNEL_BYTES_PER_NODE)
        population = load_design(design).ga.population
        slope(f"pipeline optimize --generations 0, grid nodes ({population} ind.)", (64**2, 256**2),
              lambda nodes: ("optimize", design, "--out", tmp / f"o{nodes}", "--quiet", "--generations", 0,
                             "--set", f"surface.nx={round(nodes ** 0.5)}",
                             "--set", f"surface.ny={round(nodes ** 0.5)}"),
              "node", f"{resources.HEIGHT_BYTES} x {population} + {resources.KERNEL_BYTES_PER_NODE}")
        parallel = ROOT / "designs" / "arapuca-parallel.toml"
        for n in (64, 192):
            save_surface(tmp / f"ga{n}.npz", ga_like_surface(load_design(parallel), n, 7))
        slope("pipeline shape, grid nodes", (64**2, 192**2),
              lambda nodes: ("shape", parallel, "--surface", tmp / f"ga{round(nodes ** 0.5)}.npz",
                             "--out", tmp / f"s{nodes}"), "node", resources.GEOMETRY_BYTES_PER_NODE)
    print(f"available now: {resources.available_memory() / 1e9:.1f} GB "
          f"(RLIMIT_AS {resource.getrlimit(resource.RLIMIT_AS)[0]})")


if __name__ == "__main__":
    main()
