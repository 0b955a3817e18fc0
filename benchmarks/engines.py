"""Photons per second of the kernel, the mesh engine and Geant4 on the same scenes, in one run.

Scenes: the committed designs with their reference surfaces
(designs/NAME/surface.npz), and arapuca-parallel's exported part (its
trap.gdml for Geant4, its STL for the mesh engine).  Every engine starts the
same photons (seed 1), so the detected counts are a paired comparison too.

- kernel, mesh: warm (compiled, scene built), best of `--repeat`, both cores.
- geant4: wall time of `trace_gdml` (worker processes started, GDML read,
  physics built, photons traced), `--workers` processes; and its beam time
  alone (the photon loop, no start-up).
- "python": the cost of the one per-step Python callback, from the same
  Geant4 scene with and without the stepping action (arapuca-isotropic's
  reference surface with every reflectivity 0.9, so that photons die
  without the cap: 0.9^50 = 0.5 % reach it).

    python benchmarks/engines.py [--photons N] [--geant4-photons N] [--workers W]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.design import load_design  # noqa: E402
from pipeline.geant4 import engine, runtime  # noqa: E402
from pipeline.surface_io import load_surface  # noqa: E402
from pipeline.trace.kernel import trace_heightfield  # noqa: E402
from pipeline.trace.mesh import MeshScene, trace_mesh  # noqa: E402
from pipeline.trace.scene import Scene  # noqa: E402
from pipeline.trace.surface_mesh import heightfield_triangles  # noqa: E402


def best_of(fn, repeat):
    best = None
    for _ in range(repeat):
        r = fn()
        if best is None or r.seconds < best.seconds:
            best = r
    return best


def row(scene, name, r, seconds=None):
    seconds = r.seconds if seconds is None else seconds
    rate = r.photons / seconds
    print(f"{scene:22s} {name:13s} {r.photons:>8d} {seconds:8.2f} {rate:>11.4g} "
          f"{r.segments / r.photons:>8.1f} {r.detected:>8d} {r.efficiency:.4f} +- {r.stderr:.4f}", flush=True)
    return rate


STEPLESS = r'''
import json, sys, time
import numpy as np
from pipeline.geant4 import app
if sys.argv[2] == "none":
    def build(self):
        self.SetUserAction(self.primaries)
        self.SetUserAction(app._Tracking(self.tally, self.primaries))
    app._Actions.Build = build
with np.load(sys.argv[3]) as f:
    photons = {k: f[k] for k in ("origins", "dirs", "polarisations")}
out = app.run(sys.argv[1], photons, 1, 0, 50)
print(json.dumps({"beam_s": float(out["beam_s"]), "steps": int(out["steps"].sum())}))
'''


def python_step_cost(photons: int) -> None:
    name = "arapuca-isotropic"
    d = load_design(ROOT / "designs" / f"{name}.toml")
    r = dataclasses.replace(d.optics.reflectivity, reflector=0.9, walls=0.9, window=0.9)
    d = d.replace(optics=dataclasses.replace(d.optics, reflectivity=r))
    hf = load_surface(ROOT / "designs" / name / "surface.npz", d.box.width, d.box.depth, d.box.height)
    with tempfile.TemporaryDirectory() as tmp:
        gdml = engine.write_trap(d, hf, Path(tmp) / "trap.gdml")
        np.savez(Path(tmp) / "p.npz", **engine.start_photons(Scene.from_design(d), photons, 1))
        (Path(tmp) / "drive.py").write_text(STEPLESS)
        rates = {}
        for mode in ("none", "ours"):
            out = subprocess.run([sys.executable, str(Path(tmp) / "drive.py"), str(gdml), mode,
                                  str(Path(tmp) / "p.npz")], capture_output=True, text=True,
                                 env=runtime.worker_environment() | {"PYTHONPATH": str(ROOT)})
            res = json.loads(out.stdout.strip().splitlines()[-1])
            rates[mode] = res
        a, b = rates["none"], rates["ours"]
        # the same photons take (nearly: those past the cap go on) the same steps; only ours counts them
        extra = (b["beam_s"] - a["beam_s"]) / b["steps"] * 1e6
        print(f"python per-step cost ({name}, every R = 0.9, {photons} photons, {b['steps']} steps, 1 process): "
              f"beam {a['beam_s']:.2f} s without a stepping action, {b['beam_s']:.2f} s with ours: "
              f"{extra:+.2f} us per step, {100 * (b['beam_s'] / a['beam_s'] - 1):+.0f} % of the beam time")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--photons", type=int, default=200_000, help="kernel and mesh engine photons")
    ap.add_argument("--geant4-photons", type=int, default=20_000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    runtime.require()
    print(f"machine: {os.cpu_count()} cpus, load {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} "
          f"{os.getloadavg()[2]:.2f} (1/5/15 min) at start")
    print(f"{'scene':22s} {'engine':13s} {'photons':>8s} {'seconds':>8s} {'photons/s':>11s} "
          f"{'steps/ph':>8s} {'detected':>8s} efficiency")
    ratios = {}
    n, ng, seed = args.photons, args.geant4_photons, args.seed
    for name in ("antenna", "arapuca-parallel", "arapuca-isotropic"):
        d = load_design(ROOT / "designs" / f"{name}.toml")
        hf = load_surface(ROOT / "designs" / name / "surface.npz", d.box.width, d.box.depth, d.box.height)
        scene = Scene.from_design(d)
        trace_heightfield(scene, hf, 1000, seed)                     # compile / warm
        k = best_of(lambda: trace_heightfield(scene, hf, n, seed), args.repeat)
        rk = row(name, "kernel", k)
        ms = MeshScene(*heightfield_triangles(hf))
        trace_mesh(scene, ms, 1000, seed)
        m = best_of(lambda: trace_mesh(scene, ms, n, seed), args.repeat)
        ms.close()
        rm = row(name, "mesh", m)
        with tempfile.TemporaryDirectory() as tmp:
            gdml = engine.write_trap(d, hf, Path(tmp) / "trap.gdml")
            g = engine.trace_gdml(d, gdml, ng, seed, workers=args.workers)
        rg = row(name, f"geant4 x{args.workers}", g)
        beam = g.extra["geant4_timings_s"]["beam_s"]
        row(name, "geant4 beam", g, beam)
        kn = trace_heightfield(scene, hf, ng, seed)
        print(f"{'':22s} paired on the first {ng} photons: geant4 {g.detected}, kernel {kn.detected} "
              f"(difference {g.detected - kn.detected})", flush=True)
        ratios[name] = (rk / rg, rm / rg, rk / (ng / beam))

    # the exported part: arapuca-parallel's reference surface through pipeline shape
    from pipeline.geometry.stage import shape
    import trimesh

    name = "arapuca-parallel part"
    d = load_design(ROOT / "designs" / "arapuca-parallel.toml")
    d = d.replace(export=dataclasses.replace(d.export, step=False))
    hf = load_surface(ROOT / "designs" / "arapuca-parallel" / "surface.npz", d.box.width, d.box.depth,
                      d.box.height)
    scene = Scene.from_design(d)
    with tempfile.TemporaryDirectory() as tmp:
        shape(d, hf, tmp)
        mesh = trimesh.load(Path(tmp) / "reflector.stl")
        ms = MeshScene.from_trimesh(mesh)
        trace_mesh(scene, ms, 1000, seed)
        m = best_of(lambda: trace_mesh(scene, ms, n, seed), args.repeat)
        rm = row(name, "mesh", m)
        mn = trace_mesh(scene, ms, ng, seed)
        ms.close()
        g = engine.trace_gdml(d, Path(tmp) / "trap.gdml", ng, seed, workers=args.workers)
        rg = row(name, f"geant4 x{args.workers}", g)
        beam = g.extra["geant4_timings_s"]["beam_s"]
        row(name, "geant4 beam", g, beam)
        print(f"{'':22s} paired on the first {ng} photons: geant4 {g.detected}, mesh {mn.detected} "
              f"(difference {g.detected - mn.detected}); {len(mesh.faces)} triangles", flush=True)
        ratios[name] = (None, rm / rg, None)

    print("ratios (photons/s): kernel / geant4 (wall), mesh / geant4 (wall), kernel / geant4 (beam only)")
    for name, (a, b, c) in ratios.items():
        fmt = lambda v: "-" if v is None else f"{v:.0f}x"
        print(f"  {name:22s} {fmt(a):>8s} {fmt(b):>8s} {fmt(c):>8s}")
    python_step_cost(min(ng, 20_000))
    print(f"load at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
