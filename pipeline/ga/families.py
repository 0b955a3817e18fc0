"""Physically motivated starting surfaces for any box, any sensor and any source.

The portfolio optimiser screens these before it searches (`portfolio.py`).
Each family answers "what must a ceiling do to send the light to this
sensor?" for one kind of answer:

- **planes** at every allowed height.  For isotropic and Lambertian light a
  flat mirror keeps each photon's angle to the window, so the cavity's
  height is what matters; on the ARAPUCA cells measured so far the best
  plane is the lowest that leaves the sensor uncovered (docs/results.md).
- **paraboloids over each sensor.**  A parallel beam meets a paraboloid
  ``z = z0 - r^2 / (4 f)`` with its axis through the sensor's foot point and
  goes to its focus ``z0 - f`` on that axis.  For a window sensor the focus
  on the sensor is the antenna's optimum (``z0 = f``); for a wall sensor the
  axis stands on the wall below the sensor and the focus is the sensor or,
  after bounces on the mirror window, one of its images at ``-z_s``,
  ``-z_s - 2 H ...``: the family spans vertex heights and focal lengths
  (both curvatures, along and across the wall, independently), so it holds
  those foci and the multi-bounce resonances between them, where every
  photon reaches the sensor after the same few bounces.
- **tilted planes** falling away from each wall sensor: a wedge turns a
  parallel beam a little more towards the wide end at every bounce, so
  light walks along the window towards the sensor's wall.
- **random quadratics**, a Latin hypercube over the coarse chromosome: what
  no physical argument above thought of.

Every member is a quadratic (or a plane), so it is exact in the Legendre
chromosome of degree 2 per axis (`LegendreChromosome(nx, ny, 3)`) that the
search starts in.  Heights in mm on the optimiser's grid, before the
fabrication limits are applied.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline import libm
from pipeline.ga.sensors import design_sensors, sensor_point


@dataclass(frozen=True)
class Family:
    """Starting surfaces: names ``(n,)`` and heights ``(n, ny, nx)`` mm."""

    names: tuple
    z: np.ndarray


def plane_family(design, lowest: float, n: int) -> Family:
    """``n`` flat planes, evenly from `lowest` to the box height, and one at each wall sensor's top edge."""
    H = design.box.height
    heights = np.linspace(min(lowest, H), H, n) if n > 1 else np.array([H])
    tops = [min(s.center[1] + s.size[1] / 2.0, H) for s in design_sensors(design) if s.face != "window"]
    heights = np.unique(np.concatenate([heights, tops]))
    n = heights.size
    z = np.broadcast_to(heights[:, None, None], (n, 1, 1))
    return Family(tuple(f"plane {h:.3g} mm" for h in heights), np.asarray(z, dtype=np.float64))


def _foot(box, sensor) -> tuple[float, float, str]:
    """The sensor's foot point on the window plane and the axis along its wall ('x', 'y' or '')."""
    p = sensor_point(box, sensor)
    along = {"window": "", "x0": "y", "x1": "y", "y0": "x", "y1": "x"}[sensor.face]
    return float(p[0]), float(p[1]), along


def paraboloid_family(design, x: np.ndarray, y: np.ndarray, n_vertex: int, n_focal: int) -> Family:
    """Paraboloids ``z = z0 - (dx^2 / (4 fx) + dy^2 / (4 fy))`` over each sensor's foot point.

    Vertex heights from the sensor's top edge (wall sensors; a window sensor:
    a quarter of the box height) to the box top; focal lengths geometric from
    a quarter of the box height to ten times the farthest window distance,
    the two axes independently (for a window sensor, the same along both,
    plus the focused ones ``z0 = f``).
    """
    box = design.box
    H = box.height
    X, Y = np.meshgrid(np.asarray(x, np.float64), np.asarray(y, np.float64))
    names, surfaces = [], []
    for k, sensor in enumerate(design_sensors(design)):
        sx, sy, along = _foot(box, sensor)
        reach = float(np.max(np.hypot(X - sx, Y - sy)))
        focal = libm.geomspace(0.25 * H, 10.0 * reach, n_focal)
        if sensor.face == "window":
            z0s = np.linspace(0.25 * H, H, n_vertex)
            pairs = [(f, f) for f in focal]
        else:
            top = min(sensor.center[1] + sensor.size[1] / 2.0, H)
            z0s = np.linspace(top, H, n_vertex)
            pairs = [(fa, fb) for fa in focal for fb in focal]
        r2x, r2y = (X - sx) ** 2, (Y - sy) ** 2
        for z0 in z0s:
            for fa, fb in pairs:
                fx, fy = (fa, fb) if along in ("", "x") else (fb, fa)
                surfaces.append(z0 - r2x / (4 * fx) - r2y / (4 * fy))
                names.append(f"paraboloid s{k} z0 {z0:.3g} f {fx:.3g}/{fy:.3g} mm")
        if sensor.face == "window":
            # focus on the sensor: from the shortest focal length that keeps the
            # farthest corner above the window (f = reach / 2) to the box top
            for f in libm.geomspace(min(0.5 * reach, H), H, 12):
                surfaces.append(f - (r2x + r2y) / (4 * f))
                names.append(f"focused paraboloid s{k} f {f:.3g} mm")
    return Family(tuple(names), np.array(surfaces, dtype=np.float64).reshape(-1, *X.shape))


def wedge_family(design, x: np.ndarray, y: np.ndarray, n_tilt: int) -> Family:
    """Planes through the box top at each wall sensor's wall, falling away from it.

    Drops over the box from 5 % to 80 % of the height (both directions:
    falling away from and towards the sensor's wall).
    """
    box = design.box
    H = box.height
    X, Y = np.meshgrid(np.asarray(x, np.float64), np.asarray(y, np.float64))
    names, surfaces = [], []
    for k, sensor in enumerate(design_sensors(design)):
        if sensor.face == "window":
            continue
        dist = {"x0": X, "x1": box.width - X, "y0": Y, "y1": box.depth - Y}[sensor.face]
        span = float(dist.max())
        for drop in libm.geomspace(0.05, 0.8, n_tilt) * H:
            surfaces.append(H - drop * dist / span)
            names.append(f"wedge s{k} falling {drop:.3g} mm away")
            surfaces.append(H - drop * (1 - dist / span))
            names.append(f"wedge s{k} falling {drop:.3g} mm towards")
    return Family(tuple(names), np.array(surfaces, dtype=np.float64).reshape(-1, *X.shape))


def random_quadratics(chromosome, height: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` genes of the degree-2 Legendre chromosome, a Latin hypercube.

    The mean height uniform over (0, H], every other coefficient over
    +-H/2 (a Legendre term swings by twice its amplitude across the box).
    """
    G = chromosome.size
    cells = (rng.permuted(np.tile(np.arange(n), (G, 1)), axis=1).T + rng.random((n, G))) / n
    genes = (cells - 0.5) * height
    genes[:, 0] = cells[:, 0] * height
    return genes


def starting_surfaces(design, x: np.ndarray, y: np.ndarray, lowest: float) -> Family:
    """Every deterministic family for `design` on the grid, concatenated."""
    parts = [plane_family(design, lowest, 12),
             paraboloid_family(design, x, y, n_vertex=4, n_focal=6),
             wedge_family(design, x, y, n_tilt=4)]
    shape = (np.asarray(y).size, np.asarray(x).size)
    names = sum((p.names for p in parts), ())
    z = np.concatenate([np.broadcast_to(p.z, (len(p.names),) + shape) for p in parts if p.names])
    return Family(names, z)
