"""What a trace returns: where every photon went, the efficiency and its error."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from pipeline.trace.interaction import (
    ABSORBED_GUIDE, ABSORBED_REFLECTOR, ABSORBED_SENSORS, ABSORBED_WALLS, ABSORBED_WINDOW, DETECTED,
    ESCAPED_GAP, ESCAPED_WINDOW, LOST_AT_CAP,
)


def binomial_stderr(detected: int, photons: int) -> float:
    """Standard error of detected/photons: sqrt(p (1 - p) / n)."""
    if photons <= 0:
        return 0.0
    p = detected / photons
    return math.sqrt(max(p * (1.0 - p), 0.0) / photons)


@dataclass(frozen=True)
class Fates:
    """Where the photons went: every photon in exactly one count.

    Attributes
    ----------
    detected_by_sensor : tuple of int
        Detections of each sensor, in the design's order.
    escaped_window : int
        Transmitted out through a dichroic window.
    escaped_gap : int
        Left the box elsewhere: a gap in the reflector, over the walls (0 for
        a closed trap; the mesh engine may let a rare photon slip through an
        edge in float32).
    absorbed_reflector, absorbed_walls, absorbed_window : int
        Absorbed at a reflection on that kind of surface.
    absorbed_sensors : int
        Reached a sensor and were neither detected nor reflected by it.
    absorbed_guide : int
        Absorbed in the light guide's bulk.
    lost_at_cap : int
        Would have made reflection max_reflections + 1.
    """

    detected_by_sensor: tuple[int, ...]
    escaped_window: int = 0
    escaped_gap: int = 0
    absorbed_reflector: int = 0
    absorbed_walls: int = 0
    absorbed_window: int = 0
    absorbed_sensors: int = 0
    absorbed_guide: int = 0
    lost_at_cap: int = 0

    @classmethod
    def from_codes(cls, counts: np.ndarray, n_sensors: int) -> "Fates":
        """From counts per fate code (`pipeline.trace.interaction`), length >= DETECTED + n_sensors."""
        c = [int(v) for v in counts]
        return cls(
            detected_by_sensor=tuple(c[DETECTED:DETECTED + n_sensors]),
            escaped_window=c[ESCAPED_WINDOW], escaped_gap=c[ESCAPED_GAP],
            absorbed_reflector=c[ABSORBED_REFLECTOR], absorbed_walls=c[ABSORBED_WALLS],
            absorbed_window=c[ABSORBED_WINDOW], absorbed_sensors=c[ABSORBED_SENSORS],
            absorbed_guide=c[ABSORBED_GUIDE], lost_at_cap=c[LOST_AT_CAP])

    @property
    def detected(self) -> int:
        return sum(self.detected_by_sensor)

    @property
    def escaped(self) -> int:
        return self.escaped_window + self.escaped_gap

    @property
    def absorbed(self) -> int:
        return (self.absorbed_reflector + self.absorbed_walls + self.absorbed_window
                + self.absorbed_sensors + self.absorbed_guide)

    @property
    def photons(self) -> int:
        return self.detected + self.escaped + self.absorbed + self.lost_at_cap

    def to_dict(self) -> dict:
        """The `fates` object of every JSON result; its leaves (less by_sensor) add up to `photons`."""
        return {
            "photons": self.photons,
            "detected": {"total": self.detected, "by_sensor": list(self.detected_by_sensor)},
            "escaped": {"window": self.escaped_window, "gap": self.escaped_gap},
            "absorbed": {"reflector": self.absorbed_reflector, "walls": self.absorbed_walls,
                         "window": self.absorbed_window, "sensors": self.absorbed_sensors,
                         "guide": self.absorbed_guide},
            "lost_at_cap": self.lost_at_cap,
        }


@dataclass
class TraceResult:
    """Outcome of tracing `photons` photons through one trap.

    Every generated photon ends in exactly one of: detected (by any sensor),
    absorbed (anywhere), lost_limit (it would have made reflection
    max_reflections + 1), escaped (it left the box: through a dichroic
    window, a gap in the reflector, or numerically).  `fates` splits these by
    place and sensor.

    Attributes
    ----------
    histogram : (max_reflections + 1,) int
        Detected photons by number of reflections before detection.
    fates : Fates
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
    fates: Fates | None = None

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
        d.pop("fates")
        d.update(extra)
        d["efficiency"] = self.efficiency
        d["stderr"] = self.stderr
        if self.fates is not None:
            d["fates"] = self.fates.to_dict()
        order = ["engine", "efficiency", "stderr", "photons", "detected", "absorbed",
                 "lost_limit", "escaped", "segments", "seconds", "seed", "fates", "histogram"]
        return {k: d[k] for k in order if k in d} | {k: v for k, v in d.items() if k not in order}


class Tally:
    """Counts summed over the batches of one trace (memory: one histogram).

    Parameters
    ----------
    n_sensors : int
    max_reflections : int
    """

    def __init__(self, n_sensors: int, max_reflections: int):
        self.n_sensors = n_sensors
        self.max_reflections = max_reflections
        self.codes = np.zeros(DETECTED + n_sensors, dtype=np.int64)
        self.histogram = np.zeros(max_reflections + 1, dtype=np.int64)
        self.segments = 0
        self.photons = 0

    def add(self, fate: np.ndarray, reflections: np.ndarray, segments) -> None:
        """Add one batch: per-photon fate codes, reflections, and segments (per photon or a total)."""
        self.codes += np.bincount(fate.astype(np.int64), minlength=self.codes.size)[: self.codes.size]
        det = fate >= DETECTED
        self.histogram += np.bincount(reflections[det].astype(np.int64),
                                      minlength=self.max_reflections + 1)[: self.max_reflections + 1]
        self.segments += int(np.sum(segments, dtype=np.int64))
        self.photons += int(fate.size)

    def result(self, engine: str, seed: int, seconds: float) -> TraceResult:
        fates = Fates.from_codes(self.codes, self.n_sensors)
        if fates.photons != self.photons:
            raise RuntimeError(f"fates add up to {fates.photons}, not the {self.photons} photons traced")
        return TraceResult(engine=engine, photons=self.photons, detected=fates.detected,
                           absorbed=fates.absorbed, lost_limit=fates.lost_at_cap, escaped=fates.escaped,
                           segments=self.segments, histogram=self.histogram.copy(), seed=seed,
                           seconds=seconds, fates=fates)
