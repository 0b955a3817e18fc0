"""`pipeline optimize` with every default on zoo designs, one JSON line per design.

    python benchmarks/zoo_runs.py --seeds 1,2,11 --families parallel-wall --perfect --out DIR
    python benchmarks/zoo_runs.py --seeds 11 --families parallel-window --out DIR --code /path/to/old/checkout

Each design is written out as a design file holding only its physics
(`design_zoo._toml`), as a user would, and optimised by a fresh process
(`python -m pipeline optimize FILE --out DIR/NAME --quiet`).  Each line
gives the result's efficiency on its run's 200,000 re-trace photons (the
same photons for every run of a design: the re-trace seed comes from the
run's seed), how many coarse runs ended dominated, the final race's winner
and the seconds.  `--code` runs another checkout's `pipeline` (its root on
PYTHONPATH, and the working folder, since `python -m` looks there first) on
the same designs: how docs/optimizer.md compares two versions of the
optimiser ("Dominated coarse runs", "Scan cells in the final race").
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from design_zoo import FAMILIES, _toml, generate_zoo  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def run_one(name: str, toml: Path, out: Path, code: str | None) -> dict:
    env = dict(os.environ)
    if code:
        code = str(Path(code).resolve())
        env["PYTHONPATH"] = code
    t0 = time.time()
    # `python -m` puts its working folder ahead of PYTHONPATH: run in the code's own root, or a
    # call from this checkout's root would run this checkout whatever `--code` says
    proc = subprocess.run([sys.executable, "-m", "pipeline", "optimize", str(toml.resolve()), "--out",
                           str((out / name).resolve()), "--quiet"], capture_output=True, text=True, env=env,
                          cwd=code or str(ROOT))
    row = {"name": name, "rc": proc.returncode, "s": round(time.time() - t0, 1)}
    if proc.returncode == 0:
        summary = json.loads((out / name / "surface.json").read_text(encoding="utf-8"))
        log = summary["made_by"]["log"]
        row["eff"] = summary["efficiency"]
        row["dominated"] = sum(1 for e in log if e.get("ended") == "dominated")
        row["winner"] = [e["winner"] for e in log if e.get("phase") == "final"][-1]
    else:
        row["error"] = proc.stderr.strip().splitlines()[-1:] or [""]
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", required=True, help="zoo seeds, comma-separated")
    ap.add_argument("--families", default=",".join(FAMILIES), help="zoo families, comma-separated")
    ap.add_argument("--perfect", action="store_true", help="every reflectivity 1 (the paper's mirrors)")
    ap.add_argument("--out", required=True, help="folder for the design files and runs")
    ap.add_argument("--code", default=None, help="another checkout's root to run instead of this one")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    families = args.families.split(",")
    for seed in (int(s) for s in args.seeds.split(",")):
        zoo = generate_zoo(seed, perfect=args.perfect)
        for family in families:
            tables = [t for f, t in zoo if f == family]
            for k, table in enumerate(tables):
                name = f"s{seed}{'p' if args.perfect else 'r'}-{family}-{k}"
                toml = out / f"{name}.toml"
                toml.write_text(_toml(table), encoding="utf-8")
                print(json.dumps(run_one(name, toml, out, args.code)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
