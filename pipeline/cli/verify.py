"""`pipeline verify DESIGN --mesh M [--photons N] [--seed S] [--out DIR] [--json]`.

Re-traces the exported part (STL, 3MF, ... or STEP) with the mesh engine
(or Geant4, `--engine geant4`: the trap.gdml next to the part),
compares it with the claim next to it, runs the printability checks and
writes verify.json next to the mesh (or under --out).  Exit 0 when every
check passes, 1 when one fails (each named on stderr), 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("design", help="the design file (TOML)")
    p.add_argument("--mesh", required=True, metavar="FILE",
                   help="the exported part in the box frame: reflector.stl (or .3mf) or reflector.step")
    p.add_argument("--photons", type=int, metavar="N", help="re-trace photons (default: [verify] photons)")
    p.add_argument("--seed", type=int, metavar="S", help="re-trace seed (default: [verify] seed)")
    p.add_argument("--claim", metavar="JSON",
                   help="surface.json or geometry.json with the claim (default: the ones next to the mesh)")
    p.add_argument("--engine", choices=("mesh", "geant4"), default="mesh",
                   help="re-trace with the mesh engine (Embree, default) or Geant4 (needs the geant4 extra)")
    p.add_argument("--out", metavar="DIR", help="write verify.json here (default: next to the mesh)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")


def run(args) -> int:
    from pipeline.cli.progress import trace_progress
    from pipeline.design import load_design
    from pipeline.trace.mesh import BATCH
    from pipeline.verify.report_json import failure_lines, summary
    from pipeline.verify.stage import verify

    design = load_design(args.design)
    if args.engine == "geant4":   # Geant4 traces in its worker processes: no progress bar
        doc = verify(design, args.mesh, args.photons, args.seed, claim=args.claim, out_dir=args.out,
                     engine="geant4")
    else:
        photons = args.photons if args.photons is not None else design.verify.photons
        with trace_progress(photons, f"{design.name} (verify, mesh)", BATCH) as progress:
            doc = verify(design, args.mesh, args.photons, args.seed, claim=args.claim, out_dir=args.out,
                         progress=progress)
    if args.json:
        print(json.dumps(doc))
    else:
        print(summary(doc))
    for line in failure_lines(doc):
        print(f"pipeline verify: {line}", file=sys.stderr)
    for name in doc.get("not_run", []):   # issue 12: a check asked for that did not run fails the verdict
        print(f"pipeline verify: NOT RUN {name}: {doc['checks'][name].get('skipped', '')}", file=sys.stderr)
    return 0 if doc["pass"] else 1
