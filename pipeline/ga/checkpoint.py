"""Checkpoints: one `checkpoint.npz` per run folder, written atomically, loading no code.

It holds the loop's arrays and a JSON document (the loop's scalars, its RNG
state, and a fingerprint of the settings) as a unicode array named ``meta``;
`np.load(..., allow_pickle=False)` reads it.  One file, so a kill can never
leave arrays and metadata from different generations.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from pipeline.atomic import write_with
from pipeline.errors import InputError

NAME = "checkpoint.npz"
FORMAT = 1


def save_checkpoint(path: str | Path, arrays: dict[str, np.ndarray], meta: dict) -> None:
    """Write arrays and JSON-able ``meta`` to ``path`` atomically."""
    doc = json.dumps({"format": FORMAT, **meta}, sort_keys=True)

    def writer(tmp: Path) -> None:
        buf = io.BytesIO()
        np.savez(buf, meta=np.array(doc), **{k: np.asarray(v) for k, v in arrays.items()})
        tmp.write_bytes(buf.getvalue())
    write_with(path, writer)


def load_checkpoint(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """(arrays, meta) from a checkpoint; `InputError` if it is unreadable."""
    source = str(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files if k != "meta"}
            meta = json.loads(str(data["meta"]))
    except FileNotFoundError:
        raise InputError(source, None, "no checkpoint to resume from") from None
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise InputError(source, None, f"not a readable checkpoint ({exc})") from None
    if meta.get("format") != FORMAT:
        raise InputError(source, "format", f"expected checkpoint format {FORMAT}, got {meta.get('format')}")
    return arrays, meta
