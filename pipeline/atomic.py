"""Atomic file writes: write to a temporary name beside the target, then rename.

A reader (or a crash) never sees a half-written output file.  A write the
machine refuses (disk full, no permission, a read-only file system) raises
`MachineError` naming the target and the cause, after removing the
temporary: the old target, if any, is left as it was.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator

from pipeline.errors import MachineError, is_machine_error, os_cause


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


#: The temporaries `atomic_path` makes: ``.{stem}.{8 random}.tmp{suffix}``.
_TEMPORARY = re.compile(r"^\.(?P<stem>.+)\.[A-Za-z0-9_]{8}\.tmp(?P<suffix>.*)$")


def target_of(path: str | Path) -> Path:
    """The target an `atomic_path` temporary stands for (the path itself when it is not one)."""
    path = Path(path)
    m = _TEMPORARY.match(path.name)
    return path.with_name(m["stem"] + m["suffix"]) if m else path


def remove_temporaries(folder: str | Path) -> list[Path]:
    """Delete the `atomic_path` temporaries in folder (what a killed writer leaves: SIGKILL
    runs no cleanup); return them. Their targets are untouched: each is whole or absent."""
    folder = Path(folder)
    stale = [p for p in folder.iterdir() if p.is_file() and _TEMPORARY.match(p.name)] if folder.is_dir() else []
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


@contextlib.contextmanager
def atomic_path(target: str | Path) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it over target on success.

    The temporary keeps the target's suffix so that writers which pick the format
    from the name (trimesh, numpy) still work.  On error the temporary is removed
    and the target is left as it was.  Creating the folder or the temporary,
    flushing it and renaming it raise `MachineError` (naming the target) when
    the machine refuses; errors raised by the caller's own writing pass through
    unchanged (wrap it in `writing(target)` to name the target).
    """
    target = Path(target)
    with writing(target):
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=f".tmp{target.suffix}",
                                   dir=target.parent)
        # mkstemp makes the file private (0600); an output should have the
        # permissions any new file gets (0666 less the umask), like open() gives.
        os.fchmod(fd, 0o666 & ~_UMASK)
        os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        with writing(target):
            with open(tmp_path, "rb+") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp_path, target)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        raise


@contextlib.contextmanager
def writing(target: str | Path) -> Iterator[None]:
    """Turn a machine's refusal (`is_machine_error`) while writing `target` into a
    `MachineError` naming it.  Other OSErrors pass through unchanged."""
    try:
        yield
    except OSError as exc:
        if not is_machine_error(exc):
            raise
        # the folder that could not be made, or the target (not its temporary)
        name = target_of(exc.filename) if exc.filename else target
        raise MachineError(name, os_cause(exc), errno_=exc.errno) from exc


def write_bytes(target: str | Path, data: bytes) -> None:
    with atomic_path(target) as tmp, writing(target):
        tmp.write_bytes(data)


def write_text(target: str | Path, text: str) -> None:
    with atomic_path(target) as tmp, writing(target):
        tmp.write_text(text, encoding="utf-8")


def write_json(target: str | Path, obj: Any) -> None:
    write_text(target, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def write_with(target: str | Path, writer: Callable[[Path], None]) -> None:
    """Call writer(tmp_path) and rename the result over target."""
    with atomic_path(target) as tmp, writing(target):
        writer(tmp)


def why_write_failed(folder: str | Path, probe_bytes: int = 1 << 20) -> OSError | None:
    """Why a library that reports only "write failed" (OCP's STEP writer) could not write in `folder`.

    Writes (and removes) a probe file of `probe_bytes`; returns the machine's
    refusal (an OSError: no space, no permission, ...) or None when the folder
    takes the probe, i.e. the failure was not the machine's.
    """
    try:
        fd, name = tempfile.mkstemp(prefix=".probe.", dir=folder)
    except OSError as exc:
        return exc if is_machine_error(exc) else None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(b"\0" * probe_bytes)
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as exc:
        return exc if is_machine_error(exc) else None
    finally:
        with contextlib.suppress(OSError):
            os.unlink(name)
    return None
