"""Tolerances of comparisons on shared photons, each with where it comes from.

Both engines, and every re-trace of a reference, draw the same photons (the
counter-based stream of `pipeline.trace.sources`), so two traces of one
trap are compared as pairs: what may differ is not binomial noise but the
few photons whose path a rounding difference changes.  Measured
(`benchmarks/paired_engines.py`, recorded in docs/testing.md): between the
kernel (float64) and the mesh engine (float32 Embree, each relaunch 1e-4 mm
off the surface), on flat, random-smooth and paraboloid surfaces, parallel
and isotropic sources, perfect and lossy optics, 20,000 photons x 8 seeds:

- photons detected within 10 reflections by either engine that end
  differently: at most 2;
- photons on long paths (tens of reflections, where a rounding difference
  grows until the path diverges): at most 82 of 20,000 (0.41 %) end
  differently; the net difference in detections was at most 11 (16 with
  seed 13, the tests' seed).

The kernel itself gave bit-identical outcomes for every photon compiled for
this CPU (AVX-512, fused multiply-add) and for generic x86-64 (no FMA), so a
re-trace on another CPU differs, if at all, far less than the two engines.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class PairedTolerance:
    """How far two traces of the same photons may disagree.

    Attributes
    ----------
    flip_fraction : float
        Largest fraction of photons whose outcome a rounding difference can
        change: 0.5 %, above the 0.41 % measured between the engines.
    sigmas : float
        Each flippable photon moves the detected count by -1, 0 or +1 at
        random; the net count is held within this many of its standard
        deviations, sqrt(flip_fraction * photons).
    early_reflections : int
        Paths this short do not diverge: detections after at most this many
        reflections must agree within `early_photons`.
    early_photons : int
        Measured at most 2 in 20,000; 4 allowed (+ 1 per 10^5 photons).
    """

    flip_fraction: float = 0.005
    sigmas: float = 4.0
    early_reflections: int = 10
    early_photons: int = 4

    def detected(self, photons: int) -> int:
        """Largest allowed |difference| of two detected counts of the same `photons` photons."""
        return int(math.ceil(self.sigmas * math.sqrt(self.flip_fraction * photons)))

    def early(self, photons: int) -> int:
        """Largest allowed |difference| of detections after <= `early_reflections` reflections."""
        return self.early_photons + photons // 100_000


PAIRED = PairedTolerance()
