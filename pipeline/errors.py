"""The project's own error types.

The CLI turns every `PipelineError` into one line on stderr and exit code 2
(bad input) or 1 (a check failed); library code never calls `sys.exit`.
"""

from __future__ import annotations


class PipelineError(Exception):
    """Base class of every error the CLI reports as one line."""

    exit_code = 2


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

    exit_code = 1
