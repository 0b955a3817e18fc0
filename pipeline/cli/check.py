"""`pipeline check [DIR]`: regression checks on the committed designs (default designs/).

Exit 0 when every design with a reference passes, 1 when any fails (each
failure named with its numbers), 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("folder", nargs="?", default="designs", metavar="DIR",
                   help="folder of designs NAME.toml with references NAME/ (default designs)")
    p.add_argument("--adopt", nargs=2, metavar=("DESIGN", "SURFACE"),
                   help="make SURFACE (surface.npz) the reference of DESIGN: trace it and write "
                        "NAME/surface.npz and NAME/expected.json beside the design, then stop")
    p.add_argument("--note", default="", help="with --adopt: where the reference came from")


def run(args) -> int:
    from pipeline.regression import adopt_reference, check_all

    if args.adopt:
        design, surface = args.adopt
        e = adopt_reference(design, surface, note=args.note)
        print(f"{design}: reference {e['efficiency']:.4f} +- {e['stderr']:.4f} "
              f"({e['photons']} photons, seed {e['seed']})")
        return 0

    results = check_all(args.folder)
    failed = 0
    for r in results:
        n = r.numbers
        if r.status == "no reference":
            print(f"{r.design:24s} no reference (design file valid)")
            continue
        line = (f"{r.design:24s} {r.status.upper():4s} efficiency {n['efficiency']:.4f} +- {n['stderr']:.4f} "
                f"(expected {n['expected']:.4f}, floor {n['floor']:.4f})")
        if n.get("part_efficiency") is not None:
            line += f"; exported part {n['part_efficiency']:.4f} +- {n['part_stderr']:.4f}"
        print(line)
        for f in r.failures:
            failed += 1
            print(f"pipeline check: {r.design}: {f}", file=sys.stderr)
    if failed:
        print(f"pipeline check: {sum(not r.passed for r in results)} of {len(results)} designs failed",
              file=sys.stderr)
        return 1
    return 0
