"""Does the part catch the light its surface caught?  Every zoo design, shaped, verified, re-traced.

    python benchmarks/part_fidelity.py [--zoo exports/zoo/2] [--photons 400000] [--seed 11]
        [--designs NAME,...] [--out /tmp/part_fidelity] [--face-grid 256]

For each design folder of a `benchmarks/design_zoo.py` run (NAME/design.toml
and the default optimiser's NAME/ours/surface.npz), as a user runs them:
`pipeline shape` into OUT/NAME, `pipeline verify` of its STL, then the
optimised surface (the kernel) and the part's STL (the mesh engine, as
`pipeline trace --mesh` traces it) on the same photons (`--seed`), photon by
photon (`photon_fates`), so the difference is the part's, not the photons'
(docs/geometry.md, "An already buildable surface is fitted"), and its
standard error is the paired one: the spread of the photons' differences.
Prints one line per design and a summary; writes OUT/part_fidelity.json.

Where the part and its surface differ, `--face-grid N` (default 256; 0: off)
says whether it is their shapes or the two engines: the part's optical face
(the lowest hit of a vertical ray up through the window,
`pipeline.verify.face.optical_face`) is sampled
on an N x N grid and traced by the kernel on the same photons (and
compared with the kernel's triangles there: `face_departure_max_mm`, the
share of the window where they part by more than 0.05 mm).  `geometry`
= face / surface - 1 is what the fitted part changes (between the
optimiser's grid nodes the smooth fit is not the kernel's triangles);
`engines` = part / face - 1 is the mesh engine against the kernel on nearly
the same shape, which should be noise.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.surface_io import Heightfield  # noqa: E402
from pipeline.verify.face import optical_face  # noqa: E402


def _pipeline(args: list[str]) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True, env=env)


def triangles_at(hf: Heightfield, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Heights ``(y.size, x.size)`` of the kernel's triangles of `hf` (each cell cut along its
    diagonal (x[i], y[j]) -> (x[i+1], y[j+1])) at the grid `x` by `y`."""
    i = np.clip(np.searchsorted(hf.x, x, side="right") - 1, 0, hf.x.size - 2)
    j = np.clip(np.searchsorted(hf.y, y, side="right") - 1, 0, hf.y.size - 2)
    u = ((x - hf.x[i]) / (hf.x[i + 1] - hf.x[i]))[None, :]
    v = ((y - hf.y[j]) / (hf.y[j + 1] - hf.y[j]))[:, None]
    J, I = np.meshgrid(j, i, indexing="ij")
    z00, z10, z01, z11 = hf.z[J, I], hf.z[J, I + 1], hf.z[J + 1, I], hf.z[J + 1, I + 1]
    lower = z00 + u * (z10 - z00) + v * (z11 - z10)        # v <= u
    upper = z00 + v * (z01 - z00) + u * (z11 - z01)        # v >= u
    return np.where(v <= u, lower, upper)


def _paired(a: np.ndarray, b: np.ndarray) -> dict:
    """b against a, photon by photon: relative difference and its standard error (same photons)."""
    d = b.astype(np.float64) - a
    mean_a = float(a.mean())
    return {"rel": float(d.mean()) / mean_a, "rel_se": float(d.std(ddof=1) / np.sqrt(d.size)) / mean_a}


def traced(toml: str, surface: Path, part_stl: Path, face_grid: int, photons: int, seed: int) -> dict:
    """The surface (kernel), the part's STL (mesh engine) and, with face_grid, the part's sampled
    optical face (kernel), on the same photons; paired differences between them."""
    from pipeline.design import load_design
    from pipeline.surface_io import load_surface
    from pipeline.trace import kernel, mesh
    from pipeline.trace.interaction import DETECTED
    from pipeline.trace.mesh_io import load_reflector_mesh
    from pipeline.trace.scene import Scene

    design = load_design(toml)
    box = design.box
    scene = Scene.from_design(design)
    hf = load_surface(surface, box.width, box.depth, box.height)
    detected = {"surface": kernel.photon_fates(scene, hf, photons, seed)[0] >= DETECTED}
    ms = mesh.MeshScene.from_trimesh(load_reflector_mesh(part_stl))
    detected["part"] = mesh.photon_fates(scene, ms, photons, seed)[0] >= DETECTED
    ms.close()
    row = {k: float(v.mean()) for k, v in detected.items()}
    row["part_over_surface"] = row["part"] / row["surface"] - 1.0
    row["part_over_surface_se"] = _paired(detected["surface"], detected["part"])["rel_se"]
    if face_grid:
        face = optical_face(load_reflector_mesh(part_stl), box.width, box.depth, face_grid)
        detected["face"] = kernel.photon_fates(scene, face, photons, seed)[0] >= DETECTED
        row["face"] = float(detected["face"].mean())
        gap = face.z - triangles_at(hf, face.x, face.y)
        row["face_departure_max_mm"] = float(np.abs(gap).max())
        row["face_departure_area_over_0.05mm"] = float(np.mean(np.abs(gap) > 0.05))
        geometry = _paired(detected["surface"], detected["face"])
        engines = _paired(detected["face"], detected["part"])
        row |= {"geometry": geometry["rel"], "geometry_se": geometry["rel_se"],
                "engines": engines["rel"], "engines_se": engines["rel_se"]}
    return row


def one_design(folder: Path, out: Path, photons: int, seed: int, face_grid: int = 0) -> dict:
    toml, surface = str(folder / "design.toml"), folder / "ours" / "surface.npz"
    shaped = _pipeline(["shape", toml, "--surface", str(surface), "--out", str(out)])
    row: dict = {"shape_exit": shaped.returncode}
    if shaped.returncode:
        row["error"] = (shaped.stderr or shaped.stdout).strip().splitlines()[-1:]
        return row
    verified = _pipeline(["verify", toml, "--mesh", str(out / "reflector.stl"), "--json"])
    row["verify_exit"] = verified.returncode
    if verified.stdout.strip().startswith("{"):
        row["verify_failures"] = json.loads(verified.stdout).get("failures")
    smoothing = json.loads((out / "geometry.json").read_text())["smoothing"]
    row |= {"exact": smoothing.get("exact"), "departure_max_mm": smoothing["departure_max_mm"]}
    return row | traced(toml, surface, out / "reflector.stl", face_grid, photons, seed)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--zoo", default=str(ROOT / "exports" / "zoo" / "2"), help="a design_zoo seed folder")
    ap.add_argument("--photons", type=int, default=400_000)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--designs", default="", help="comma-separated names (default: every design)")
    ap.add_argument("--out", default="/tmp/part_fidelity")
    ap.add_argument("--face-grid", type=int, default=256,
                    help="sample the part's optical face on N x N and trace it with the kernel (0: off)")
    args = ap.parse_args()

    zoo, out = Path(args.zoo), Path(args.out)
    names = args.designs.split(",") if args.designs else sorted(
        p.parent.parent.name for p in zoo.glob("*/ours/surface.npz"))
    if not names:
        print(f"{zoo}: no NAME/ours/surface.npz (run benchmarks/design_zoo.py first)", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    rows = {}
    for name in names:
        rows[name] = row = one_design(zoo / name, out / name, args.photons, args.seed, args.face_grid)
        pm = lambda key: f"{100 * row[key]:+.2f} +- {100 * row[key + '_se']:.2f} %"  # noqa: E731
        print(f"{name:28s} shape {row['shape_exit']} verify {row.get('verify_exit', '-')} "
              f"surface {row.get('surface') or 0:.4f} part {row.get('part') or 0:.4f} "
              f"part/surface-1 {pm('part_over_surface') if 'part' in row else '-'}"
              + (f" (geometry {pm('geometry')}, engines {pm('engines')})" if "geometry" in row else "")
              + (f"  {row['error'][0]}" if row.get("error") else ""), flush=True)
    (out / "part_fidelity.json").write_text(json.dumps(rows, indent=1))
    rels = [r["part_over_surface"] for r in rows.values() if "part_over_surface" in r]
    ok = sum(r["shape_exit"] == 0 and r.get("verify_exit") == 0 for r in rows.values())
    if rels:
        print(f"{len(rows)} designs: shape and verify exit 0 on {ok}; part/surface - 1 from "
              f"{100 * min(rels):+.2f} % to {100 * max(rels):+.2f} %")
    for key in ("part_over_surface", "geometry", "engines"):
        z = [r[key] / r[key + "_se"] for r in rows.values() if r.get(key + "_se")]
        if z:
            print(f"  {key}: paired z from {min(z):+.1f} to {max(z):+.1f}; |z| > 3 on "
                  f"{sum(abs(v) > 3 for v in z)} of {len(z)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
