"""Does the part catch the light its surface caught?  Every zoo design, shaped, verified, re-traced.

    python benchmarks/part_fidelity.py [--zoo exports/zoo/2] [--photons 400000] [--seed 11]
        [--designs NAME,...] [--out /tmp/part_fidelity]

For each design folder of a `benchmarks/design_zoo.py` run (NAME/design.toml
and the default optimiser's NAME/ours/surface.npz), as a user runs them:
`pipeline shape` into OUT/NAME, `pipeline verify` of its STL, then
`pipeline trace` of the optimised surface (the kernel) and of the part's STL
(the mesh engine) on the same photons (`--seed`), so the difference is the
part's, not the photons' (docs/geometry.md, "An already buildable surface
is fitted").  Prints one line per design and a summary; writes
OUT/part_fidelity.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _pipeline(args: list[str]) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True, env=env)


def _efficiency(args: list[str], photons: int, seed: int) -> float | None:
    r = _pipeline(["trace", *args, "--photons", str(photons), "--seed", str(seed), "--json"])
    return json.loads(r.stdout)["efficiency"] if r.returncode == 0 else None


def one_design(folder: Path, out: Path, photons: int, seed: int) -> dict:
    toml, surface = str(folder / "design.toml"), str(folder / "ours" / "surface.npz")
    shaped = _pipeline(["shape", toml, "--surface", surface, "--out", str(out)])
    row: dict = {"shape_exit": shaped.returncode}
    if shaped.returncode:
        row["error"] = (shaped.stderr or shaped.stdout).strip().splitlines()[-1:]
        return row
    verified = _pipeline(["verify", toml, "--mesh", str(out / "reflector.stl"), "--json"])
    row["verify_exit"] = verified.returncode
    if verified.stdout.strip().startswith("{"):
        row["verify_failures"] = json.loads(verified.stdout).get("failures")
    smoothing = json.loads((out / "geometry.json").read_text())["smoothing"]
    row |= {"exact": smoothing.get("exact"), "departure_max_mm": smoothing["departure_max_mm"],
            "surface": _efficiency([toml, "--surface", surface], photons, seed),
            "part": _efficiency([toml, "--mesh", str(out / "reflector.stl")], photons, seed)}
    if row["surface"] and row["part"]:
        row["part_over_surface"] = row["part"] / row["surface"] - 1.0
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--zoo", default=str(ROOT / "exports" / "zoo" / "2"), help="a design_zoo seed folder")
    ap.add_argument("--photons", type=int, default=400_000)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--designs", default="", help="comma-separated names (default: every design)")
    ap.add_argument("--out", default="/tmp/part_fidelity")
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
        rows[name] = row = one_design(zoo / name, out / name, args.photons, args.seed)
        rel = row.get("part_over_surface")
        print(f"{name:28s} shape {row['shape_exit']} verify {row.get('verify_exit', '-')} "
              f"surface {row.get('surface') or 0:.4f} part {row.get('part') or 0:.4f} "
              f"part/surface-1 {'-' if rel is None else f'{100 * rel:+.2f} %'}"
              f"{'  ' + row['error'][0] if row.get('error') else ''}", flush=True)
    (out / "part_fidelity.json").write_text(json.dumps(rows, indent=1))
    rels = [r["part_over_surface"] for r in rows.values() if "part_over_surface" in r]
    ok = sum(r["shape_exit"] == 0 and r.get("verify_exit") == 0 for r in rows.values())
    if rels:
        print(f"{len(rows)} designs: shape and verify exit 0 on {ok}; part/surface - 1 from "
              f"{100 * min(rels):+.2f} % to {100 * max(rels):+.2f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
