"""A funnel over each window sensor: two more genes for diffuse light on a window sensor.

Isotropic light leaves the window at every angle, half of it within 30
degrees of the window (Lambertian light: a quarter).  Under a low flat
ceiling those photons keep their shallow directions (a flat mirror does
not steepen them) and spread sideways, bouncing between the ceiling and
the mirror window.  Where the ceiling slopes down towards a window
sensor, each bounce off the slope turns a photon down and towards it:
the ceiling becomes a funnel whose spout is the sensor.  The surface is
a cone about the sensor's centre capped by a plane, ``z = min(cap, apex
+ k rho)``.  On zoo seed 8's four isotropic window-sensor cells
(100,000 photons each; docs/optimizer.md, "A funnel over a window
sensor"), buildable funnels traced 0.158 / 0.048 / 0.153 / 0.043 where
the default had ended at 0.147 / 0.035 / 0.145 / 0.027.

No polynomial the refine holds keeps that shape: the least-squares image
of each best funnel in the fine chromosome (Legendre degree < 6 per
axis) traced 0.118 / 0.041 / 0.117 / 0.026.  The cap's edge and the
cone's apex need every order.  So the funnel is not a chromosome surface
but a dip taken out of one:

    z = L(genes) - soft_plus(depth - w - k r(rho), w)

- ``rho`` is the distance to the nearest window sensor's centre, and
  ``r(rho) = sqrt(rho^2 + r0^2) - r0`` a cone with its apex rounded to a
  radius of curvature of ``ROUNDING * min_radius`` (``r0 = ROUNDING
  min_radius k``).
- ``w = ROUNDING min_radius k^2`` (at most `BLEND_MM`) is the cubic blend at
  the dip's rim, which bends by at most ``1 / min_radius`` there
  (`fabrication.blend_width`'s rule).
- ``depth <= 0`` is no dip at all, exactly: every surface without a funnel
  is embedded as it is, so the funnel genes can only add to the search.

Its two genes, the depth (mm) and the slope ``k`` (tan of the cone's
angle), come after the chromosome's genes.  A light guide's gene takes
their place: with ``[ga] guide`` there is no funnel (a guide's cell
reads its light through the guide, not through a window sensor).
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.ga.fabrication import BLEND_MM, soft_plus
from pipeline.ga.sensors import design_sensors

#: Margin over the smallest radius in the apex's rounding and the rim's blend: a
#: funnel at the steepest slope stays within the curvature limit on the grid.
ROUNDING = 1.1


def window_centres(design) -> np.ndarray:
    """Centres ``(k, 2)`` (x, y; mm) of the design's window sensors (k may be 0)."""
    return np.array([s.center for s in design_sensors(design) if s.face == "window"],
                    dtype=np.float64).reshape(-1, 2)


def has_funnel(design) -> bool:
    """Whether the portfolio adds the funnel genes: diffuse light from the window (isotropic or
    Lambertian), a window sensor, and no guide gene.

    A parallel beam's best surfaces focus or resonate, and a guide's light
    reaches a SiPM through the guide, not through a window sensor.
    """
    ga = getattr(design, "ga", None)
    return (design.source.kind in ("isotropic", "lambertian") and not getattr(ga, "guide", False)
            and len(window_centres(design)) > 0)


class FunnelGenes:
    """The funnel's two genes on one grid: their ranges and the dip they make.

    Parameters
    ----------
    design : Design
    x, y : (nx,), (ny,) float, mm
        The optimiser's grid.
    """

    size = 2

    def __init__(self, design, x: np.ndarray, y: np.ndarray):
        X, Y = np.meshgrid(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        centres = window_centres(design)
        self.rho = np.min([np.hypot(X - cx, Y - cy) for cx, cy in centres], axis=0)   # (ny, nx)
        self.depth_max = float(design.box.height)
        self.slope_max = math.tan(math.radians(design.geometry.max_slope))
        self.radius = float(design.geometry.min_radius)

    def clip(self, genes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(depth, slope) ``(P,)`` each, of funnel genes ``(P, 2)``, clipped into their ranges."""
        genes = np.atleast_2d(np.asarray(genes, dtype=np.float64))
        return (np.clip(genes[:, 0], 0.0, self.depth_max), np.clip(genes[:, 1], 0.0, self.slope_max))

    def dip(self, genes: np.ndarray) -> np.ndarray:
        """The height ``(P, ny, nx)`` mm each of funnel genes ``(P, 2)`` takes out of its surface."""
        depth, slope = self.clip(genes)
        out = np.zeros((depth.size,) + self.rho.shape)
        for p in np.flatnonzero(depth > 0):
            k = slope[p]
            r0 = ROUNDING * self.radius * k
            r = np.sqrt(self.rho**2 + r0**2) - r0
            w = min(ROUNDING * self.radius * k * k, BLEND_MM)
            out[p] = soft_plus(depth[p] - w - k * r, w)
        return out

    def scales(self, fraction: float, sigma: float) -> np.ndarray:
        """CMA-ES scales of the two genes: a first step `fraction` of each one's range, for step `sigma`."""
        return fraction * np.array([self.depth_max, self.slope_max]) / sigma
