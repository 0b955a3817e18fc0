"""The optimiser's efficiency claim, read from the files next to an exported part.

`surface.json` (the optimiser: its best re-traced on fresh photons) and
`geometry.json` (the shape stage: the kernel on the optimised and on the
smoothed face, the one the part carries) hold claims.  Each claim is
``{"efficiency", "stderr", "photons", "source"}``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from pipeline.errors import InputError


def read_json(path: Path) -> dict | None:
    """A JSON object from `path`; None when the file is absent; InputError when it is not JSON."""
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(str(path), None, f"not a readable JSON file ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(str(path), None, "must hold a JSON object")
    return data


def _claim(d, source: str, key: str) -> dict | None:
    if not isinstance(d, dict) or "efficiency" not in d:
        return None
    try:
        eff, err = float(d["efficiency"]), float(d.get("stderr", 0.0))
        n = int(d.get("photons", 0))
    except (TypeError, ValueError):
        raise InputError(source, key, "efficiency, stderr and photons must be numbers") from None
    if not (0.0 <= eff <= 1.0) or not math.isfinite(err) or err < 0:
        raise InputError(source, key, f"efficiency must lie in [0, 1] and stderr >= 0, got {eff}, {err}")
    return {"efficiency": eff, "stderr": err, "photons": n, "source": f"{source}:{key}" if key else source}


def find_claims(folder: Path, claim_file: Path | None = None) -> dict:
    """The claims near a part.

    Parameters
    ----------
    folder : Path
        The folder of the exported part (surface.json / geometry.json looked up there).
    claim_file : Path, optional
        A surface.json or geometry.json given explicitly (overrides the look-up).

    Returns
    -------
    dict with "optimiser" (claim or None), "smoothed" (claim or None) and
    "geometry" (the geometry.json document or None).
    """
    geometry = surface = None
    if claim_file is not None:
        doc = read_json(Path(claim_file))
        if doc is None:
            raise InputError(str(claim_file), None, "no such claim file")
        if "efficiency" in doc and isinstance(doc["efficiency"], dict):
            geometry, gpath = doc, str(claim_file)
        else:
            surface, spath = doc, str(claim_file)
        if geometry is None:
            g = read_json(folder / "geometry.json")
            geometry, gpath = g, str(folder / "geometry.json")
    else:
        spath, gpath = str(folder / "surface.json"), str(folder / "geometry.json")
        surface = read_json(folder / "surface.json")
        geometry = read_json(folder / "geometry.json")
    optimiser = _claim(surface, spath, "") if surface is not None else None
    smoothed = None
    if geometry is not None:
        eff = geometry.get("efficiency")
        if isinstance(eff, dict):
            if optimiser is None:
                optimiser = _claim(eff.get("optimised"), gpath, "efficiency.optimised")
            smoothed = _claim(eff.get("smoothed"), gpath, "efficiency.smoothed")
    return {"optimiser": optimiser, "smoothed": smoothed, "geometry": geometry}


def pooled_z(a: float, na: int, b: float, nb: int) -> float:
    """(a - b) in standard errors of two independent binomial efficiencies: pooled under
    "they are equal", ``sqrt(p (1 - p) (1/na + 1/nb))`` with p the pooled efficiency, and
    with Yates' continuity correction (``|a - b|`` less half a photon of each trace).

    Each estimate's own error (``sqrt(a (1 - a) / na)``) shrinks to nothing as it nears 0
    or 1, and so does the pooled one when a few photons are all the two traces lose: a
    Geant4 trace of 2,000 photons that lost 4 (0.998) stood 3.06 of their own errors from
    a 20,000-photon kernel trace of 0.99455, where 20,000 Geant4 photons read 0.995 (0.6);
    pooled and corrected it is 1.89.  A part that lost none of 40,000 photons against a
    face that lost 1 of 4,000 is 1.42 (uncorrected, 3.16; its exact conditional p-value,
    the one lost photon falling in the smaller trace, is 0.09).
    """
    if na <= 0 or nb <= 0:
        return 0.0 if a == b else math.copysign(math.inf, a - b)
    p = (a * na + b * nb) / (na + nb)
    sigma = math.sqrt(max(p * (1.0 - p), 0.0) * (1.0 / na + 1.0 / nb))
    excess = max(abs(a - b) - 0.5 * (1.0 / na + 1.0 / nb), 0.0)
    if excess == 0.0:
        return 0.0
    if sigma == 0:
        return math.copysign(math.inf, a - b)
    return math.copysign(excess / sigma, a - b)


def z_score(a: float, sa: float, b: float, sb: float) -> float:
    """(a - b) in combined standard errors; 0 when both errors are 0 and a == b."""
    sigma = math.hypot(sa, sb)
    if sigma == 0:
        return 0.0 if a == b else math.copysign(math.inf, a - b)
    return (a - b) / sigma
