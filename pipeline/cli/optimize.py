"""`pipeline optimize DESIGN --out DIR`: the GA (or CMA-ES) stage.

Settings come from the design's `[ga]` / `[surface]` sections; the options
below override `[ga]` with the same checks.  Everything is validated before
anything is written to DIR (exit 2 and one line otherwise).
"""

from __future__ import annotations

import argparse


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("design", help="the design file (TOML)")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder to write")
    p.add_argument("--evaluations", type=int, metavar="N",
                   help="override [ga] evaluations: the run's budget of fitness evaluations")
    p.add_argument("--generations", type=int, metavar="G", help="override [ga] generations (ga, cmaes)")
    p.add_argument("--population", type=int, metavar="P", help="override [ga] population (ga, cmaes)")
    p.add_argument("--photons", type=int, metavar="N", help="override [ga] photons per evaluation")
    p.add_argument("--seed", type=int, metavar="S", help="override [ga] seed")
    p.add_argument("--optimizer", choices=("portfolio", "ga", "cmaes"),
                   help="override [ga] optimizer (default portfolio; ga: the paper's operators)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", dest="assign",
                   help="override any [surface] or [ga] setting, e.g. --set surface.basis=legendre "
                        "--set ga.elite_pool=false (TOML values; repeatable)")
    p.add_argument("--resume", action="store_true", help="continue from DIR/checkpoint.npz")
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="local processes for the evaluation (default 1: this process, all cores)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="evaluate on a dask.distributed cluster, e.g. tcp://127.0.0.1:8786")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary line")


def run(args) -> int:
    import sys

    from pipeline.cli import common

    design = common.load_with_overrides(args)

    from pipeline.ga.run import optimize

    kwargs = dict(resume=args.resume, workers=args.workers, scheduler=args.scheduler)
    if args.quiet:
        optimize(design, args.out, **kwargs)
        return 0
    with common.progress(design) as on_generation:
        result = optimize(design, args.out, on_generation=on_generation, **kwargs)
    print(f"{design.name}: efficiency {result.efficiency:.4f} +- {result.stderr:.4f} "
          f"({result.photons} fresh photons), generation {result.generation}, "
          f"{result.evaluations} evaluations -> {args.out}", file=sys.stderr)
    return 0
