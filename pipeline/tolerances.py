"""Tolerances of comparisons on shared photons, each with where it comes from.

Both engines, and every re-trace of a reference, draw the same photons (the
counter-based stream of `pipeline.trace.sources`) through the same physics
(`pipeline.trace.interaction`), so two traces of one trap are compared as
pairs: what may differ is not binomial noise but the few photons whose path
a rounding difference changes.  Measured (`benchmarks/paired_engines.py`,
recorded in docs/testing.md): the kernel (float64) against the mesh engine
(Embree, its float32 hits refined in float64), on flat, random-smooth and
paraboloid surfaces, parallel and isotropic sources, perfect and lossy
optics, 20,000 photons x 8 seeds: at most 1 photon of 20,000 ended
differently, and the net difference in detections was at most 1.  (Before
the float64 refinement the engines differed in up to 82 of 20,000 photons,
0.41 %: the long paths on which a float32 rounding grows until the path
diverges.)

The kernel gave bit-identical outcomes for every photon compiled for this
CPU (AVX-512, fused multiply-add) and for generic x86-64 (no FMA), so a
re-trace on another CPU differs, if at all, less than the two engines.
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
        change: 0.05 %, ten times the 0.005 % (1 in 20,000) measured between
        the engines.
    sigmas : float
        Each flippable photon moves the detected count by -1, 0 or +1 at
        random; the net count is held within this many of its standard
        deviations, sqrt(flip_fraction * photons).
    early_reflections : int
        Paths this short do not diverge: detections after at most this many
        reflections must agree within `early_photons`.
    early_photons : int
        Measured at most 1 in 20,000; 2 allowed (+ 1 per 10^5 photons).
    """

    flip_fraction: float = 0.0005
    sigmas: float = 4.0
    early_reflections: int = 10
    early_photons: int = 2

    def detected(self, photons: int) -> int:
        """Largest allowed |difference| of two detected counts of the same `photons` photons."""
        return int(math.ceil(self.sigmas * math.sqrt(self.flip_fraction * photons)))

    def early(self, photons: int) -> int:
        """Largest allowed |difference| of detections after <= `early_reflections` reflections."""
        return self.early_photons + photons // 100_000


PAIRED = PairedTolerance()
