"""A tracer of an older checkout against this one, in one process, interleaved.

On a shared machine two benchmark runs minutes apart see different loads;
this puts both kernels in the same process and alternates them, so each
gets the same conditions, and keeps the best of `--rounds` for each (the
least disturbed).  The older checkout's `pipeline` package is copied to a
temporary folder as `pipeline_old` (imports rewritten), so both import side
by side.  Each design's reference surface (designs/NAME/surface.npz) is
traced by both on the same photons; the script checks they give the same
segments and detections (the paper's model is unchanged), and prints the
CPU time per segment (steadier than wall time under load) and the ratio.

    git archive REV | tar -x -C /tmp/old        # any older checkout
    python benchmarks/kernel_ab.py --old /tmp/old [--threads 1] [--rounds 5] [--photons 200000]
    python benchmarks/kernel_ab.py --old /tmp/old --engine mesh --photons 50000
    python benchmarks/kernel_ab.py --old /tmp/old --rough [--threads 1] [--rounds 5]

`--engine mesh` compares the Embree mesh engines instead, on each reference
surface meshed with `heightfield_triangles` (their counts may differ by a
few photons: the mesh engine's float32 paths changed).

`--rough` traces populations instead of the reference surfaces, where the
paper's GA spends its time (docs/benchmarks.md, `ga_generation`): on
arapuca-isotropic and arapuca-parallel, 40 random Fourier surfaces of 15 x 15
modes hanging from the top down to the floor (as rough as the paper's GA
population) and 40 of 4 x 4 modes over the top 30 % of the box, each at
2,000 photons in 10 batches (`trace_population`, the GA's call).
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = ("antenna", "arapuca-isotropic", "arapuca-parallel")


def _copy_as_old(old_root: Path, dest: Path) -> None:
    """Copy old_root/pipeline to dest/pipeline_old with its imports renamed."""
    shutil.copytree(old_root / "pipeline", dest / "pipeline_old",
                    ignore=shutil.ignore_patterns("__pycache__"))
    for path in (dest / "pipeline_old").rglob("*.py"):
        text = path.read_text()
        text = re.sub(r"\bpipeline\.", "pipeline_old.", text)
        text = re.sub(r"\bfrom pipeline import\b", "from pipeline_old import", text)
        path.write_text(text)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--old", required=True, help="root of the older checkout (holds pipeline/)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--photons", type=int, default=200_000)
    ap.add_argument("--engine", choices=("kernel", "mesh"), default="kernel")
    ap.add_argument("--rough", action="store_true",
                    help="trace GA-like populations (trace_population) instead of the reference surfaces")
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="kernel-ab-"))
    try:
        _copy_as_old(Path(args.old), tmp)
        sys.path.insert(0, str(tmp))
        sys.path.insert(0, str(ROOT))
        import numba

        numba.set_num_threads(args.threads)
        import os
        import platform

        import pipeline.trace.kernel as new_kernel
        import pipeline.trace.mesh as new_mesh
        import pipeline_old.trace.kernel as old_kernel
        import pipeline_old.trace.mesh as old_mesh
        from pipeline.design import load_design as load_new
        from pipeline.trace.surface_mesh import heightfield_triangles
        from pipeline.surface_io import load_surface
        from pipeline.trace.scene import Scene as NewScene
        from pipeline_old.design import load_design as load_old
        from pipeline_old.trace.scene import Scene as OldScene

        print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, numba threads "
              f"{numba.get_num_threads()}, load {os.getloadavg()[0]:.2f}; "
              f"{'40 surfaces x 2000' if args.rough else args.photons} photons, "
              f"best of {args.rounds} interleaved rounds, CPU time, {args.engine}")
        if args.rough:
            _rough_populations(args, old_kernel, new_kernel, load_old, load_new, OldScene, NewScene)
            return 0
        print(f"{'design':18s} {'old ns/seg':>10s} {'new ns/seg':>10s} {'new/old':>8s}  (same segments, detected)")
        for name in DESIGNS:
            path = ROOT / "designs" / f"{name}.toml"
            d_old, d_new = load_old(path), load_new(path)
            box = d_new.box
            hf = load_surface(ROOT / "designs" / name / "surface.npz", box.width, box.depth, box.height)
            if args.engine == "kernel":
                def tracer(module, scene):
                    return lambda n: module.trace_heightfield(scene, hf, n, 1)
                engines = (("old", tracer(old_kernel, OldScene.from_design(d_old))),
                           ("new", tracer(new_kernel, NewScene.from_design(d_new))))
            else:
                tri = heightfield_triangles(hf)
                meshes = [old_mesh.MeshScene(*tri), new_mesh.MeshScene(*tri)]

                def tracer(module, scene, ms):
                    return lambda n: module.trace_mesh(scene, ms, n, 1)
                engines = (("old", tracer(old_mesh, OldScene.from_design(d_old), meshes[0])),
                           ("new", tracer(new_mesh, NewScene.from_design(d_new), meshes[1])))
            best = {}
            for tag, trace in engines:
                trace(1000)  # compile / warm
            for _ in range(args.rounds):
                for tag, trace in engines:
                    t0 = time.process_time()
                    r = trace(args.photons)
                    cpu = time.process_time() - t0
                    if tag not in best or cpu < best[tag][0]:
                        best[tag] = (cpu, r.segments, r.detected)
            if args.engine == "mesh":
                for ms in meshes:
                    ms.close()
            (c_old, s_old, n_old), (c_new, s_new, n_new) = best["old"], best["new"]
            same = "yes" if (s_old, n_old) == (s_new, n_new) else f"NO: {s_old}/{n_old} vs {s_new}/{n_new}"
            print(f"{name:18s} {c_old / s_old * 1e9:10.1f} {c_new / s_new * 1e9:10.1f} {c_new / c_old:8.3f}  "
                  f"({s_old} segments, {n_old} detected: {same})")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


#: (design, Fourier modes per axis, relief as a fraction of the box height) of `--rough`.
ROUGH_POPULATIONS = (("arapuca-isotropic", 15, 0.97), ("arapuca-isotropic", 4, 0.3),
                     ("arapuca-parallel", 15, 0.97), ("arapuca-parallel", 4, 0.3))


def rough_population(box, nodes: int, count: int, modes: int, relief: float, seed: int = 7):
    """(x, y, zs): `count` random cosine series of `modes` x `modes` terms (amplitudes falling as
    1 / (1 + kx + ky)), scaled to hang `relief` of the box height down from its top, clipped at 0.3 mm."""
    import numpy as np

    rng = np.random.default_rng(seed)
    x = np.linspace(0.0, box.width, nodes)
    y = np.linspace(0.0, box.depth, nodes)
    X, Y = np.meshgrid(x, y)
    zs = np.empty((count, nodes, nodes))
    for p in range(count):
        z = np.zeros_like(X)
        for kx in range(modes):
            for ky in range(modes):
                z += (rng.normal() / (1 + kx + ky)
                      * np.cos(np.pi * kx * X / box.width + rng.uniform(0, 2 * np.pi))
                      * np.cos(np.pi * ky * Y / box.depth + rng.uniform(0, 2 * np.pi)))
        z = (z - z.min()) / (z.max() - z.min())
        zs[p] = np.clip(box.height * (1.0 - relief * z), 0.3, box.height)
    return x, y, zs


def _rough_populations(args, old_kernel, new_kernel, load_old, load_new, OldScene, NewScene) -> None:
    """`--rough`: both kernels' `trace_population` on GA-like populations, interleaved."""
    print(f"{'population':44s} {'old ns/seg':>10s} {'new ns/seg':>10s} {'new/old':>8s}  (same segments, detected)")
    for name, modes, relief in ROUGH_POPULATIONS:
        path = ROOT / "designs" / f"{name}.toml"
        d_old, d_new = load_old(path), load_new(path)
        x, y, zs = rough_population(d_new.box, 64, 40, modes, relief)
        engines = (("old", old_kernel, OldScene.from_design(d_old)),
                   ("new", new_kernel, NewScene.from_design(d_new)))
        for _, module, scene in engines:
            module.trace_population(scene, x, y, zs[:2], 200, 1, 10)  # compile / warm
        best = {}
        for _ in range(args.rounds):
            for tag, module, scene in engines:
                t0 = time.process_time()
                r = module.trace_population(scene, x, y, zs, 2000, 3, 10)
                cpu = time.process_time() - t0
                if tag not in best or cpu < best[tag][0]:
                    best[tag] = (cpu, r.segments, int(r.detected_by_batch.sum()))
        (c_old, s_old, n_old), (c_new, s_new, n_new) = best["old"], best["new"]
        same = "yes" if (s_old, n_old) == (s_new, n_new) else f"NO: {s_old}/{n_old} vs {s_new}/{n_new}"
        label = f"{name}, {modes}x{modes} modes, relief {relief:.2f}"
        print(f"{label:44s} {c_old / s_old * 1e9:10.1f} {c_new / s_new * 1e9:10.1f} {c_new / c_old:8.3f}  "
              f"({s_old} segments, {n_old} detected: {same})")


if __name__ == "__main__":
    raise SystemExit(main())
