"""A rich progress bar for long traces (on stderr, only when it is a terminal)."""

from __future__ import annotations

import contextlib
import time


@contextlib.contextmanager
def trace_progress(photons: int, label: str, batch: int):
    """Yield a tracer's `progress` callback drawing a bar, or None for a short trace.

    The bar appears only when the trace spans more than one batch (so there
    is something to show) and stderr is a terminal (logs stay clean), and it
    disappears when the trace ends.
    """
    from rich.console import Console

    console = Console(stderr=True)
    if photons <= batch or not console.is_terminal:
        yield None
        return
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                               TimeRemainingColumn)

    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("photons, {task.fields[rate]}"), TimeElapsedColumn(), TextColumn("ETA"),
                  TimeRemainingColumn(), console=console, transient=True) as bar:
        task = bar.add_task(label, total=photons, rate="-")
        start = time.perf_counter()

        def on_batch(done: int) -> None:
            rate = done / max(time.perf_counter() - start, 1e-9)
            bar.update(task, completed=done, rate=f"{rate:,.0f} photons/s")

        yield on_batch
