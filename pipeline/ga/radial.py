"""Radial profiles about a wall sensor's foot point: a directed beam's own family.

A ceiling that is rotationally symmetric about a vertical axis through the
sensor's foot (the point of the window below the sensor, on its wall)
keeps every photon of a vertical beam in the vertical plane through its
start and that axis: the mirror window and the ceiling keep each photon's
angular momentum about the axis (zero), so every photon, wherever it
starts, travels towards the foot and arrives on the wall within the
sensor's width, until a wall breaks the symmetry.  What is left to the
surface is the height at which the photons arrive, set by the radial
profile ``z(r)`` alone: a one-dimensional problem, whatever the box.  On
designs/arapuca-parallel.toml a cubic profile with its vertex at the
sensor's top edge catches 0.98 of the beam, where the portfolio without
radial runs reached 0.91-0.95 (docs/optimizer.md).

The profile is ``z = z0 - (c1 rho + c2 rho^2 + ... )`` with
``rho = r / reach`` (reach: the farthest window point from the foot), so
every gene is a height in mm.  The portfolio searches these genes and
traces each candidate as its least-squares image in the fine Legendre
chromosome (`LegendreChromosome.encode` of the basis), so what a radial run returns is a fine
chromosome's surface like every other candidate.
"""

from __future__ import annotations

import numpy as np

from pipeline import libm

from pipeline.ga.sensors import design_sensors, sensor_point

#: Highest power of rho in the profile: a cubic (the quadratic is the coarse search's
#: paraboloid; the cubic term lets the rim bend away from it).
RADIAL_DEGREE = 3


def wall_sensors(design) -> list:
    """The design's sensors on a wall (a window sensor's radial profile is the paraboloid)."""
    return [s for s in design_sensors(design) if s.face != "window"]


def foot_point(box, sensor) -> tuple[float, float]:
    """Where the sensor's wall meets the window, below the sensor's centre: ``(x, y)`` mm."""
    p = sensor_point(box, sensor)
    return float(p[0]), float(p[1])


def radial_basis(design, sensor, x: np.ndarray, y: np.ndarray, degree: int = RADIAL_DEGREE) -> np.ndarray:
    """The profile's basis on the grid, ``(degree + 1, ny, nx)``: ``1, -rho, -rho^2, ...``."""
    X, Y = np.meshgrid(np.asarray(x, np.float64), np.asarray(y, np.float64))
    fx, fy = foot_point(design.box, sensor)
    r = np.hypot(X - fx, Y - fy)
    rho = r / max(float(r.max()), 1e-12)
    return np.stack([np.ones_like(rho)] + [-libm.power(rho, k) for k in range(1, degree + 1)])


#: The scan's ranges of the quadratic and cubic terms, as fractions of the drop from the
#: sensor's top edge (where the ceiling meets the wall as the sensor ends, so no wall above
#: the sensor takes light from it) to the floor: profiles that fall to the floor at the rim
#: (c2 + c3 = 1), that bow above the straight fall or below it, and that rise again
#: (c2 < 0) -- every shape a vertex at the top edge and a smooth crown (no cone term) allow.
SCAN_QUADRATIC = (-0.5, 1.5)
SCAN_CUBIC = (-1.0, 1.0)


def radial_scan(design, sensor, floor: float, levels: int) -> np.ndarray:
    """The profiles a radial scan traces, ``(levels**2, 4)``: vertex at the sensor's top edge,
    no cone term, the quadratic and cubic terms on a ``levels x levels`` grid (quadratic major).

    A directed beam's resonances are narrow ridges in these two terms (on
    two zoo designs the best cells of a 41 x 41 scan lay in two groups along
    which ``c3`` falls as ``c2`` grows), so a grid finds them where one
    CMA-ES run from one start follows the first slope it meets
    (docs/optimizer.md, "Radial scan").
    """
    top = min(sensor.center[1] + sensor.size[1] / 2.0, design.box.height)
    drop = max(top - floor, 0.0)
    c2 = np.linspace(*SCAN_QUADRATIC, levels) * drop
    c3 = np.linspace(*SCAN_CUBIC, levels) * drop
    Q, C = np.meshgrid(c2, c3, indexing="ij")
    genes = np.zeros((levels * levels, RADIAL_DEGREE + 1))
    genes[:, 0] = top
    genes[:, 2] = Q.ravel()
    genes[:, 3] = C.ravel()
    return genes
