"""`history.csv`: one line per completed generation, appended as it ends.

Columns: ``generation, best, mean, std, evaluations, seconds``; generation 0
is the initial population.  `seconds` is the run's wall time so far,
including earlier sessions of a resumed run.
"""

from __future__ import annotations

import os
from pathlib import Path

from pipeline.atomic import write_text

NAME = "history.csv"
HEADER = "generation,best,mean,std,evaluations,seconds"


def start(path: str | Path) -> None:
    """(Re)write the file with only the header."""
    write_text(path, HEADER + "\n")


def append(path: str | Path, record, seconds: float) -> None:
    """Append one generation's line and flush it to disk."""
    line = (f"{record.generation},{record.best:.10g},{record.mean:.10g},{record.std:.10g},"
            f"{record.evaluations},{seconds:.3f}\n")
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(line)
        fh.flush()
        os.fsync(fh.fileno())


def truncate(path: str | Path, last_generation: int) -> None:
    """Keep the header and the lines up to `last_generation` (used on resume)."""
    path = Path(path)
    lines = path.read_text(encoding="utf-8").splitlines() if path.exists() else []
    keep = [HEADER]
    for line in lines[1:]:
        head = line.split(",", 1)[0]
        if head.isdigit() and int(head) <= last_generation and line.count(",") == 5:
            keep.append(line)
    write_text(path, "\n".join(keep) + "\n")


def read(path: str | Path) -> list[dict]:
    """The lines as dicts of floats (generation and evaluations as ints)."""
    rows = []
    for line in Path(path).read_text(encoding="utf-8").splitlines()[1:]:
        g, best, mean, std, ev, sec = line.split(",")
        rows.append({"generation": int(g), "best": float(best), "mean": float(mean),
                     "std": float(std), "evaluations": int(ev), "seconds": float(sec)})
    return rows
