"""Tracing parts on common photons and comparing them as pairs.

Every part of one analysis -- the nominal and each perturbed one -- is
traced by the mesh engine on the same photons (ids ``0 .. photons-1`` of
one seed), so each photon is a paired trial: the difference of two
efficiencies is the mean of the per-photon differences ``d_i`` in
{-1, 0, +1}, and its standard error is their spread, ``sqrt(var(d) / n)``
-- far smaller than two independent binomial errors when the parts are
alike (STYLE.md, "Paired samples are compared as pairs").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.trace.batches import batch_ranges
from pipeline.trace.interaction import DETECTED
from pipeline.trace.result import Tally, binomial_stderr


@dataclass
class PhotonOutcomes:
    """Which photons a part detected, and where they all went.

    Attributes
    ----------
    detected : (photons,) bool
    fates : pipeline.trace.result.Fates
    """

    detected: np.ndarray
    fates: object

    @property
    def photons(self) -> int:
        return int(self.detected.size)

    @property
    def efficiency(self) -> float:
        return float(self.detected.mean()) if self.detected.size else 0.0

    @property
    def stderr(self) -> float:
        return binomial_stderr(int(self.detected.sum()), self.photons)


def trace_outcomes(scene, vertices: np.ndarray, faces: np.ndarray, photons: int, seed: int) -> PhotonOutcomes:
    """Trace the trap whose reflector is the mesh ``(vertices, faces)`` (box frame, mm) with the
    mesh engine on photons ``0 .. photons-1`` of `seed`, in the engine's batches (flat memory)."""
    from pipeline.trace.mesh import BATCH, MeshScene, photon_fates

    ms = MeshScene(vertices, faces)
    try:
        detected = np.empty(int(photons), dtype=bool)
        tally = Tally(scene.n_sensors, scene.max_reflections)
        for lo, n in batch_ranges(0, int(photons), BATCH):
            fate, refl, segs = photon_fates(scene, ms, n, seed, first_photon=lo)
            detected[lo:lo + n] = fate >= DETECTED
            tally.add(fate, refl, segs)
    finally:
        ms.close()
    return PhotonOutcomes(detected, tally.result("mesh", seed, 0.0).fates)


def paired_difference(case: np.ndarray, nominal: np.ndarray) -> tuple[float, float]:
    """Mean of ``case - nominal`` over paired photons (bool arrays) and its standard error."""
    n = case.size
    if n != nominal.size:
        raise ValueError(f"expected paired outcomes of one length, got {n} and {nominal.size}")
    if n < 2:
        return float(case.mean() - nominal.mean()) if n else 0.0, 0.0
    gained = int(np.count_nonzero(case & ~nominal))
    lost = int(np.count_nonzero(~case & nominal))
    mean = (gained - lost) / n
    var = ((gained + lost) - n * mean * mean) / (n - 1)    # sample variance of d in {-1, 0, 1}
    return mean, math.sqrt(max(var, 0.0) / n)
