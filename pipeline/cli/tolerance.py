"""`pipeline tolerance DESIGN --mesh PART [--photons N] [--samples N] [--seed S] [--out DIR] [--json]`.

Traces the exported part (STL, 3MF, ... or STEP) as printed and mounted
within the design's `[tolerance]` (or its defaults): each tolerance alone
(z offset, tilts, warp, layer terraces, the reflector's finish) and random
parts with every tolerance at once, all on the photons of the nominal part
(paired).  Writes tolerance.json next to the mesh (or under --out).  Exit 0
when done (and, when `[tolerance]` sets `min_efficiency` or `max_loss`, the
check passed); 1 when that check failed (each failing case named on
stderr); 2 on bad input.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("design", help="the design file (TOML)")
    p.add_argument("--mesh", required=True, metavar="FILE",
                   help="the exported part in the box frame: reflector.stl (or .3mf) or reflector.step")
    p.add_argument("--photons", type=int, metavar="N", help="photons per case (default: [tolerance] photons)")
    p.add_argument("--samples", type=int, metavar="N",
                   help="random parts with every tolerance at once (default: [tolerance] samples)")
    p.add_argument("--seed", type=int, metavar="S", help="seed of the photons and parts (default: [tolerance] seed)")
    p.add_argument("--out", metavar="DIR", help="write tolerance.json here (default: next to the mesh)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")


@contextlib.contextmanager
def _bar(label: str):
    """A rich progress bar over the traced parts (stderr, when a terminal), else None."""
    from rich.console import Console

    console = Console(stderr=True)
    if not console.is_terminal:
        yield None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("[bold]{task.description}"), BarColumn(bar_width=20), MofNCompleteColumn(),
                  TextColumn("parts"), TimeElapsedColumn(), console=console, transient=True) as bar:
        task = bar.add_task(label, total=None)

        def on_part(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        yield on_part


def run(args) -> int:
    from pipeline.design import load_design
    from pipeline.tolerance.analysis import summary_lines
    from pipeline.tolerance.stage import tolerance

    design = load_design(args.design)
    with _bar(f"{design.name} (tolerance, mesh)") as progress:
        doc = tolerance(design, args.mesh, args.photons, args.samples, args.seed, out_dir=args.out,
                        progress=progress)
    verdict = doc.get("check")
    if args.json:
        print(json.dumps(doc))
    else:
        print(f"{design.name}: tolerance of {doc['mesh']} ({doc['format']}, {doc['nominal']['triangles']} "
              "triangles)")
        print("\n".join(summary_lines(doc)))
        if verdict is not None:
            print("  PASS" if verdict["pass"] else f"  FAIL: {verdict['note']}")
    if verdict is not None and not verdict["pass"]:
        for f in verdict["failing"]:
            loss = f" (loss {100 * f['loss']:.1f} %)" if f.get("loss") is not None else ""
            print(f"pipeline tolerance: FAILED {f['case']}: efficiency {f['efficiency']:.4f} +- "
                  f"{f['stderr']:.4f}{loss} -- {verdict['rule']}", file=sys.stderr)
        return 1
    return 0
