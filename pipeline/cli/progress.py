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
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    total = f"{photons / 1e6:.3g} M"
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(bar_width=20),
                  TextColumn("{task.fields[count]} photons, {task.fields[rate]}"), TimeElapsedColumn(),
                  TextColumn("ETA"), TimeRemainingColumn(), console=console, transient=True) as bar:
        task = bar.add_task(label, total=photons, count=f"0 / {total}", rate="- M/s")
        start = time.perf_counter()

        def on_batch(done: int) -> None:
            rate = done / max(time.perf_counter() - start, 1e-9)
            bar.update(task, completed=done, count=f"{done / 1e6:.3g} / {total}", rate=f"{rate / 1e6:.2f} M/s")

        yield on_batch
