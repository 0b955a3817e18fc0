"""SOURCE_DATE_EPOCH: the time stamp the part's files carry when the user fixes it.

The reproducible-builds convention: whole seconds since 1970-01-01 UTC.  The
STEP header records when the file was made (`geometry.export_step`); with
this variable set it records this moment instead, so two runs of the same
design and surface write the same bytes (docs/geometry.md, "The same part,
the same bytes").  A malformed value is refused before anything else runs:
numpy's f2py, which scipy imports, reads the same variable with `int()` and
would end in a traceback.  Standard library only, for that reason.
"""

from __future__ import annotations

import os
from datetime import datetime, timezone

from pipeline.errors import InputError

VARIABLE = "SOURCE_DATE_EPOCH"


def source_date() -> datetime | None:
    """The moment `SOURCE_DATE_EPOCH` names (UTC), or None when it is not set.

    Raises
    ------
    InputError
        The value is not whole seconds (exit 2, one line naming it).
    """
    value = os.environ.get(VARIABLE)
    if value is None:
        return None
    try:
        return datetime.fromtimestamp(int(value), tz=timezone.utc)
    except (ValueError, OverflowError, OSError):
        raise InputError("environment", VARIABLE,
                         f"must be whole seconds since 1970-01-01 UTC, got {value!r}") from None
