"""`pipeline check [DIR]`: regression checks on the committed designs.

For every design DIR/NAME.toml (default: the repository's designs/, found
from any working folder): "trace" re-traces the reference surface
DIR/NAME/surface.npz with the photons of DIR/NAME/expected.json and counts
detections, two-sided; "part" shapes and verifies it again; "optimizer" runs
a few generations of the optimiser and compares the history with
DIR/NAME/optimizer.json.  docs/pipeline.md has the details.

Exit 0 only when every check of every design ran and passed; 1 when one
failed or could not run (no reference: "incomplete"; --skip CHECK leaves
a check out on purpose); 2 when a design or a reference is bad input.
Adopting references: --adopt DESIGN SURFACE, --adopt-optimizer DESIGN...
"""

from __future__ import annotations

import argparse
import sys

from pipeline.regression import CHECKS


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("folder", nargs="?", default=None, metavar="DIR",
                   help="folder of designs NAME.toml with references NAME/ (default: the repository's designs/)")
    p.add_argument("--skip", action="append", default=[], metavar="CHECK",
                   help="leave this check out on purpose (repeatable): " + ", ".join(CHECKS))
    p.add_argument("--adopt", nargs=2, metavar=("DESIGN", "SURFACE"),
                   help="make SURFACE (a surface.npz) the reference of DESIGN: trace it, shape and verify "
                        "its part, write NAME/surface.npz and NAME/expected.json beside the design, then stop")
    p.add_argument("--adopt-optimizer", nargs="+", metavar="DESIGN",
                   help="run the short optimiser on each DESIGN and write NAME/optimizer.json beside it "
                        "(after the optimiser changed on purpose), then stop")
    p.add_argument("--note", default="", help="with --adopt / --adopt-optimizer: where the reference came from")


def run(args) -> int:
    from pipeline.verdict import check_skips, describe, exit_code, verdict

    if args.adopt:
        from pipeline.regression import adopt_reference

        design, surface = args.adopt
        e = adopt_reference(design, surface, note=args.note)
        p = e["part"]
        print(f"{design}: reference {e['detected']} of {e['photons']} detected ({e['efficiency']:.5f}, seed "
              f"{e['seed']}, allowed +-{e['tolerance_photons']}); part {p['detected']} of {p['photons']} "
              f"({p['efficiency']:.5f}, allowed +-{p['tolerance_photons']})")
        return 0
    if args.adopt_optimizer:
        from pipeline.regression_optimizer import adopt_optimizer

        for design in args.adopt_optimizer:
            doc = adopt_optimizer(design, note=args.note)
            print(f"{design}: optimizer reference, {len(doc['history'])} history lines, "
                  f"efficiency {doc['result']['efficiency']:.5f}")
        return 0

    from pipeline.regression import check_all

    skip = check_skips(args.skip, CHECKS)
    results = check_all(args.folder, skip)
    for r in results:
        for name, c in r.checks.items():
            state = c["status"].upper()
            print(f"{r.design:22s} {name:9s} {state:8s} {c['message']}")
    states = [c["status"] for r in results for c in r.checks.values()]
    summary = {"verdict": verdict(states),
               "failures": [f"{r.design}/{n}" for r in results for n, c in r.checks.items() if c["status"] == "fail"],
               "not_run": [f"{r.design}/{n}" for r in results for n, c in r.checks.items()
                           if c["status"] == "not run"],
               "skipped": sorted(skip)}
    line = f"pipeline check: {describe(summary)}: {len(results)} designs, {len(states)} checks"
    print(line, file=sys.stderr if summary["verdict"] != "pass" else sys.stdout)
    return exit_code(summary["verdict"])
