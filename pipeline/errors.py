"""The project's own error types and the CLI's exit codes.

The CLI turns every `PipelineError` into one line on stderr and its exit
code; library code never calls `sys.exit`.

Exit codes (README, docs/testing.md):

- 0 ``EXIT_OK``: done; for verify, run and check: every check that applies
  ran and passed (or was skipped by name with ``--skip``).
- 1 ``EXIT_CHECK``: a check failed, or the verdict is incomplete (a check
  that applies could not run); each one named.
- 2 ``EXIT_INPUT``: bad input or usage: one line naming the file, the key and
  what is wrong; nothing written.
- 3 ``EXIT_MACHINE``: the machine could not do it: the disk is full, no
  permission to write, out of memory, or a size that cannot fit in this
  machine's memory (refused up front).  One line naming the file and the
  cause; nothing half-written.
- 4 ``EXIT_BROKEN``: the installation is broken: a command's module does not
  load.
- 130 ``EXIT_INTERRUPTED``: interrupted (Ctrl-C).
"""

from __future__ import annotations

import errno
import os

EXIT_OK = 0
EXIT_CHECK = 1
EXIT_INPUT = 2
EXIT_MACHINE = 3
EXIT_BROKEN = 4
EXIT_INTERRUPTED = 130


class PipelineError(Exception):
    """Base class of every error the CLI reports as one line."""

    exit_code = EXIT_INPUT


class InputError(PipelineError):
    """Bad user input: a file, a key or a value.  Exit code 2.

    Parameters
    ----------
    source : str
        The file (or command-line option) the problem is in.
    key : str or None
        The dotted key inside the file, e.g. ``sensor.center``; None when the
        whole file is the problem (missing, not TOML, not an npz, ...).
    problem : str
        What is wrong, in a few words.
    """

    def __init__(self, source: str, key: str | None, problem: str):
        self.source = str(source)
        self.key = key
        self.problem = problem
        super().__init__(self.line())

    def line(self) -> str:
        if self.key:
            return f"{self.source}: {self.key}: {self.problem}"
        return f"{self.source}: {self.problem}"


class DesignError(InputError):
    """A design file that breaks the contract in DESIGN.md."""


class CheckFailed(PipelineError):
    """A verification or regression check failed.  Exit code 1."""

    exit_code = EXIT_CHECK


#: What each errno means to a user, said once.
_CAUSES = {
    errno.ENOSPC: "no space left on the device (the disk is full)",
    errno.EDQUOT: "disk quota exceeded",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.EROFS: "read-only file system",
    errno.EFBIG: "file too large (the file-size limit, ulimit -f)",
    errno.EIO: "input/output error (the device failed)",
    errno.ENOMEM: "out of memory",
    errno.EMFILE: "too many open files",
    errno.ENFILE: "too many open files on the system",
}


def is_machine_error(exc: OSError) -> bool:
    """True for the refusals of the machine (no space, no permission, no memory, ...),
    False for a path that does not exist or is of the wrong kind (the user's input)."""
    return exc.errno in _CAUSES


def os_cause(exc: OSError) -> str:
    """A user's words for an OSError's cause: 'no space left on the device (the disk is full)'."""
    if exc.errno in _CAUSES:
        return _CAUSES[exc.errno]
    if exc.errno:
        return os.strerror(exc.errno).lower()
    return str(exc) or type(exc).__name__


class MachineError(PipelineError):
    """The machine could not do what was asked: disk full, no permission, out of memory.  Exit code 3.

    Parameters
    ----------
    source : str
        The file (or folder) being written or the input being processed.
    cause : str
        What went wrong, in a user's words (see `os_cause`).
    hint : str, optional
        What to do about it.
    """

    exit_code = EXIT_MACHINE

    def __init__(self, source, cause: str, hint: str = "", errno_: int | None = None):
        self.source = str(source)
        self.cause = cause
        self.hint = hint
        self.errno = errno_
        super().__init__(self.line())

    @classmethod
    def from_os_error(cls, exc: OSError, source=None, hint: str = "") -> "MachineError":
        """Name `exc.filename` (else `source`) and the cause of `exc`."""
        name = exc.filename if exc.filename else source
        return cls(name if name is not None else "(unknown file)", os_cause(exc), hint, exc.errno)

    @property
    def no_space(self) -> bool:
        """The disk (or the file-size limit, or the quota) is full."""
        return self.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)

    @property
    def no_permission(self) -> bool:
        return self.errno in (errno.EACCES, errno.EPERM, errno.EROFS)

    def line(self) -> str:
        text = f"{self.source}: {self.cause}"
        return f"{text}; {self.hint}" if self.hint else text

    def __str__(self) -> str:
        return self.line()


class ResourceError(MachineError):
    """A size that cannot fit on this machine, refused before any work starts.  Exit code 3."""
