"""How far the kernel and the mesh engine disagree on the same photons, photon by photon.

    python benchmarks/paired_engines.py [--photons 20000] [--seeds 8]

Both engines trace the same photons (the shared counter-based stream), so a
photon that ends differently is one whose path a rounding difference
changed: float32 Embree against the float64 kernel, and the mesh engine's
1e-4 mm relaunch offset.  For each scene of tests/test_engines_agree.py this
prints, over several seeds: the net difference in detections, how many
photons ended differently (outcome or reflection count), and how many of
those were detected within 10 reflections by either engine.  These numbers
are where `pipeline.tolerances.PAIRED` comes from (docs/testing.md).

Each photon's fate, reflection count and segments come from the engines'
`photon_fates` (`pipeline.trace.kernel`, `pipeline.trace.mesh`).
"""

from __future__ import annotations

import argparse
import platform
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from helpers import antenna_scene, arapuca_scene, paraboloid, random_smooth  # noqa: E402

from pipeline.surface_io import Heightfield  # noqa: E402
from pipeline.trace import kernel, mesh  # noqa: E402
from pipeline.trace.interaction import DETECTED  # noqa: E402
from pipeline.trace.scene import SceneSensor  # noqa: E402
from pipeline.trace.surface_mesh import heightfield_triangles  # noqa: E402


def lossy(scene):
    first = scene.sensors[0]
    return scene.replace(sensors=(SceneSensor(first.face, first.rect, 0.6),), r_reflector=0.97,
                         r_walls=0.9, r_window=0.8)


def scenes():
    surfaces = {"flat": Heightfield.flat(100.0, 80.0, 11.0, 16, 16), "random-smooth": random_smooth(3)}
    for name, hf in surfaces.items():
        for source in ("parallel", "isotropic"):
            for face in ("x0", "window"):
                yield f"{name} {source} {face}", arapuca_scene(source, face), hf
    for source in ("parallel", "isotropic"):
        yield f"paraboloid {source} window", antenna_scene(source), paraboloid(64)
        yield f"lossy random {source} x0", lossy(arapuca_scene(source, "x0")), random_smooth(5)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--photons", type=int, default=20_000)
    ap.add_argument("--seeds", type=int, default=8)
    args = ap.parse_args(argv)
    n = args.photons
    print(f"machine: {platform.machine()}, python {platform.python_version()}; "
          f"{n} photons x seeds 1..{args.seeds}")
    print(f"{'scene':30s} {'detected':>8s} {'net difference (each seed)':>40s} {'ended differently':>18s} "
          f"{'of them <= 10 refl.':>20s}")
    worst = {"net": 0, "differ": 0, "early": 0}
    for name, scene, hf in scenes():
        ms = mesh.MeshScene(*heightfield_triangles(hf))
        nets, differs, earlies, detected = [], [], [], []
        for seed in range(1, args.seeds + 1):
            ok, rk, _ = kernel.photon_fates(scene, hf, n, seed)
            om, rm, _ = mesh.photon_fates(scene, ms, n, seed)
            differ = (ok != om) | (rk != rm)
            dk, dm = ok >= DETECTED, om >= DETECTED
            early = differ & ((dk & (rk <= 10)) | (dm & (rm <= 10)))
            nets.append(int(dm.sum()) - int(dk.sum()))
            differs.append(int(differ.sum()))
            earlies.append(int(early.sum()))
            detected.append(int(dk.sum()))
        ms.close()
        worst["net"] = max(worst["net"], max(abs(v) for v in nets))
        worst["differ"] = max(worst["differ"], max(differs))
        worst["early"] = max(worst["early"], max(earlies))
        print(f"{name:30s} {int(np.mean(detected)):8d} {' '.join(f'{v:+d}' for v in nets):>40s} "
              f"{max(differs):>12d} max {max(earlies):>14d} max")
    print(f"worst: net {worst['net']}, ended differently {worst['differ']} "
          f"({100 * worst['differ'] / n:.2f} %), of them detected within 10 reflections {worst['early']}")


if __name__ == "__main__":
    main()
