"""`pipeline verify DESIGN --mesh M [--photons N] [--seed S] [--out DIR] [--json]`.

Re-traces the exported part (STL, 3MF, ... or STEP) with the mesh engine
(or Geant4, `--engine geant4`: the trap.gdml next to the part),
compares it with the optimiser's claim (surface.json / geometry.json next to
the mesh, or --claim), runs the printability checks and writes verify.json
next to the mesh (or under --out).

Exit 0 only when every check ran and passed; 1 when one failed or could not
run (verdict "incomplete": no claim, no print copy; each named on stderr;
--skip CHECK leaves a check out on purpose); 2 on bad input (nothing written).
"""

from __future__ import annotations

import argparse
import json
import sys

from pipeline.verify.report_json import CHECKS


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
    p.add_argument("--skip", action="append", default=[], metavar="CHECK",
                   help="leave this check out on purpose (repeatable): " + ", ".join(CHECKS))
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")


def run(args) -> int:
    from pipeline.cli.progress import trace_progress
    from pipeline.design import load_design
    from pipeline.trace.mesh import BATCH
    from pipeline.verdict import check_skips, exit_code
    from pipeline.verify.report_json import failure_lines, summary
    from pipeline.verify.stage import verify

    skip = check_skips(args.skip, CHECKS)
    design = load_design(args.design)
    if args.engine == "geant4":   # Geant4 traces in its worker processes: no progress bar
        doc = verify(design, args.mesh, args.photons, args.seed, claim=args.claim, out_dir=args.out,
                     engine="geant4", skip=skip)
    else:
        photons = args.photons if args.photons is not None else design.verify.photons
        with trace_progress(photons, f"{design.name} (verify, mesh)", BATCH) as progress:
            doc = verify(design, args.mesh, args.photons, args.seed, claim=args.claim, out_dir=args.out,
                         progress=progress, skip=skip)
    if args.json:
        print(json.dumps(doc))
    else:
        print(summary(doc))
    for line in failure_lines(doc):
        print(f"pipeline verify: {line}", file=sys.stderr)
    return exit_code(doc["verdict"])
