"""What a trace returns: counts, the efficiency and its binomial error."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np


def binomial_stderr(detected: int, photons: int) -> float:
    """Standard error of detected/photons: sqrt(p (1 - p) / n)."""
    if photons <= 0:
        return 0.0
    p = detected / photons
    return math.sqrt(max(p * (1.0 - p), 0.0) / photons)


@dataclass
class TraceResult:
    """Outcome of tracing `photons` photons through one trap.

    Every generated photon ends in exactly one of: detected, absorbed (a
    reflection or the sensor's efficiency draw failed), lost_limit (it would
    have made reflection max_reflections + 1), escaped (it left the box through
    a gap in the reflector, or numerically; 0 for a closed trap).

    Attributes
    ----------
    histogram : (max_reflections + 1,) int
        Detected photons by number of reflections before detection.
    """

    engine: str
    photons: int
    detected: int
    absorbed: int
    lost_limit: int
    escaped: int
    segments: int
    histogram: np.ndarray
    seed: int
    seconds: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def efficiency(self) -> float:
        return self.detected / self.photons if self.photons else 0.0

    @property
    def stderr(self) -> float:
        return binomial_stderr(self.detected, self.photons)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["histogram"] = [int(v) for v in self.histogram]
        extra = d.pop("extra")
        d.update(extra)
        d["efficiency"] = self.efficiency
        d["stderr"] = self.stderr
        order = ["engine", "efficiency", "stderr", "photons", "detected", "absorbed",
                 "lost_limit", "escaped", "segments", "seconds", "seed", "histogram"]
        return {k: d[k] for k in order} | {k: v for k, v in d.items() if k not in order}


def outcome_counts(outcome: np.ndarray, nref: np.ndarray, max_reflections: int) -> dict:
    """Tally per-photon outcome codes (see kernel.OUT_*) into counts and the histogram."""
    counts = np.bincount(outcome.astype(np.int64), minlength=4)
    det = outcome == 0
    hist = np.bincount(nref[det].astype(np.int64), minlength=max_reflections + 1)
    return {
        "detected": int(counts[0]), "absorbed": int(counts[1]),
        "lost_limit": int(counts[2]), "escaped": int(counts[3]),
        "histogram": hist[: max_reflections + 1],
    }
