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

`--engine mesh` compares the Embree mesh engines instead, on each reference
surface meshed with `heightfield_triangles` (their counts may differ by a
few photons: the mesh engine's float32 paths changed).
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
              f"{numba.get_num_threads()}, load {os.getloadavg()[0]:.2f}; {args.photons} photons, "
              f"best of {args.rounds} interleaved rounds, CPU time, {args.engine}")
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


if __name__ == "__main__":
    raise SystemExit(main())
