"""One verdict rule for `verify`, `run` and `check`.

Every check ends in one of four states:

- ``"pass"`` / ``"fail"``: it ran, and its value met / missed its limit;
- ``"not run"``: it applies, but could not run (no claim to compare with, no
  print copy, no reference), with the reason;
- ``"skipped"``: the user left it out by name (``--skip CHECK``).

The verdict is ``"fail"`` when any check failed, else ``"incomplete"`` when
any check that applies did not run, else ``"pass"``.  Only ``"pass"`` exits
0; ``"fail"`` and ``"incomplete"`` exit 1, each failing or missing check
named.  A check skipped on purpose does not make the verdict incomplete.
"""

from __future__ import annotations

from typing import Iterable, Mapping

from pipeline.errors import EXIT_CHECK, EXIT_OK, InputError

PASS, FAIL, NOT_RUN, SKIPPED = "pass", "fail", "not run", "skipped"
INCOMPLETE = "incomplete"
STATES = (PASS, FAIL, NOT_RUN, SKIPPED)


def state_of(check: Mapping) -> str:
    """The state of one check record (``pass``: True / False / None; ``status`` when set)."""
    status = check.get("status")
    if status in STATES:
        return status
    return {True: PASS, False: FAIL}.get(check.get("pass"), NOT_RUN)


def verdict(states: Iterable[str]) -> str:
    """``"fail"`` if any state fails, else ``"incomplete"`` if any did not run, else ``"pass"``."""
    states = list(states)
    unknown = [s for s in states if s not in STATES]
    if unknown:
        raise ValueError(f"expected check states among {STATES}, got {unknown}")
    if FAIL in states:
        return FAIL
    if NOT_RUN in states:
        return INCOMPLETE
    return PASS


def exit_code(result: str) -> int:
    """0 for a passing verdict, 1 for a failed or incomplete one."""
    return EXIT_OK if result == PASS else EXIT_CHECK


def summarise(checks: Mapping[str, Mapping]) -> dict:
    """The verdict of named check records and the names in each state.

    Returns
    -------
    dict with ``verdict``, ``failures``, ``not_run``, ``skipped`` (names, in order).
    """
    states = {name: state_of(c) for name, c in checks.items()}
    return {"verdict": verdict(states.values()),
            "failures": [n for n, s in states.items() if s == FAIL],
            "not_run": [n for n, s in states.items() if s == NOT_RUN],
            "skipped": [n for n, s in states.items() if s == SKIPPED]}


def check_skips(skips: Iterable[str] | None, known: Iterable[str], source: str = "--skip") -> tuple[str, ...]:
    """The names given to ``--skip``, each one a known check; `InputError` otherwise."""
    known = tuple(known)
    out = []
    for name in skips or ():
        if name not in known:
            raise InputError("command line", source,
                             f"unknown check {name!r} (known: {', '.join(known)})")
        if name not in out:
            out.append(name)
    return tuple(out)


def skipped_record(check: Mapping) -> dict:
    """`check` marked as skipped by the user; what it measured (if anything) is kept for the record."""
    return dict(check) | {"pass": None, "status": SKIPPED, "skipped": "skipped on request (--skip)"}


def describe(summary: Mapping) -> str:
    """One line: ``PASS``, ``FAIL: a, b`` or ``INCOMPLETE: not run: c (--skip c to leave it out)``."""
    result = summary["verdict"]
    parts = []
    if summary.get("failures"):
        parts.append("failed: " + ", ".join(summary["failures"]))
    if summary.get("not_run"):
        parts.append("not run: " + ", ".join(summary["not_run"]))
    if summary.get("skipped"):
        parts.append("skipped on request: " + ", ".join(summary["skipped"]))
    return result.upper() + (f" ({'; '.join(parts)})" if parts else "")
