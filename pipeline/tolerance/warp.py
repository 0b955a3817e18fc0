"""A smooth random warp: a low-order Legendre field over the window, peak 1.

A printed part warps as it cools (its corners lift, its middle sags): a
deformation that is smooth over the whole part.  We model it as a random
combination of the tensor-product Legendre polynomials ``P_i(u) P_j(v)``
of total degree ``2 <= i + j <= degree`` (``u, v`` the window mapped onto
[-1, 1]), coefficients standard normal from the seed, scaled so that its
largest magnitude over the window is 1; a warp of amplitude ``w`` moves a
point by ``w * field(x, y)`` along z.  Degrees 0 and 1 are left out: they
are a rigid offset and tilts, which the analysis has as cases of their own.
Outside the window (the flange) the field keeps its value at the nearest
window edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre

#: Grid (per axis) on which the field's peak over the window is found.
PEAK_GRID = 129


def terms(degree: int) -> list[tuple[int, int]]:
    """The (i, j) degrees of the field's terms: ``2 <= i + j <= degree``."""
    return [(i, t - i) for t in range(2, degree + 1) for i in range(t + 1)]


@dataclass(frozen=True)
class Warp:
    """One warp field over a ``width x depth`` window (mm), peak magnitude 1.

    Attributes
    ----------
    width, depth : float, mm
    coefficients : (degree + 1, degree + 1) float
        ``c[i, j]`` of ``P_i(u) P_j(v)`` (already scaled to peak 1).
    """

    width: float
    depth: float
    coefficients: np.ndarray

    @classmethod
    def from_seed(cls, width: float, depth: float, degree: int, seed) -> "Warp":
        """A random field of total degree <= `degree` from `seed` (an int or a SeedSequence)."""
        rng = np.random.default_rng(seed)
        c = np.zeros((degree + 1, degree + 1))
        for i, j in terms(degree):
            c[i, j] = rng.standard_normal()
        field = cls(float(width), float(depth), c)
        u = np.linspace(0.0, width, PEAK_GRID)
        v = np.linspace(0.0, depth, PEAK_GRID)
        peak = float(np.abs(field(*np.meshgrid(u, v))).max())
        return cls(float(width), float(depth), c / peak)

    def __call__(self, x, y) -> np.ndarray:
        """The field at points ``(x, y)`` (any matching shapes, mm), unitless."""
        u = np.clip(2.0 * np.asarray(x, dtype=np.float64) / self.width - 1.0, -1.0, 1.0)
        v = np.clip(2.0 * np.asarray(y, dtype=np.float64) / self.depth - 1.0, -1.0, 1.0)
        return legendre.legval2d(u, v, self.coefficients)
