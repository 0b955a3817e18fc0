"""Smoothing the optimiser's heightfield under a stated tolerance.

The GA's surface is a grid of heights with facets and noise that a printer
or a mill cannot reproduce.  We fit a bicubic smoothing spline
(`scipy.interpolate.RectBivariateSpline`) and pick the largest smoothing
factor whose fit stays within `tolerance` mm of every grid node, then keep
the result inside the box (never above the wall tops, never more than the
tolerance below the input's lowest node, never down to the window) and keep
a wall sensor uncovered where the input left it uncovered.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from pipeline.surface_io import Heightfield

log = logging.getLogger(__name__)

#: Bisection on log(s): at most this many fits, stopping once s is known to 5 %.
_BISECTION_STEPS = 30
_LOG_S_RESOLUTION = 0.05


@dataclass(frozen=True)
class SmoothSurface:
    """z = f(x, y): a bicubic spline clipped to [z_lo, z_hi], plus floors.

    Attributes
    ----------
    spline : scipy RectBivariateSpline over (x, y)
    z_lo, z_hi : float, mm
        Clip range (just under the input's lowest height; the box height).
    floors : tuple of (x0, x1, y0, y1, z) floats, mm
        Rectangles in which the surface is raised to at least z (a wall sensor
        the input leaves uncovered stays uncovered).
    smoothing_factor : float
        The spline's `s` (sum of squared residuals bound, mm^2).
    """

    spline: object
    z_lo: float
    z_hi: float
    floors: tuple = ()
    smoothing_factor: float = 0.0

    def __call__(self, x, y) -> np.ndarray:
        """Heights at points (x, y) (any matching shapes), mm."""
        x = np.asanyarray(x, dtype=np.float64)
        y = np.asanyarray(y, dtype=np.float64)
        z = self.spline.ev(x, y)
        z = np.clip(z, self.z_lo, self.z_hi)
        for x0, x1, y0, y1, zf in self.floors:
            inside = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
            z = np.where(inside, np.maximum(z, zf), z)
        return z

    def grid(self, x, y) -> np.ndarray:
        """Heights on the grid x (nx,), y (ny,) as (ny, nx), mm."""
        X, Y = np.meshgrid(np.asarray(x, np.float64), np.asarray(y, np.float64))
        return self(X, Y)


@dataclass(frozen=True)
class SmoothingResult:
    surface: SmoothSurface
    departure_max: float     # mm, at the input's grid nodes
    departure_rms: float     # mm, at the input's grid nodes
    tolerance: float         # mm

    def summary(self) -> dict:
        return {
            "method": "bicubic smoothing spline (scipy RectBivariateSpline), largest s within tolerance",
            "tolerance_mm": self.tolerance,
            "smoothing_factor_mm2": self.surface.smoothing_factor,
            "departure_max_mm": self.departure_max,
            "departure_rms_mm": self.departure_rms,
            "sensor_floors": [list(f) for f in self.surface.floors],
        }


def sensor_floors(design, hf: Heightfield) -> tuple:
    """Rectangles where the surface must stay at or above a wall sensor's top edge.

    Only where the input heightfield itself clears the sensor along that wall
    (a design whose optimum covers the sensor is not ours to change).
    """
    s = design.sensor
    if s.face == "window":
        return ()
    (cu, cv), (su, sv) = s.center, s.size
    u0, u1, z_top = cu - su / 2, cu + su / 2, cv + sv / 2
    w, d = design.box.width, design.box.depth
    if s.face in ("x0", "x1"):
        i = 0 if s.face == "x0" else -1
        line, nodes = hf.z[:, i], hf.y
        xs = (0.0, 0.0) if s.face == "x0" else (w, w)
        rect = (xs[0], xs[1], u0, u1)
    else:
        j = 0 if s.face == "y0" else -1
        line, nodes = hf.z[j, :], hf.x
        ys = (0.0, 0.0) if s.face == "y0" else (d, d)
        rect = (u0, u1, ys[0], ys[1])
    u = np.linspace(u0, u1, 64)
    if np.interp(u, nodes, line).min() < z_top - 1e-9:
        return ()
    return (rect + (float(z_top),),)


def _fit(hf: Heightfield, s: float):
    from scipy.interpolate import RectBivariateSpline

    kx = min(3, hf.x.size - 1)
    ky = min(3, hf.y.size - 1)
    return RectBivariateSpline(hf.x, hf.y, hf.z.T, kx=kx, ky=ky, s=s)


def smooth_heightfield(hf: Heightfield, tolerance: float, z_hi: float,
                       floors: tuple = ()) -> SmoothingResult:
    """Fit the smoothest spline within `tolerance` mm of every node.

    Parameters
    ----------
    hf : Heightfield
        The optimised surface (validated: inside the box).
    tolerance : float, mm
        Largest allowed |f(x_i, y_j) - z_ij|.
    z_hi : float, mm
        The box height (the surface never rises above it).
    floors : tuple
        See `SmoothSurface.floors`.
    """
    z = np.asarray(hf.z, np.float64)
    # Below: never further than the tolerance under the input's lowest node, and
    # never down to the window (z > 0); above: never over the wall tops.
    z_lo = float(max(z.min() - tolerance, 0.5 * z.min()))

    def make(s: float) -> tuple[SmoothSurface, float]:
        surf = SmoothSurface(_fit(hf, s), z_lo, float(z_hi), tuple(floors), float(s))
        return surf, float(np.abs(surf.grid(hf.x, hf.y) - z).max())

    best, best_dep = make(0.0)  # interpolation: exact at the nodes
    if best_dep > tolerance:
        log.warning("spline interpolation departs %.3g mm > tolerance %.3g mm", best_dep, tolerance)
    lo, hi = np.log(1e-6 * z.size * tolerance**2), np.log(z.size * tolerance**2)
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        try:
            surf, dep = make(float(np.exp(mid)))
        except ValueError:  # FITPACK: s too small to reach; a larger s may fit
            lo = mid
            continue
        if dep <= tolerance:
            best, best_dep, lo = surf, dep, mid
        else:
            hi = mid
        if hi - lo < _LOG_S_RESOLUTION:
            break
    res = best.grid(hf.x, hf.y) - z
    return SmoothingResult(best, float(np.abs(res).max()), float(np.sqrt(np.mean(res**2))), float(tolerance))
