"""`pipeline run DESIGN --out DIR`: optimize, shape and verify end to end.

Writes into DIR: surface.npz, surface.json, history.csv, checkpoint.npz
(optimize), reflector.stl/.3mf/.step, reflector-print.stl, geometry.json
(shape), verify.json (verify), report.md and its PNGs (report), design.toml
and run.json (the summary).  Takes the optimize command's overrides and
verify's photon count and --skip.

Exit 0 only when every verification check ran and passed; 1 when one failed
or could not run (each named; --skip CHECK leaves one out on purpose); 2 on
bad input, including --resume without a checkpoint in DIR (nothing written).
"""

from __future__ import annotations

import argparse
import sys

from pipeline.cli import common
from pipeline.cli import optimize as optimize_cli
from pipeline.verify.report_json import CHECKS


def add_args(p: argparse.ArgumentParser) -> None:
    optimize_cli.add_args(p)
    p.add_argument("--verify-photons", type=int, metavar="N",
                   help="photons for the re-trace of the exported part (default: [verify] photons)")
    p.add_argument("--no-report", action="store_true", help="skip report.md and its figures")
    p.add_argument("--skip", action="append", default=[], metavar="CHECK",
                   help="leave this verification check out on purpose (repeatable): " + ", ".join(CHECKS))


def run(args) -> int:
    from pipeline.errors import InputError
    from pipeline.verdict import check_skips, describe, exit_code

    skip = check_skips(args.skip, CHECKS)
    design = common.load_with_overrides(args)
    if args.verify_photons is not None and args.verify_photons < 1:
        raise InputError("command line", "--verify-photons", f"must be >= 1, got {args.verify_photons}")
    from pipeline.resources import check_trace

    if args.verify_photons is None:
        check_trace("mesh", design.verify.photons, source=args.design, key="verify.photons")
    else:
        check_trace("mesh", args.verify_photons, key="--verify-photons")

    from pipeline.chain import run_design

    def say(text: str) -> None:
        if not args.quiet:
            print(text, file=sys.stderr)

    kwargs = dict(resume=args.resume, workers=args.workers, scheduler=args.scheduler,
                  verify_photons=args.verify_photons, report=not args.no_report, skip=skip)
    if args.quiet:
        summary = run_design(design, args.out, **kwargs)
    else:
        with common.progress(design) as on_generation:
            summary = run_design(design, args.out, on_generation=on_generation,
                                 on_stage=lambda name: say(f"-- {name}"), **kwargs)
    print(render(summary))
    if summary.verdict != "pass":
        print(f"pipeline run: {summary.out_dir}/verify.json: {describe(summary.to_dict())}",
              file=sys.stderr)
    return exit_code(summary.verdict)


def _versus(part: dict, claim: dict) -> str:
    """How the exported part compares with the optimiser's claim."""
    if part.get("z") is None or part.get("efficiency") is None or not claim.get("efficiency"):
        return ""
    change = 100.0 * (part["efficiency"] - claim["efficiency"]) / claim["efficiency"]
    return f", {change:+.2f} % ({part['z']:+.1f} sigma) against the optimised surface"


def render(s) -> str:
    """The final summary of a run, for the terminal."""
    from pipeline.verdict import describe

    def eff(d):
        if d.get("efficiency") is None:
            return "n/a"
        return f"{d['efficiency']:.4f} +- {d['stderr']:.4f} ({d['photons']} photons)"

    o = s.optimised
    lines = [
        f"{s.design} -> {s.out_dir}",
        f"  initial best        {s.initial_best:.4f} (on the re-trace's fresh photons)" if s.initial_best is not None
        else "  initial best        n/a",
        f"  optimised surface   {eff(o)}, generation {o['generation']}, {o['evaluations']} evaluations",
        f"  exported part       {eff(s.exported)}" + _versus(s.exported, o),
        f"  verification        {describe(s.to_dict())}",
        f"  files               {', '.join(s.files)}",
        "  seconds             " + ", ".join(f"{k} {v:.1f}" for k, v in s.seconds.items()),
    ]
    return "\n".join(lines)
