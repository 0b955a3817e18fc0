"""Is the kernel bit-reproducible when compiled for another CPU?

    python benchmarks/reproducibility.py [--cpus host generic haswell znver3]

The kernel is compiled with fastmath contraction (fused multiply-add where
the CPU has it), so its float results may differ between CPUs.  This
compiles it for several numba CPU targets on this machine (NUMBA_CPU_NAME,
each in a fresh cache; "generic" is plain x86-64 without FMA), runs the
same work in each, and compares:

- per-photon outcome and reflection count of 5 x 100,000 isotropic photons
  on random smooth surfaces (a digest);
- the detected count of each committed reference (`pipeline check`'s trace);
- the history of the short optimiser run of each committed design;

and counts the fused multiply-adds in the compiled bounce loop (`trace_block`).

Embree (the mesh engine) picks its SIMD kernels at run time and cannot be
switched here, so the mesh engine is not covered.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def work() -> dict:
    """What one CPU target computes (run in a subprocess)."""
    import numpy as np

    sys.path.insert(0, str(ROOT / "tests"))
    from helpers import arapuca_scene, random_smooth

    from pipeline.design import load_design
    from pipeline.regression import load_expected, reference_dir
    from pipeline.regression_optimizer import run_short
    from pipeline.surface_io import load_surface
    from pipeline.trace import kernel
    from pipeline.trace.grid import prepare
    from pipeline.trace.scene import Scene
    from pipeline.trace.sources import stream_key

    out = {}
    digest = hashlib.sha256()
    for s in range(1, 6):
        o, r, g = kernel._trace_many(arapuca_scene("isotropic").params, *prepare(random_smooth(s)),
                                     np.uint64(stream_key(s)), 0, 100_000)
        digest.update(o.tobytes() + r.tobytes() + g.tobytes())
    out["photons digest"] = digest.hexdigest()[:16]
    asm = "".join(kernel.trace_block.inspect_asm(sig) for sig in kernel.trace_block.signatures)
    out["FMA instructions"] = sum(asm.count(op) for op in ("vfmadd", "vfmsub", "vfnmadd", "vfnmsub"))
    for path in sorted((ROOT / "designs").glob("*.toml")):
        design, ref = load_design(path), reference_dir(path)
        if (ref / "expected.json").is_file():
            e = load_expected(ref / "expected.json")
            b = design.box
            hf = load_surface(ref / "surface.npz", b.width, b.depth, b.height)
            out[f"{path.stem} detected"] = kernel.trace_heightfield(
                Scene.from_design(design), hf, e["photons"], e["seed"]).detected
        h = run_short(design)
        out[f"{path.stem} optimizer"] = hashlib.sha256(json.dumps(h["history"]).encode()).hexdigest()[:16]
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cpus", nargs="+", default=["host", "generic", "haswell", "znver3"])
    ap.add_argument("--work", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.work:
        print(json.dumps(work()))
        return
    import llvmlite.binding as llvm

    rows = {}
    with tempfile.TemporaryDirectory() as caches:
        for cpu in args.cpus:
            env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(caches) / cpu),
                       PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
            if cpu != "host":
                env["NUMBA_CPU_NAME"] = cpu
            p = subprocess.run([sys.executable, __file__, "--work"], env=env, capture_output=True, text=True)
            if p.returncode:
                print(f"{cpu}: failed\n{p.stderr[-2000:]}")
                continue
            rows[f"{cpu} ({llvm.get_host_cpu_name()})" if cpu == "host" else cpu] = json.loads(
                p.stdout.strip().splitlines()[-1])
    keys = list(next(iter(rows.values())))
    print(f"{'target':22s} " + " ".join(f"{k:>26s}" for k in keys))
    for cpu, r in rows.items():
        print(f"{cpu:22s} " + " ".join(f"{str(r[k]):>26s}" for k in keys))
    results = [{k: v for k, v in r.items() if k != "FMA instructions"} for r in rows.values()]
    same = all(r == results[0] for r in results)
    print("identical on every target" if same else "targets DIFFER")


if __name__ == "__main__":
    main()
