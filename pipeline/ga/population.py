"""The initial population: spherical sections centred on the detector (paper, Sec. 3).

The sphere's centre is the centre of the sensor on its face: for a window
sensor ``(cx, cy, 0)``, so each individual is a dome over it; for a wall
sensor e.g. ``(0, cy, cz)`` on ``x = 0``, a sphere centred on the wall.  The
reflector is the sphere's upper half ``z = c_z + sqrt(R^2 - (x-c_x)^2 -
(y-c_y)^2)``, outside the sphere the floor, everything clipped into the box.
Radii run geometrically from just over the sensor to the distance from the
centre to the farthest top corner (where the section is the flat top).
"""

from __future__ import annotations

import itertools

import numpy as np


def detector_centre(design) -> np.ndarray:
    """The sensor's centre as a point in the box frame, ``(3,)`` mm."""
    (cu, cv) = design.sensor.center
    w, d = design.box.width, design.box.depth
    return np.array({
        "window": (cu, cv, 0.0), "x0": (0.0, cu, cv), "x1": (w, cu, cv),
        "y0": (cu, 0.0, cv), "y1": (cu, d, cv),
    }[design.sensor.face], dtype=np.float64)


def sphere_radii(design, n: int) -> np.ndarray:
    """``n`` radii (mm), geometric from 1.5 x the sensor half-diagonal to the farthest top corner."""
    c = detector_centre(design)
    su, sv = design.sensor.size
    lo = 1.5 * 0.5 * float(np.hypot(su, sv))
    box = design.box
    corners = np.array(list(itertools.product((0, box.width), (0, box.depth), (box.height,))))
    hi = float(np.max(np.linalg.norm(corners - c, axis=1)))
    if n == 1:
        return np.array([np.sqrt(lo * hi)])
    return np.geomspace(lo, max(hi, lo * 1.01), n)


def sphere_sections(design, x: np.ndarray, y: np.ndarray, radii: np.ndarray,
                    floor: np.ndarray | float = 0.0) -> np.ndarray:
    """Spherical sections centred on the detector, ``(len(radii), ny, nx)`` mm.

    Parameters
    ----------
    x : (nx,) float, mm
    y : (ny,) float, mm
    radii : (n,) float, mm
    floor : float or (ny, nx) float, mm
        Lowest height (outside the sphere, and the clip).
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    radii = np.asarray(radii, dtype=np.float64)
    c = detector_centre(design)
    X, Y = np.meshgrid(x, y)
    r2 = (X - c[0]) ** 2 + (Y - c[1]) ** 2
    inside = radii[:, None, None] ** 2 - r2[None]
    z = np.where(inside > 0, c[2] + np.sqrt(np.maximum(inside, 0.0)), 0.0)
    return np.clip(z, floor, design.box.height)
