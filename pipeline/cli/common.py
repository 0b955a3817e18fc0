"""Pieces shared by the commands that optimise (`optimize`, `run`)."""

from __future__ import annotations

import contextlib
import re


def load_with_overrides(args):
    """The design of `args.design` with the optimize options (`--set`, then the
    named [ga] options) applied, validated; and the command line's other options
    checked the same way for `optimize` and `run`: `--workers`, `--scheduler`,
    `--resume` (a checkpoint must be there), and a grid that fits in memory."""
    from pathlib import Path

    from pipeline import resources
    from pipeline.design import load_design
    from pipeline.errors import InputError
    from pipeline.ga.settings import override, override_sections

    design = load_design(args.design)
    design = override_sections(design, args.assign)
    design = design.replace(ga=override(
        design.ga, source=args.design, generations=args.generations, population=args.population,
        photons=args.photons, seed=args.seed, optimizer=args.optimizer,
        evaluations=getattr(args, "evaluations", None)))
    problem = type(design.surface).validate_against(design.surface, design)
    if problem:  # the optimizer chosen on the command line may not fit the chromosome
        raise InputError(args.design, f"surface.{problem[0]}", problem[1])
    if args.workers < 1:
        raise InputError("command line", "--workers", f"must be >= 1, got {args.workers}")
    if args.scheduler is not None and not re.fullmatch(r"(tcp|tls|inproc|ucx)://\S+", args.scheduler):
        raise InputError("command line", "--scheduler",
                         f"expected an address like tcp://HOST:PORT, got {args.scheduler!r}")
    checkpoint = Path(args.out) / "checkpoint.npz"
    if args.resume and not checkpoint.is_file():
        # the same answer from `optimize --resume` and `run --resume`, before anything is written
        raise InputError(str(checkpoint), None,
                         "no checkpoint to resume from (run without --resume to start at generation 0)")
    resources.check_optimizer(design, args.design)
    return design


@contextlib.contextmanager
def progress(design):
    """A rich progress bar over the generations; yields the optimiser's callback."""
    from rich.console import Console
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)

    console = Console(stderr=True)
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("best {task.fields[best]}"), TimeElapsedColumn(),
                  TextColumn("ETA"), TimeRemainingColumn(), console=console,
                  transient=False) as bar:
        ga = design.ga
        total = (ga.evaluations if ga.optimizer == "portfolio"
                 else ga.population * (ga.generations_to_run() + 1))
        task = bar.add_task(f"{design.name} ({ga.optimizer})", total=total, best="-")

        def on_generation(record, seconds):
            bar.update(task, completed=min(record.evaluations, total), best=f"{record.best:.4f}")

        yield on_generation
