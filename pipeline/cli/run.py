"""`pipeline run DESIGN --out DIR`: optimize, shape and verify end to end.

Takes the optimize command's overrides (generations, population, photons,
seed, optimizer, workers, scheduler, resume) and verify's photon count.
Exit 0 when the exported part passes verification, 1 when a check fails.
"""

from __future__ import annotations

import argparse
import sys

from pipeline.cli import common
from pipeline.cli import optimize as optimize_cli


def add_args(p: argparse.ArgumentParser) -> None:
    optimize_cli.add_args(p)
    p.add_argument("--verify-photons", type=int, metavar="N",
                   help="photons for the re-trace of the exported part (default: [verify] photons)")
    p.add_argument("--no-report", action="store_true", help="skip report.md and its figures")


def run(args) -> int:
    from pipeline.errors import CheckFailed, InputError

    design = common.load_with_overrides(args)
    if args.verify_photons is not None and args.verify_photons < 1:
        raise InputError("command line", "--verify-photons", f"must be >= 1, got {args.verify_photons}")

    from pipeline.chain import run_design

    def say(text: str) -> None:
        if not args.quiet:
            print(text, file=sys.stderr)

    kwargs = dict(resume=args.resume, workers=args.workers, scheduler=args.scheduler,
                  verify_photons=args.verify_photons, report=not args.no_report)
    if args.quiet:
        summary = run_design(design, args.out, **kwargs)
    else:
        with common.progress(design) as on_generation:
            summary = run_design(design, args.out, on_generation=on_generation,
                                 on_stage=lambda name: say(f"-- {name}"), **kwargs)
    print(render(summary))
    if not summary.verify_pass:
        raise CheckFailed(f"{summary.out_dir}/verify.json: the exported part failed: "
                          + ", ".join(summary.failures))
    return 0


def _versus(part: dict, claim: dict) -> str:
    """How the exported part compares with the optimiser's claim."""
    if part.get("z") is None or part.get("efficiency") is None or not claim.get("efficiency"):
        return ""
    change = 100.0 * (part["efficiency"] - claim["efficiency"]) / claim["efficiency"]
    return f", {change:+.2f} % ({part['z']:+.1f} sigma) against the optimised surface"


def render(s) -> str:
    """The final summary of a run, for the terminal."""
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
        f"  verification        {'PASS' if s.verify_pass else 'FAIL: ' + ', '.join(s.failures)}",
        f"  files               {', '.join(s.files)}",
        "  seconds             " + ", ".join(f"{k} {v:.1f}" for k, v in s.seconds.items()),
    ]
    return "\n".join(lines)
