"""Typed, validated sections of a design file.

Each stage declares its section as a frozen dataclass whose fields use
`setting(default, check, doc)`.  `parse_section` turns a TOML table into that
dataclass, refusing unknown keys (typos), wrong types and out-of-range values
with a `DesignError` naming the file and the dotted key.

Supported field types: ``float``, ``int``, ``bool``, ``str``,
``tuple[float, ...]`` / ``tuple[int, ...]`` (TOML arrays) and
``tuple[tuple[float, ...], ...]`` (a TOML array of arrays: a table of rows).
Floats must be finite unless the field is declared with ``allow_inf=True``
(TOML spells infinity ``inf``).  A check is a callable returning None when
the value is fine, or the problem as text.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any, Callable

from pipeline.errors import DesignError

Check = Callable[[Any], "str | None"]
REQUIRED = dataclasses.MISSING


def setting(default: Any = REQUIRED, check: Check | None = None, doc: str = "",
            allow_inf: bool = False) -> Any:
    """A dataclass field with a validity check and a one-line doc.

    ``allow_inf``: a float field that may be ``inf`` (e.g. an attenuation
    length: infinite means no absorption).
    """
    meta = {"check": check, "doc": doc, "allow_inf": allow_inf}
    if default is REQUIRED:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


# ---- reusable checks -------------------------------------------------------

def positive(v) -> str | None:
    return None if v > 0 else f"must be > 0, got {v}"


def non_negative(v) -> str | None:
    return None if v >= 0 else f"must be >= 0, got {v}"


def at_least(lo) -> Check:
    return lambda v: None if v >= lo else f"must be >= {lo}, got {v}"


def in_range(lo, hi, *, open_lo: bool = False) -> Check:
    def check(v):
        ok = (v > lo if open_lo else v >= lo) and v <= hi
        lo_s = "(" if open_lo else "["
        return None if ok else f"must be in {lo_s}{lo}, {hi}], got {v}"
    return check


def one_of(*choices: str) -> Check:
    def check(v):
        if v in choices:
            return None
        return "must be one of " + ", ".join(f'"{c}"' for c in choices) + f', got "{v}"'
    return check


def length(n: int, inner: Check | None = None) -> Check:
    def check(v):
        if len(v) != n:
            return f"must be a list of {n} numbers, got {len(v)}"
        if inner is not None:
            for item in v:
                problem = inner(item)
                if problem:
                    return problem
        return None
    return check


def each(inner: Check) -> Check:
    def check(v):
        for item in v:
            problem = inner(item)
            if problem:
                return problem
        return None
    return check


# ---- parsing -----------------------------------------------------------------

def _type_name(t) -> str:
    origin = typing.get_origin(t)
    if origin is tuple:
        inner = typing.get_args(t)[0]
        if typing.get_origin(inner) is tuple:
            return f"a list of lists of {_type_name(typing.get_args(inner)[0])}s"
        return f"a list of {_type_name(inner)}s"
    return {float: "number", int: "integer", bool: "true/false", str: "string"}.get(t, str(t))


def _coerce(value: Any, t, allow_inf: bool = False) -> Any:
    """Return value converted to type t, or raise TypeError."""
    origin = typing.get_origin(t)
    if origin is tuple:
        if not isinstance(value, list):
            raise TypeError
        inner = typing.get_args(t)[0]
        return tuple(_coerce(v, inner, allow_inf) for v in value)
    if t is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError
        value = float(value)
        if math.isnan(value) or (math.isinf(value) and not allow_inf):
            raise TypeError
        return value
    if t is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise TypeError
        return value
    if t is bool:
        if not isinstance(value, bool):
            raise TypeError
        return value
    if t is str:
        if not isinstance(value, str):
            raise TypeError
        return value
    raise TypeError


def parse_section(table: Any, cls: type, source: str, prefix: str):
    """Build the settings dataclass `cls` from a TOML table.

    Parameters
    ----------
    table : dict
        The TOML table (may be empty when the section is absent).
    cls : dataclass type
        The section's declaration.
    source : str
        The design file, for error messages.
    prefix : str
        The section's dotted name, e.g. ``"ga"``.
    """
    if not isinstance(table, dict):
        raise DesignError(source, prefix, "must be a table")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in table:
        if key not in fields:
            known = ", ".join(sorted(fields))
            raise DesignError(source, f"{prefix}.{key}", f"unknown key (known keys: {known})")
    values = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}"
        if name not in table:
            if f.default is REQUIRED and f.default_factory is REQUIRED:
                raise DesignError(source, key, "missing (required)")
            continue
        t = hints[name]
        try:
            value = _coerce(table[name], t, f.metadata.get("allow_inf", False))
        except TypeError:
            raise DesignError(source, key, f"must be {_type_name(t)}, got {table[name]!r}") from None
        check = f.metadata.get("check")
        if check is not None:
            problem = check(value)
            if problem:
                raise DesignError(source, key, problem)
        values[name] = value
    return cls(**values)


def describe(cls: type) -> list[tuple[str, str, Any, str]]:
    """(name, type, default, doc) for each setting: used to document sections."""
    hints = typing.get_type_hints(cls)
    rows = []
    for f in dataclasses.fields(cls):
        default = None if f.default is REQUIRED else f.default
        rows.append((f.name, _type_name(hints[f.name]), default, f.metadata.get("doc", "")))
    return rows
