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
    return np.stack([np.ones_like(rho)] + [-(rho ** k) for k in range(1, degree + 1)])


def radial_start(design, sensor, floor: float, degree: int = RADIAL_DEGREE) -> np.ndarray:
    """The first profile: vertex at the sensor's top edge, falling 70 % of the way to the floor.

    With the vertex at the top edge the ceiling meets the wall where the
    sensor ends, so no wall above the sensor takes light from it.
    """
    top = min(sensor.center[1] + sensor.size[1] / 2.0, design.box.height)
    genes = np.zeros(degree + 1)
    genes[0] = top
    if degree >= 2:
        genes[2] = 0.7 * max(top - floor, 0.0)
    return genes
