"""Racing: pick the best of a few candidates on fresh photons, spending photons only where undecided.

Every round traces every candidate still in the race on the same fresh
photons (common random numbers), split into M batches, and pools them with
the earlier rounds.  A candidate leaves the race when its paired difference
to the leader, over all pooled batches, is below zero by more than `z`
standard errors of that difference (the batches are independent, the pairs
within a batch are not: so the error is the spread of the batch differences,
not two binomial errors).  Photons per round double, so a close race gets
the photons it needs and a clear one ends after a round.

The estimates a race reports are on photons that did not choose the
candidates, so they carry no selection bias (the "winner's curse" of taking
the best of many noisy scores as its own score).
"""

from __future__ import annotations

import numpy as np

#: Standard errors below the leader at which a candidate is dropped.  With up
#: to ~10 candidates and 4 rounds, a truly equal one is dropped with
#: probability < 0.5 %: 2.6 sigma one-sided per look, ~40 looks.
DROP_Z = 3.0


class Race:
    """The state of one race over ``n`` candidates.

    Attributes
    ----------
    alive : (n,) bool
    sums : (n, B) float
        Pooled fitness per batch over the rounds so far (B grows by M per round).
    """

    def __init__(self, n: int):
        self.alive = np.ones(int(n), dtype=bool)
        self.batches = np.zeros((int(n), 0))
        self.rounds = 0

    def add_round(self, samples: np.ndarray) -> None:
        """Pool one round: ``samples (alive.sum(), M)`` of the alive candidates, in order."""
        samples = np.asarray(samples, dtype=np.float64)
        idx = np.flatnonzero(self.alive)
        if samples.ndim != 2 or samples.shape[0] != idx.size:
            raise ValueError(f"expected samples of shape ({idx.size}, M), got {samples.shape}")
        grown = np.full((self.alive.size, self.batches.shape[1] + samples.shape[1]), np.nan)
        grown[:, :self.batches.shape[1]] = self.batches
        grown[idx, self.batches.shape[1]:] = samples
        self.batches = grown
        self.rounds += 1
        self._eliminate()

    def _eliminate(self) -> None:
        idx = np.flatnonzero(self.alive)
        if idx.size < 2:
            return
        # compare on the batches every alive candidate has (all rounds since the last drop
        # involve all of them; earlier rounds too, as candidates only ever leave)
        common = ~np.isnan(self.batches[idx]).any(axis=0)
        b = self.batches[idx][:, common]
        means = b.mean(axis=1)
        lead = int(np.argmax(means))
        diff = b - b[lead]
        if diff.shape[1] < 2:
            return
        se = diff.std(axis=1, ddof=1) / np.sqrt(diff.shape[1])
        drop = (means - means[lead]) + DROP_Z * np.maximum(se, 1e-12) < 0
        drop[lead] = False
        self.alive[idx[drop]] = False

    def estimates(self) -> np.ndarray:
        """Each candidate's mean fitness over the batches it was traced on, ``(n,)``."""
        with np.errstate(invalid="ignore"):
            return np.nanmean(self.batches, axis=1) if self.batches.shape[1] else np.full(self.alive.size, np.nan)

    def leader(self) -> int:
        """Index of the alive candidate with the highest pooled mean."""
        idx = np.flatnonzero(self.alive)
        return int(idx[np.argmax(self.estimates()[idx])])

    def leader_over(self, incumbent: int, z: float) -> int:
        """The leader, unless it beats `incumbent` by less than `z` paired standard errors.

        The simpler candidate (the final race's best plane) keeps its place
        when the race cannot tell the leader from it: picking the top of
        several noisy estimates favours the luckiest, and a plane is the
        design a detector physicist can check by hand.
        """
        lead = self.leader()
        if lead == incumbent or not self.alive[incumbent]:
            return lead
        both = ~np.isnan(self.batches[[lead, incumbent]]).any(axis=0)
        diff = paired_difference(self.batches[lead, both], self.batches[incumbent, both])
        return lead if diff["z"] > z else incumbent

    def done(self) -> bool:
        return int(self.alive.sum()) <= 1

    def state(self, prefix: str) -> dict[str, np.ndarray]:
        return {f"{prefix}alive": self.alive, f"{prefix}batches": self.batches,
                f"{prefix}rounds": np.array(self.rounds)}

    @classmethod
    def from_state(cls, arrays: dict, prefix: str) -> "Race":
        race = cls(len(arrays[f"{prefix}alive"]))
        race.alive = np.array(arrays[f"{prefix}alive"], dtype=bool)
        race.batches = np.array(arrays[f"{prefix}batches"], dtype=np.float64)
        race.rounds = int(arrays[f"{prefix}rounds"])
        return race


def paired_difference(a: np.ndarray, b: np.ndarray) -> dict:
    """Paired comparison of two candidates' batch fitness ``(B,)`` on the same photons.

    Returns the difference of means (a - b), its standard error from the
    batch differences, z, and the one-sided p-value of "a better than b"
    (normal approximation; B >= 20 batches in every use here).
    """
    from math import erf, sqrt

    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    mean = float(d.mean())
    se = float(d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else float("inf")
    z = mean / se if se > 0 else (0.0 if mean == 0 else float(np.sign(mean)) * float("inf"))
    p = 0.5 * (1.0 - erf(z / sqrt(2.0))) if np.isfinite(z) else (0.0 if z > 0 else 1.0)
    return {"difference": mean, "stderr": se, "z": float(z), "p_value": float(p)}
