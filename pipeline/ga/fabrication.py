"""Fabrication limits as part of the search space: what the geometry stage can build.

The optimiser should only propose reflectors that `pipeline shape` turns
into a part without changing them, so the geometry stage's limits are
limits of the search (`[geometry]` settings, shared with the geometry stage):

- **Height range.** Every node lies in ``[floor, height]``: the floor is
  ``surface.floor * height`` above the window (the part never touches it),
  the box top the wall height.  Both are planes the geometry stage cuts
  exactly (booleans with ``z = min z`` and ``z = H``), so a surface clipped
  there is built as it is.
- **Sensor clearance.**  A reflector hanging in front of a wall sensor
  covers it.  Over the sensor's span along its wall, widened by
  ``geometry.sensor_clearance`` on each side, and that deep into the box,
  the surface stays above the sensor's top edge; away from that zone the
  bound falls at the steepest printable slope (``geometry.max_slope``): a
  skirt.  The surface is the smooth maximum of the candidate and the skirt
  (blend width `BLEND_MM`), not a crease: a crease is what the geometry
  stage's smoothing rounds off, and a resonant design can lose most of its
  light to a rounded crease (measured: a 0.4 mm step of the old, node-wise
  sensor bound rounded by 0.35 mm cost a 0.995 design 15 %).
- **Steepest slope** (``geometry.max_slope``, degrees from horizontal) and
  **tightest curve** (``geometry.min_radius``, mm), measured on the grid
  (`pipeline.geometry.limits`).  A candidate that breaks them is not changed
  behind the optimiser's back but scored: it ranks below every buildable
  one, by how far it breaks them (`violation`), and is not traced.

All lengths in mm, box frame (DESIGN.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from pipeline import libm
from pipeline.ga.sensors import design_sensors
from pipeline.geometry.limits import max_curvature, max_slope

#: Width (mm) of the rounding of a skirt's own edges, and the widest blend between a
#: candidate and a skirt: a radius of curvature of a few mm, which the geometry
#: stage's spline (a knot per grid node) follows.
BLEND_MM = 3.0
#: Slope allowance over the limit, so a surface lying on a skirt (built at the
#: limit) is buildable.
SLOPE_ALLOWANCE = 1.05
#: Gap kept between a light guide's top face and the reflector, as a fraction of
#: the box height (the tracers refuse a reflector touching the guide).
GUIDE_CLEARANCE = 1e-3


def soft_max(a: np.ndarray, b: np.ndarray, width) -> np.ndarray:
    """A smooth maximum of `a` and `b`: >= both, exactly the larger where they differ by
    `width` (a number or an array; 0: the plain maximum) or more (the cubic blend)."""
    width = np.asarray(width, dtype=np.float64)
    safe = np.where(width > 0, width, 1.0)
    h = np.where(width > 0, np.maximum(width - np.abs(a - b), 0.0) / safe, 0.0)
    return np.maximum(a, b) + libm.power(h, 3.0) * width / 6.0   # libm: the same bits on any CPU


def blend_width(a: np.ndarray, b: np.ndarray, x: np.ndarray, y: np.ndarray, radius: float) -> np.ndarray:
    """Per node, the blend of `a` and `b` whose curvature stays within 1/`radius`.

    The cubic blend of two surfaces meeting with a slope jump s over a width w
    curves by about s^2 / w: so w = radius * s^2 (at most BLEND_MM), 0 where
    they meet at the same slope.  `FabricationLimits.project` computes this,
    and `soft_max` with it, in one loop (`_blend_skirt`); this is the definition.
    """
    gax, gay = np.gradient(a, x, y, axis=(-1, -2))
    gbx, gby = np.gradient(b, x, y, axis=(-1, -2))
    jump2 = (gax - gbx) ** 2 + (gay - gby) ** 2
    return np.minimum(max(radius, 1.0) * jump2, BLEND_MM)


def _gradient_weights(nodes: np.ndarray) -> tuple:
    """np.gradient's weights along one axis (edge order 1), for `_blend_skirt`:
    (uniform, 2 * spacing, a, b, c, first spacing, last spacing).

    Exactly the quantities numpy forms, so the loop reproduces its gradient to
    the bit: a uniform axis (every spacing equal) takes the central
    difference over ``2 * spacing``, another the weights a, b, c of
    ``a f[i-1] + b f[i] + c f[i+1]``.
    """
    h = np.diff(np.asarray(nodes, dtype=np.float64))
    h1, h2 = h[:-1], h[1:]
    uniform = bool((h == h[0]).all())
    a = -h2 / (h1 * (h1 + h2))
    b = (h2 - h1) / (h1 * h2)
    c = h1 / (h2 * (h1 + h2))
    return uniform, 2.0 * h[0], a, b, c, h[0], h[-1]


@njit(cache=True, parallel=True)
def _blend_skirt(z, skirt, gsx, gsy, ux, twox, ax, bx, cx, x0, xn, uy, twoy, ay, by, cy, y0, yn,
                 scale, blend_mm):
    """`soft_max(z, skirt, blend_width(z, skirt, x, y, radius))` of a (P, ny, nx) stack.

    The optimiser projects every candidate (a population per step): as numpy
    expressions this took about a fifteenth of a wall-sensor design's default run
    (`python benchmarks/optimize_profile.py`, docs/benchmarks.md).  One pass
    per node, each operation numpy's (no fastmath): the same heights to the
    bit (tests/test_prepare_loops.py).
    `gsx`, `gsy`: the skirt's np.gradient; `scale`: max(radius, 1).
    """
    n, ny, nx = z.shape
    out = np.empty_like(z)
    for r in prange(n * ny):
        p = r // ny
        j = r - p * ny
        for i in range(nx):
            if i == 0:
                gx = (z[p, j, 1] - z[p, j, 0]) / x0
            elif i == nx - 1:
                gx = (z[p, j, i] - z[p, j, i - 1]) / xn
            elif ux:
                gx = (z[p, j, i + 1] - z[p, j, i - 1]) / twox
            else:
                gx = ax[i - 1] * z[p, j, i - 1] + bx[i - 1] * z[p, j, i] + cx[i - 1] * z[p, j, i + 1]
            if j == 0:
                gy = (z[p, 1, i] - z[p, 0, i]) / y0
            elif j == ny - 1:
                gy = (z[p, j, i] - z[p, j - 1, i]) / yn
            elif uy:
                gy = (z[p, j + 1, i] - z[p, j - 1, i]) / twoy
            else:
                gy = ay[j - 1] * z[p, j - 1, i] + by[j - 1] * z[p, j, i] + cy[j - 1] * z[p, j + 1, i]
            ex = gx - gsx[j, i]
            ey = gy - gsy[j, i]
            width = min(scale * (ex * ex + ey * ey), blend_mm)
            a = z[p, j, i]
            b = skirt[j, i]
            h = max(width - abs(a - b), 0.0) / width if width > 0 else 0.0
            # away from the skirt h is 0 and so is the cubic: the power (most of the
            # cost) only where it adds something; max(a, b) + 0.0 is max(a, b)
            out[p, j, i] = max(a, b) + h ** 3.0 * width / 6.0 if h > 0.0 else max(a, b)
    return out


def soft_plus(t: np.ndarray, width: float) -> np.ndarray:
    """A smooth max(t, 0): `soft_max(t, 0, width)`."""
    return soft_max(np.asarray(t, dtype=np.float64), 0.0, width)


@dataclass(frozen=True)
class FabricationLimits:
    """The buildable heightfields on one grid.

    Attributes
    ----------
    x, y : (nx,), (ny,) float, mm
        Grid nodes.
    floor : float, mm
        Lowest height anywhere.
    skirts : (k, ny, nx) float, mm
        The lower bound in front of each wall sensor (k may be 0).
    height : float, mm
        Highest height: the box top.
    max_slope : float
        tan of the steepest allowed slope.
    min_radius : float, mm
        Smallest allowed radius of curvature (0: unlimited).
    """

    x: np.ndarray
    y: np.ndarray
    floor: float
    skirts: np.ndarray
    height: float
    max_slope: float
    min_radius: float

    @classmethod
    def from_design(cls, design, x: np.ndarray, y: np.ndarray) -> "FabricationLimits":
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        g = design.geometry
        slope = math.tan(math.radians(g.max_slope))
        skirts = sensor_skirts(design, x, y, g.sensor_clearance, slope)
        floor = design.surface.floor * design.box.height
        guide = getattr(design, "guide", None)
        if guide is not None:  # the reflector stays above the light guide (issue 9)
            floor = max(floor, guide.top + GUIDE_CLEARANCE * design.box.height)
        return cls(x, y, float(floor), skirts, float(design.box.height), slope, float(g.min_radius))

    @property
    def lower(self) -> np.ndarray:
        """Lowest height each node can take, ``(ny, nx)`` mm (floor and skirts)."""
        low = np.full((self.y.size, self.x.size), self.floor)
        for skirt in self.skirts:
            low = np.maximum(low, skirt)
        return np.minimum(low, self.height)

    def project(self, z: np.ndarray, floor=None) -> np.ndarray:
        """Heights ``(..., ny, nx)``: the smooth maximum with each skirt, clipped to [floor, height].

        `floor` (mm; broadcast against `z`, e.g. ``(P, 1, 1)``) replaces the
        design's: a candidate that moves the light guide has its own.
        """
        z = np.asarray(z, dtype=np.float64)
        if len(self.skirts):
            shape = z.shape
            z = np.ascontiguousarray(z.reshape((-1,) + shape[-2:]))
            wx, wy = _gradient_weights(self.x), _gradient_weights(self.y)
            scale = max(self.min_radius, 1.0)
            for skirt in self.skirts:
                gsx, gsy = np.gradient(skirt, self.x, self.y, axis=(-1, -2))
                z = _blend_skirt(z, skirt, gsx, gsy, *wx, *wy, scale, BLEND_MM)
            z = z.reshape(shape)
        return np.clip(z, self.floor if floor is None else floor, self.height)

    def violation(self, z: np.ndarray, floor=None) -> np.ndarray:
        """How far each projected grid ``(P, ny, nx)`` breaks the slope and curvature limits, ``(P,)``.

        0 for a buildable surface; else the excess slope (tan) plus the excess
        curvature (1/mm) times the box height, so both weigh alike.
        """
        z = np.asarray(z, dtype=np.float64)
        if z.ndim == 2:
            z = z[None]
        excess = np.maximum(max_slope(z, self.x, self.y) - SLOPE_ALLOWANCE * self.max_slope, 0.0)
        if self.min_radius > 0:
            low = self.floor if floor is None else np.reshape(floor, (-1, 1, 1))
            k = max_curvature(z, self.x, self.y, low, self.height)
            excess = excess + self.height * np.maximum(k - 1.0 / self.min_radius, 0.0)
        return excess


def sensor_skirts(design, x: np.ndarray, y: np.ndarray, clearance: float, slope: float) -> np.ndarray:
    """The lower bound in front of each wall sensor, ``(k, ny, nx)`` mm.

    The sensor's top edge over the zone `clearance` wide around the sensor
    along its wall and `clearance` deep into the box, falling away from the
    zone at the slope limit `slope` (tan), its edge rounded over `BLEND_MM`.
    """
    box = design.box
    X, Y = np.meshgrid(np.asarray(x, np.float64), np.asarray(y, np.float64))
    skirts = []
    for sensor in design_sensors(design):
        if sensor.face == "window":
            continue
        (cu, cv), (su, sv) = sensor.center, sensor.size
        top = min(cv + sv / 2.0, box.height)
        if sensor.face in ("x0", "x1"):
            depth_in = X if sensor.face == "x0" else box.width - X
            along = Y
        else:
            depth_in = Y if sensor.face == "y0" else box.depth - Y
            along = X
        zone_along = np.abs(along - cu) - (su / 2.0 + clearance)
        zone_wall = depth_in - clearance
        # distance to the zone (0 inside); soft_plus(dist - BLEND_MM) is 0 up to the zone's
        # edge and grows as dist^3 past it: the skirt is exactly the top edge over the
        # zone and falls away from it smoothly, at the slope limit from BLEND_MM out
        dist = np.hypot(np.maximum(zone_along, 0.0), np.maximum(zone_wall, 0.0))
        skirts.append(top - slope * soft_plus(dist - BLEND_MM, BLEND_MM))
    return np.array(skirts, dtype=np.float64).reshape(-1, *X.shape)
