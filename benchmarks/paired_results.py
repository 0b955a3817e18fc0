"""Two zoo runs of the same designs, result against result on the same photons.

`benchmarks/design_zoo.py --methods ours --out DIR` writes each design's run
folder under DIR/SEED/NAME/ours.  Given two such trees (say, one made by the
code before a change and one by the code after), this traces both results of
every design whose surfaces differ on the same `--photons` photons, split
into 100 batches, and prints the ratio and the paired z (the spread of the
batch differences):

    python benchmarks/paired_results.py BEFORE/5 AFTER/5 [--photons 1000000]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.design import design_from_dict  # noqa: E402
from pipeline.trace.kernel import trace_population  # noqa: E402
from pipeline.trace.scene import Scene  # noqa: E402

BATCHES = 100
SEED = 31337


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("before", type=Path, help="a zoo seed's folder (DIR/SEED) from the first run")
    ap.add_argument("after", type=Path, help="the same seed's folder from the second run")
    ap.add_argument("--photons", type=int, default=1_000_000)
    args = ap.parse_args(argv)
    photons = args.photons - args.photons % BATCHES
    for doc in sorted(args.after.glob("zoo-*.json")):
        name = doc.stem
        a, b = args.before / name / "ours" / "surface.npz", args.after / name / "ours" / "surface.npz"
        if not (a.exists() and b.exists()):
            continue
        za, zb = np.load(a), np.load(b)
        if np.array_equal(za["z"], zb["z"]):
            print(f"{name:28s} the same surface")
            continue
        design = design_from_dict(json.loads(doc.read_text())["table"])
        r = trace_population(Scene.from_design(design), za["x"], za["y"], np.stack([za["z"], zb["z"]]),
                             photons, SEED, BATCHES)
        per_batch = r.detected_by_batch / (photons / BATCHES)
        diff = per_batch[1] - per_batch[0]
        z = diff.mean() / (diff.std(ddof=1) / np.sqrt(BATCHES))
        e = r.detected / photons
        print(f"{name:28s} before {e[0]:.5f}  after {e[1]:.5f}  ratio {e[1] / e[0]:.4f}  paired z {z:+.2f}",
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
