"""The initial population: spherical sections centred on the detector (paper, Sec. 3).

The sphere's centre is the centre of the sensor on its face: for a window
sensor ``(cx, cy, 0)``, so each individual is a dome over it; for a wall
sensor e.g. ``(0, cy, cz)`` on ``x = 0``, a sphere centred on the wall.  The
reflector is the sphere's upper half ``z = c_z + sqrt(R^2 - (x-c_x)^2 -
(y-c_y)^2)``, outside the sphere the floor, everything clipped into the box.
Radii run geometrically from just over the sensor to the distance from the
centre to the farthest top corner (where the section is the flat top).

``focused`` (an option, `[ga] initial = "focused"`): a concave spherical
mirror brings a beam parallel to its axis to a focus R/2 from its vertex,
not at its centre.  So each sphere's centre is put R/2 *below* the
detector's centre, ``c = s - (0, 0, R/2)``: the vertex is R/2 above the
detector, which is the sphere's paraxial focus, and near the axis the cap
``z = s_z - R/2 + sqrt(R^2 - rho^2)`` equals the paraboloid
``s_z + f - rho^2 / (4 f)`` with f = R/2 to second order.  Radii run from the
smallest focal length whose vertex is inside the box to the largest
(vertex at the box top), and past it (clipped flat tops), geometrically.
"""

from __future__ import annotations

import itertools

import numpy as np

from pipeline import libm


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
    return libm.geomspace(lo, max(hi, lo * 1.01), n)


def focused_radii(design, n: int) -> np.ndarray:
    """``n`` radii (mm) of spheres focused on the detector (`focused_sections`).

    From ``R = 2 f_min`` with ``f_min = 0.4 x`` the largest window distance from
    the detector's axis (a steeper mirror would leave the box at the walls)
    to ``R = 2 (height - s_z)`` (vertex at the box top), the upper 20 % of the
    family beyond it (flatter caps, clipped at the top).
    """
    s = detector_centre(design)
    box = design.box
    corners = np.array(list(itertools.product((0, box.width), (0, box.depth))))
    rho = float(np.max(np.linalg.norm(corners - s[:2], axis=1)))
    hi = 2.0 * max(box.height - s[2], 1e-3)
    lo = min(2.0 * 0.4 * rho, 0.8 * hi)
    if n == 1:
        return np.array([hi])
    return libm.geomspace(lo, hi * 1.5, n)


def plane_heights(design, floor: np.ndarray | float, n: int) -> np.ndarray:
    """``n`` heights (mm) of flat planes, evenly from the lowest allowed to the box top.

    The lowest is the top of the height floor (which keeps a wall sensor
    uncovered): for the isotropic ARAPUCA cell a plane just above the sensor
    beats the flat top by 15 % (docs/results.md), so the initial population
    should hold planes at every height, not only the flat top.
    """
    lo = float(np.max(floor))
    hi = design.box.height
    if n == 1:
        return np.array([hi])
    return np.linspace(min(lo, hi), hi, n)


def focused_sections(design, x: np.ndarray, y: np.ndarray, radii: np.ndarray,
                     floor: np.ndarray | float = 0.0) -> np.ndarray:
    """Spherical caps with their paraxial focus on the detector, ``(len(radii), ny, nx)`` mm.

    The centre of the sphere of radius R is ``R/2`` below the detector's
    centre, so its vertex (R/2 above the detector) focuses a beam along +z
    onto it.  Clipped into ``[floor, height]`` like `sphere_sections`.
    """
    return _caps(design, x, y, radii, floor, focused=True)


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
    return _caps(design, x, y, radii, floor, focused=False)


def _caps(design, x, y, radii, floor, focused: bool) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    radii = np.asarray(radii, dtype=np.float64)
    c = detector_centre(design)
    X, Y = np.meshgrid(x, y)
    r2 = (X - c[0]) ** 2 + (Y - c[1]) ** 2
    cz = c[2] - (radii / 2.0 if focused else 0.0 * radii)
    inside = radii[:, None, None] ** 2 - r2[None]
    z = np.where(inside > 0, cz[:, None, None] + np.sqrt(np.maximum(inside, 0.0)), 0.0)
    return np.clip(z, floor, design.box.height)
