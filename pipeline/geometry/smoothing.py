"""Smoothing the optimiser's heightfield under a stated tolerance.

The GA's surface is a grid of heights with facets, noise and clipped
plateaus that a printer or a mill cannot and should not reproduce: it clips
every node into (floor, box height], so a real optimum has plateaus at the
ceiling and the floor with jumps of several mm between neighbouring nodes.

We fit a penalised bicubic B-spline (one knot per grid node, the integral of the
squared third derivative penalised along x and along y, the
tensor-product "sandwich" smoother), so a quadratic surface (a paraboloid)
is never flattened and the fit has no knot placement of its own to go wrong
(FITPACK's `RectBivariateSpline(s=...)` put a 1e6 mm excursion between the
nodes of one real GA surface).  The penalty is the largest (bisection on
log lambda) for which the departure at the grid nodes has an RMS within
`smoothing_tolerance` and a maximum within `smoothing_max`: the maximum is
reached where the optimiser clipped its surface or jumped steeply, and
rounding those creases is the point.

The result is then clipped to the optimiser's own range [min z, H] (never
above the wall tops, never below the input's lowest node), which only brings
it closer to every node, and a wall sensor that the input leaves uncovered
stays uncovered.  The clip is exact in both exports: the mesh and the STEP
cut the spline's solid with the planes z = H and z = min z.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from pipeline.surface_io import Heightfield

log = logging.getLogger(__name__)

#: Bisection on log(lambda) over [_LOG_LAM_LO, _LOG_LAM_HI], to this resolution.
_LOG_LAM_LO, _LOG_LAM_HI = np.log(1e-8), np.log(1e8)
_LOG_LAM_RESOLUTION = 0.05
_BISECTION_STEPS = 40
#: Order of the derivative penalised: 3 leaves quadratics (x^2, x y^2, ...) unpenalised.
_PENALTY_ORDER = 3
#: A meshed node this close (mm) to a clip plane is moved this far beyond it, so the plane
#: cuts the face cleanly (`stage.mesh_face`).  Snapped onto the plane within 1e-7 mm, a node
#: 1.7e-7 mm above the floor at a wall left an edge of four faces in one zoo part's float32
#: STL; snapped onto it within 1e-5 mm, a row of nodes on the floor between higher ones did
#: the same in another.  10 nm is far below any print or measurement.
SNAP_MM = 1e-5
#: An input that is already buildable is fitted through its nodes to within the first of
#: these (mm) that the fit meets and whose part and STEP pass their checks (`stage.shape`
#: falls back to the next when one fails).  Both are far below any print or mill; a resonance needs
#: the first: arapuca-parallel's part catches 0.9610 fitted to 5 um, 0.98 (its surface's
#: light) fitted to 0.5 um, and a 0.35 mm rounding cost one design 15 % of its light.  The
#: second stays because the stiffer spline of the first broke one zoo part's STEP.
EXACT_FIT_TIGHT_MM = 0.0005
EXACT_FIT_MM = 0.005
EXACT_FITS = (EXACT_FIT_TIGHT_MM, EXACT_FIT_MM)
#: The exact fit aims the rim of a plateau on a clip plane this far beyond the plane (mm),
#: so the spline crosses the plane there instead of touching it: aimed at the plane, the
#: spline ran tangent to the floor and the booleans left slivers (zoo parts whose STL had
#: open edges, and a STEP 28 % short of its STL).
RIM_DIP_MM = 0.05
#: Samples per knot interval at which a wall's spline is checked against a sensor floor
#: (`_raise_to_floors`); a dip between samples is left to `SmoothSurface.raw`, which
#: keeps the wall line within the sensor's span at or above the floor.
FLOOR_SAMPLES = 32


class TensorSpline:
    """z = s(x, y): a tensor-product B-spline (scipy's `tck` layout).

    Attributes
    ----------
    tck : (tx, ty, c) with c flat of shape (len(tx) - kx - 1) * (len(ty) - ky - 1)
    degrees : (kx, ky)
    """

    def __init__(self, tx, ty, coef, kx: int = 3, ky: int = 3):
        from scipy.interpolate import NdBSpline

        self.tck = (np.asarray(tx, np.float64), np.asarray(ty, np.float64),
                    np.ascontiguousarray(coef, np.float64).ravel())
        self.degrees = (int(kx), int(ky))
        self._coef = np.asarray(coef, np.float64)
        self._nd = NdBSpline((self.tck[0], self.tck[1]), self._coef, (kx, ky), extrapolate=False)

    def ev(self, x, y) -> np.ndarray:
        """Values at points (x, y) of any matching shapes, mm."""
        x = np.asanyarray(x, np.float64)
        y = np.asanyarray(y, np.float64)
        xb, yb = np.broadcast_arrays(x, y)
        tx, ty = self.tck[0], self.tck[1]
        pts = np.column_stack([np.clip(xb.ravel(), tx[0], tx[-1]), np.clip(yb.ravel(), ty[0], ty[-1])])
        return self._nd(pts).reshape(xb.shape)

    def slope(self, x, y) -> np.ndarray:
        """|grad s| at points (x, y) of any matching shapes (dimensionless)."""
        xb, yb = np.broadcast_arrays(np.asanyarray(x, np.float64), np.asanyarray(y, np.float64))
        tx, ty = self.tck[0], self.tck[1]
        pts = np.column_stack([np.clip(xb.ravel(), tx[0], tx[-1]), np.clip(yb.ravel(), ty[0], ty[-1])])
        gx, gy = self._nd(pts, nu=(1, 0)), self._nd(pts, nu=(0, 1))
        return np.hypot(gx, gy).reshape(xb.shape)

    def __call__(self, x, y) -> np.ndarray:
        """Values on the grid x (nx,) by y (ny,) as (nx, ny) (RectBivariateSpline's layout)."""
        from scipy.interpolate import BSpline

        x = np.clip(np.asarray(x, np.float64), self.tck[0][0], self.tck[0][-1])
        y = np.clip(np.asarray(y, np.float64), self.tck[1][0], self.tck[1][-1])
        bx = BSpline.design_matrix(x, self.tck[0], self.degrees[0]).toarray()
        by = BSpline.design_matrix(y, self.tck[1], self.degrees[1]).toarray()
        return bx @ self._coef @ by.T


@dataclass(frozen=True)
class SmoothSurface:
    """z = f(x, y): a bicubic spline clipped to [z_lo, z_hi], plus floors.

    Attributes
    ----------
    spline : TensorSpline (or any object with ``ev(x, y)`` and a ``tck``)
    z_lo, z_hi : float, mm
        Clip range (the input's lowest height; the box height).
    floors : tuple of (x0, x1, y0, y1, z) floats, mm
        Rectangles in which the surface is raised to at least z (a wall sensor
        the input leaves uncovered stays uncovered).
    smoothing_factor : float
        The penalty weight lambda (dimensionless: per unit knot spacing).
    """

    spline: object
    z_lo: float
    z_hi: float
    floors: tuple = ()
    smoothing_factor: float = 0.0

    def raw(self, x, y) -> np.ndarray:
        """The spline with the floors, not clipped (the meshed nodes), mm."""
        x = np.asanyarray(x, dtype=np.float64)
        y = np.asanyarray(y, dtype=np.float64)
        z = self.spline.ev(x, y)
        for x0, x1, y0, y1, zf in self.floors:
            inside = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
            z = np.where(inside, np.maximum(z, zf), z)
        return z

    def max_slope_deg(self, x, y) -> float:
        """Steepest slope of the (clipped) surface at the points, degrees from horizontal."""
        X, Y = np.meshgrid(np.asarray(x, np.float64), np.asarray(y, np.float64))
        z = self.spline.ev(X, Y)
        free = (z > self.z_lo) & (z < self.z_hi)
        if not free.any():
            return 0.0
        return float(np.degrees(np.arctan(self.spline.slope(X[free], Y[free]).max())))

    def clip(self, z) -> np.ndarray:
        """Clip heights into [z_lo, z_hi] (what the booleans do to the solid)."""
        return np.clip(z, self.z_lo, self.z_hi)

    def __call__(self, x, y) -> np.ndarray:
        """Heights at points (x, y) (any matching shapes), mm."""
        return self.clip(self.raw(x, y))

    def grid(self, x, y) -> np.ndarray:
        """Heights on the grid x (nx,), y (ny,) as (ny, nx), mm."""
        X, Y = np.meshgrid(np.asarray(x, np.float64), np.asarray(y, np.float64))
        return self(X, Y)


@dataclass(frozen=True)
class SmoothingResult:
    surface: SmoothSurface
    departure_max: float     # mm, at the input's grid nodes
    departure_rms: float     # mm, at the input's grid nodes
    tolerance: float         # mm, RMS bound
    max_allowed: float       # mm, bound on the largest departure
    beyond_tolerance: float = 0.0   # fraction of nodes departing more than `tolerance`
    worst_node: tuple = ()          # (x, y, z optimised, z smoothed) where the departure is largest
    clipped_nodes: dict = None      # {"ceiling": fraction at H, "floor": fraction at min z}
    limited_by: str = "departure bounds"   # what set the penalty: the bounds, or max_slope
    max_slope_deg: float | None = None
    exact: bool = False             # the input was buildable as it is: fitted through its nodes
    exact_fit_mm: float | None = None   # with `exact`: the tolerance the fit met (EXACT_FITS)
    exact_fits_refused: tuple = ()  # tighter tolerances met but refused downstream, with why

    def summary(self) -> dict:
        method = ("penalised bicubic B-spline (a knot per node, integral of the squared 3rd "
                  "derivative penalised along x and along y), largest penalty with RMS and max "
                  "departure at the nodes within bounds, clipped to [min z, H]")
        if self.exact:
            method = ("already buildable (slope and curvature within the limits): the same spline "
                      f"fitted through the nodes to {self.exact_fit_mm:g} mm, the nodes inside plateaus on the clip "
                      "planes left to the planes (the fit may pass beyond them there), the plateaus' rims "
                      f"aimed {RIM_DIP_MM:g} mm beyond them, clipped to [min z, H]")
        return {
            "method": method,
            "exact": self.exact,
            "exact_fit_mm": self.exact_fit_mm,
            "exact_fits_refused": [list(r) for r in self.exact_fits_refused],
            "tolerance_mm": self.tolerance,
            "tolerance_is": "RMS of the departure at the grid nodes",
            "max_allowed_mm": self.max_allowed,
            "smoothing_factor": self.surface.smoothing_factor,
            "max_slope_deg": self.max_slope_deg,
            "limited_by": self.limited_by,
            "bounds_met": bool(self.departure_rms <= self.tolerance + 1e-12
                               and self.departure_max <= self.max_allowed + 1e-12),
            "departure_max_mm": self.departure_max,
            "departure_rms_mm": self.departure_rms,
            "nodes_beyond_tolerance": self.beyond_tolerance,
            "worst_node_mm": list(self.worst_node),
            "clipped_input_nodes": self.clipped_nodes or {},
            "clip_mm": [self.surface.z_lo, self.surface.z_hi],
            "sensor_floors": [list(f) for f in self.surface.floors],
        }


def sensor_floors(design, hf: Heightfield) -> tuple:
    """Rectangles where the surface must stay at or above a wall sensor's top edge.

    One per wall sensor, and only where the input heightfield itself clears
    that sensor along its wall (a design whose optimum covers a sensor is not
    ours to change).
    """
    out = []
    w, d = design.box.width, design.box.depth
    for s in design.sensors:
        if s.face == "window":
            continue
        (cu, cv), (su, sv) = s.center, s.size
        u0, u1, z_top = cu - su / 2, cu + su / 2, cv + sv / 2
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
            continue
        out.append(rect + (float(z_top),))
    return tuple(out)


def refine_nodes(nodes, factor: int) -> np.ndarray:
    """Split each interval of `nodes` into `factor` equal parts."""
    nodes = np.asarray(nodes, np.float64)
    t = np.arange(factor) / factor
    return np.append((nodes[:-1, None] + np.diff(nodes)[:, None] * t).ravel(), nodes[-1])


def _axis_smoother(nodes: np.ndarray):
    """Knots, degree, and (B, L) of the 1-D penalised cubic fit on `nodes` (penalty L^T L)."""
    from scipy.interpolate import BSpline

    k = min(3, nodes.size - 1)
    t = np.r_[[nodes[0]] * k, nodes, [nodes[-1]] * k]
    B = BSpline.design_matrix(nodes, t, k).toarray()
    n = B.shape[1]
    # penalty: the integral of the squared 3rd derivative (exact for a cubic:
    # piecewise constant), whose null space is exactly the quadratics
    order = min(_PENALTY_ORDER, k)
    if order < 1:
        L = np.zeros((1, n))
    else:
        mid = 0.5 * (nodes[1:] + nodes[:-1])
        h = np.diff(nodes)
        eye = np.eye(n)
        d = np.stack([BSpline(t, eye[i], k).derivative(order)(mid) for i in range(n)], 1)  # (m, n)
        L = d * np.sqrt(h)[:, None] * float(np.mean(h)) ** (order - 0.5)    # P = L^T L
    return t, k, B, L


def _raise_to_floors(coef: np.ndarray, tx, ty, floors: tuple, hf: Heightfield,
                     z_lo: float = -np.inf, z_hi: float = np.inf) -> np.ndarray:
    """Raise the wall's coefficients so the spline stays >= each floor along it.

    On a wall, the clamped spline is the 1-D B-spline of that wall's row (or
    column) of coefficients, and only the wall's own nodes see that row.
    Where the spline already stays at or above the floor over the floor's
    span (sampled FLOOR_SAMPLES times per knot interval) nothing changes.
    Else two raises each hold the floor, and the one that moves the wall's
    face least is taken (the spline clipped to [z_lo, z_hi], as the part
    carries it, sampled along the whole wall): every coefficient whose B-spline meets the span
    raised to at least the floor (the convex hull), or each of them raised by
    the spline's shortfall (over the span those B-splines sum to one, so the
    span rises by exactly that).  The hull raise alone, applied whether
    needed or not, reached two cells beyond the span: on fits through the
    optimiser's nodes, which clear the sensor already, it moved wall nodes
    there by up to 0.3 mm, the exact fit missed its tolerance, and the part
    was smoothed instead (by 0.15 mm on one zoo optimum: 9.5 % of a
    resonance's light).  The shortfall alone is no better everywhere: on the
    plane at the sensor's top edge (the diffuse optimum) the exact fit aims
    the lowest nodes, that edge, RIM_DIP_MM below it as a plateau's rim, and
    lifting the row by that shortfall moved the plane's nodes by 0.2 mm (the
    hull: 0.006 mm); on a plane on the sensors' top edge fitted on a coarse
    grid, whose spline runs below the clip plane, the shortfall lifted the
    wall's face 0.4 mm above it between the nodes.
    """
    from scipy.interpolate import BSpline

    def samples(t, lo, hi):
        inner = t[(t > lo) & (t < hi)]
        return np.linspace(lo, hi, FLOOR_SAMPLES * (inner.size + 1) + 1)

    def raised(t, row, lo, hi, zf):
        short = float(zf - BSpline(t, row, 3)(samples(t, lo, hi)).min())
        if short <= 0.0:
            return row
        k = np.arange(row.size)
        hit = (t[k] <= hi) & (t[k + 4] >= lo)
        hull = np.where(hit, np.maximum(row, zf), row)
        uniform = row + short * hit
        wall = samples(t, t[0], t[-1])
        face = np.clip(BSpline(t, row, 3)(wall), z_lo, z_hi)
        return min((hull, uniform),
                   key=lambda r: np.abs(np.clip(BSpline(t, r, 3)(wall), z_lo, z_hi) - face).max())

    coef = coef.copy()
    w, d = float(hf.x[-1]), float(hf.y[-1])
    for x0, x1, y0, y1, zf in floors:
        if x0 == x1 and x0 in (0.0, w):
            i = 0 if x0 == 0.0 else -1
            coef[i] = raised(ty, coef[i], y0, y1, zf)
        elif y0 == y1 and y0 in (0.0, d):
            j = 0 if y0 == 0.0 else -1
            coef[:, j] = raised(tx, coef[:, j], x0, x1, zf)
    return coef


def _wall_slopes(make, best, hf, z, max_slope_deg: float, floors: tuple, reach_mm: float = 0.0):
    """Raise the wall rows of coefficients so the face leaves each wall no steeper than the limit.

    Where the face rises steeply away from a wall, the lip (flush with the
    wall) and the face make a knife edge thinner than any printable wall.
    On a clamped cubic, along each row of coefficients across a wall, the
    slope in the wall's first cell is sum_i c_i B_i'(u); the wall's own
    coefficient c_0 enters with B_0' < 0, so raising it by
    max_u (slope(u) - m) / |B_0'(u)| (m = tan(max_slope), u over the first
    60 % of the cell) makes every row
    no steeper than m there; a row of the along-wall direction is a convex
    combination of rows, so the surface is too.  Nothing changes beyond one
    grid cell from the wall, unless the cells are finer than `reach_mm`
    (the thinnest printable wall): the knife edge is as thin wherever the
    face within that distance of the wall is steeper than 53 degrees, and
    one cell on a fine grid is less (seed 33's zoo box with a user's dome on
    56 x 56 nodes: 0.58 mm cells, 57 degrees at 0.53 mm from the wall, a
    0.59 mm wall).  A row still steeper than the limit within `reach_mm` has
    its coefficients raised, from the last cell within it to the wall, until
    the derivative's coefficients (whose convex hull bounds the slope) are
    no steeper (`_reach_rows`).  Returns (surface, residuals, largest raise
    in mm).
    """
    m = np.tan(np.radians(max_slope_deg))
    tx, ty = best.spline.tck[0], best.spline.tck[1]

    def first_cell(t, nodes, end: int):
        # derivative basis (rising away from the wall is positive) at samples in the wall's first cell
        u = np.linspace(0.0, 0.6, 13)
        if end == 0:
            pts = nodes[0] + u * (nodes[1] - nodes[0])
            sign = 1.0
        else:
            pts = nodes[-1] - u * (nodes[-1] - nodes[-2])
            sign = -1.0
        return _slope_basis(t, pts) * sign          # (samples, n)

    dx0, dx1 = first_cell(tx, hf.x, 0), first_cell(tx, hf.x, -1)
    dy0, dy1 = first_cell(ty, hf.y, 0), first_cell(ty, hf.y, -1)
    lift = {"max": 0.0}

    def raise_rows(c, d, wall):
        # c: (n_across, n_along) with the wall's coefficient at index `wall`
        slope = d @ c                                  # (samples, n_along)
        w = -d[:, wall]                               # > 0: raising c_wall lowers the slope
        need = np.where(w[:, None] > 1e-12, (slope - m) / np.maximum(w[:, None], 1e-12), 0.0)
        delta = np.maximum(need.max(axis=0), 0.0)
        c[wall, :] += delta
        return float(delta.max())

    reach_x = [r for end in (0, -1) if (r := _reach_rows(tx, hf.x, end, reach_mm, m))]
    reach_y = [r for end in (0, -1) if (r := _reach_rows(ty, hf.y, end, reach_mm, m))]

    def wall_lift(c):
        c = c.copy()
        most = 0.0
        for _ in range(2):  # corners: both walls
            most = max(most, raise_rows(c, dx0, 0), raise_rows(c, dx1, -1))
            most = max([most] + [r(c) for r in reach_x])
            ct = c.T.copy()
            most = max(most, raise_rows(ct, dy0, 0), raise_rows(ct, dy1, -1))
            most = max([most] + [r(ct) for r in reach_y])
            c = ct.T.copy()
        lift["max"] = max(lift["max"], most)
        return c

    surf, res = make(best.smoothing_factor, raise_floors=bool(floors), wall_lift=wall_lift)
    return surf, res, lift["max"]


def _slope_basis(t, pts: np.ndarray) -> np.ndarray:
    """(samples, n): the first derivative at `pts` of each of the n cubic B-splines on knots t."""
    from scipy.interpolate import BSpline

    eye = np.eye(len(t) - 4)
    return np.stack([BSpline(t, row, 3).derivative(1)(pts) for row in eye], 1)


def _reach_rows(t, nodes: np.ndarray, end: int, reach_mm: float, m: float):
    """raise(c) -> mm for the wall at `end` of one axis, or None where one cell covers reach_mm.

    c: (n_across, n_along), the coefficients across this wall in its rows.
    Rows whose slope, rising away from the wall, exceeds m anywhere from 60 %
    of the first cell (where the wall's own raise stops looking) to reach_mm
    from the wall are swept: for i from the last cell starting within reach,
    down to the wall, c_i = max(c_i, c_{i+1} - m (t_{i+4} - t_{i+1}) / 3), so
    every derivative coefficient there, hence the slope, is at most m.  Other
    rows, and every row on a grid whose first cell covers reach, are left as
    they are.  Returns the largest raise.
    """
    span = abs(nodes[1] - nodes[0]) if end == 0 else abs(nodes[-1] - nodes[-2])
    if len(t) - len(nodes) != 6 or reach_mm <= 0.6 * span:   # not a clamped cubic, or one cell covers it
        return None
    # the wall at index 0, distances from it increasing (the far wall mirrored)
    tw = t - t[0] if end == 0 else (t[-1] - t)[::-1]
    cells = int(np.searchsorted(np.unique(tw), reach_mm, side="left"))   # cells starting within reach
    last = min(cells + 1, len(tw) - 6)            # derivative coefficients 0..last shape those cells
    pts = np.linspace(0.6 * span, reach_mm, 25)
    d = _slope_basis(tw, pts)                     # (samples, n)
    gap = m * (tw[4:4 + last + 1] - tw[1:1 + last + 1]) / 3.0        # c_{i+1} - c_i allowed, i = 0..last

    def raise_(c):
        cw = c if end == 0 else c[::-1]
        steep = (d @ cw).max(axis=0) > m              # (n_along,): rows too steep within reach
        if not steep.any():
            return 0.0
        before = cw[:, steep].copy()
        rows = before.copy()
        for i in range(last, -1, -1):
            rows[i] = np.maximum(rows[i], rows[i + 1] - gap[i])
        cw[:, steep] = rows
        return float((rows - before).max())

    return raise_


def is_buildable(hf: Heightfield, z_hi: float, max_slope_deg: float | None,
                 min_radius: float | None) -> bool:
    """True when the grid is within the slope and curvature limits as it is (nothing to smooth).

    The optimiser's own surfaces are (`pipeline.ga.fabrication`); the GA's rough
    ones are not.  Nodes on the clip planes (its lowest height, the box top)
    are cut by planes, so they do not count as curvature.
    """
    from pipeline.geometry.limits import max_curvature, max_slope

    if max_slope_deg is None or min_radius is None or min_radius <= 0:
        return False
    z = np.asarray(hf.z, np.float64)
    slope = float(max_slope(z, hf.x, hf.y)[0])
    if slope > 1.05 * np.tan(np.radians(max_slope_deg)):
        return False
    return float(max_curvature(z, hf.x, hf.y, float(z.min()), z_hi)[0]) <= 1.0 / min_radius


def _separable_maker(hf: Heightfield, z: np.ndarray, z_lo: float, z_hi: float, floors: tuple,
                     target: np.ndarray | None = None):
    """make(lam, raise_floors, wall_lift) -> (SmoothSurface, residuals at the nodes): the tensor fit.

    The spline is fitted to `target` (default `z`); the residuals are the clipped
    surface's departures from `z`.
    """
    fit = z if target is None else target
    ax = _axis_smoother(np.asarray(hf.x, np.float64))
    ay = _axis_smoother(np.asarray(hf.y, np.float64))

    def operator(a, lam: float) -> np.ndarray:
        # least squares on [B; sqrt(lam) L] (stable where B^T B + lam P is not), plus a
        # tiny ridge: n + 2 coefficients for n nodes, so lam -> 0 stays well posed
        B, L = a[2], a[3]
        n = B.shape[1]
        M = np.vstack([B, np.sqrt(lam) * L, 1e-6 * np.eye(n)])
        return np.linalg.pinv(M)[:, :B.shape[0]]

    def make(lam: float, raise_floors: bool = False, wall_lift=None):
        Ax, Ay = operator(ax, lam), operator(ay, lam)
        coef = Ax @ fit.T @ Ay.T                                          # (ncx, ncy)
        if wall_lift is not None:
            coef = wall_lift(coef)
        if raise_floors:
            coef = _raise_to_floors(coef, ax[0], ay[0], floors, hf, z_lo, z_hi)
        spline = TensorSpline(ax[0], ay[0], coef, ax[1], ay[1])
        surf = SmoothSurface(spline, z_lo, float(z_hi), tuple(floors), float(lam))
        res = surf.grid(hf.x, hf.y) - z
        return surf, res

    return make


def _largest_penalty(make, ok):
    """The fit with the largest penalty (bisection on log lambda) whose residuals pass `ok`.

    The least-penalised fit when none passes (and a warning).
    """
    lo, hi = _LOG_LAM_LO, _LOG_LAM_HI
    best, best_res = make(float(np.exp(lo)))
    if not ok(best_res):
        log.warning("the least-smoothed fit departs %.3g mm rms / %.3g mm max",
                    np.sqrt(np.mean(best_res**2)), np.abs(best_res).max())
    top, top_res = make(float(np.exp(hi)))
    if ok(top_res):
        return top, top_res
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        surf, res = make(float(np.exp(mid)))
        if ok(res):
            best, best_res, lo = surf, res, mid
        else:
            hi = mid
        if hi - lo < _LOG_LAM_RESOLUTION:
            break
    return best, best_res


def plateau(on_plane: np.ndarray) -> np.ndarray:
    """The inside of a clipped plateau: nodes of a ``(ny, nx)`` mask whose 8 neighbours are in it too.

    Only these are censored (the spline may pass beyond the clip plane
    there; the clip makes them flat).  The plateau's rim is fitted
    (`rim_targets`), which pins the crease where the optimiser's grid has
    it: with the rim free too, the spline dove below the floor past it, the
    crease moved up to 0.37 mm into the foot of a dome, and that zoo part
    caught 5.7 % more light than the surface it was made from.  An isolated
    node on a clip plane (a paraboloid's corner) is fitted like any other.
    Beyond the grid's edge counts as on the plane.
    """
    m = np.asarray(on_plane, dtype=bool)
    pad = np.pad(m, 1, constant_values=True)
    inside = m.copy()
    ny, nx = m.shape
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            inside &= pad[dy:dy + ny, dx:dx + nx]
    return inside


def _has_neighbour(m: np.ndarray) -> np.ndarray:
    nb = np.zeros_like(m)
    nb[1:, :] |= m[:-1, :]
    nb[:-1, :] |= m[1:, :]
    nb[:, 1:] |= m[:, :-1]
    nb[:, :-1] |= m[:, 1:]
    return nb


def rim_targets(z: np.ndarray, z_lo: float, z_hi: float) -> np.ndarray:
    """The exact fit's node targets: `z`, the rim of each clip-plane plateau RIM_DIP_MM beyond its plane.

    The rim: nodes on the plane with a neighbour on it, not inside (`plateau`).
    Clipped, the surface is on the plane there again, so every node's
    departure is unchanged.
    """
    z = np.asarray(z, dtype=np.float64)
    target = z.copy()
    for on, sign in ((z <= z_lo + 1e-9, -1.0), (z >= z_hi - 1e-9, 1.0)):
        rim = on & _has_neighbour(on) & ~plateau(on)
        target[rim] += sign * RIM_DIP_MM
    return target


def _exact_fit(hf: Heightfield, z: np.ndarray, z_lo: float, z_hi: float, floors: tuple,
               fit_mm: float = EXACT_FIT_MM):
    """Fit an already buildable surface through its nodes: (SmoothSurface, residuals) or None.

    Without plateaus on the clip planes, the tensor fit with the largest
    penalty that keeps every node within `fit_mm`.  With them,
    `_censored_fit`.  Either aims at `rim_targets`.
    """
    top = plateau(z >= z_hi - 1e-9)
    bottom = plateau(z <= z_lo + 1e-9)
    target = rim_targets(z, z_lo, z_hi)
    if top.any() or bottom.any():
        return _censored_fit(hf, z, z_lo, z_hi, floors, top, bottom, target, fit_mm)

    def within(res) -> bool:
        return np.abs(res).max() <= fit_mm

    make = _separable_maker(hf, z, z_lo, z_hi, floors, target)
    fit = lambda lam: make(lam, raise_floors=bool(floors))  # noqa: E731
    if not within(fit(float(np.exp(_LOG_LAM_LO)))[1]):
        return None   # even the least penalty misses: the caller tries the next tolerance
    surf, res = _largest_penalty(fit, within)
    return (surf, res) if within(res) else None


def solve_spd(A, b: np.ndarray) -> np.ndarray:
    """x with A x = b, for a sparse symmetric positive definite `A` (csc).

    SuperLU in its symmetric mode: a minimum-degree ordering on A + A^T,
    pivots on the diagonal, no row search.  On a 255 x 255-node face
    (66,049 unknowns, a 2-core AMD EPYC) 4.99 s a solve against 23.65 s for
    the same ordering with partial pivoting; residuals alike (6e-14), the
    coefficients within 1.5e-7 mm of each other
    (benchmarks/censored_fit_solve.py, docs/geometry.md).
    """
    from scipy.sparse.linalg import splu

    return splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                options=dict(SymmetricMode=True)).solve(b)


def _censored_fit(hf: Heightfield, z: np.ndarray, z_lo: float, z_hi: float, floors: tuple,
                  top: np.ndarray, bottom: np.ndarray, target: np.ndarray,
                  fit_mm: float = EXACT_FIT_MM):
    """The smoothest spline through the free nodes within `fit_mm`, clip-plane nodes censored.

    A plateau node (`top` / `bottom`, ``(ny, nx)`` masks) at the box top (or
    the lowest height) only asks the spline to be at or above (below) that
    plane there: the plane cuts the part, so the
    spline may run beyond it.  Such nodes get no weight unless the fit would
    break that; then they join the fit (a few passes of an active set).
    The penalty is the largest (bisection on log lambda) that keeps every
    free node within `fit_mm`.  Returns (SmoothSurface, residuals) or
    None if even the least penalty misses (the caller then smooths).
    """
    import scipy.sparse as sp

    ax = _axis_smoother(np.asarray(hf.x, np.float64))
    ay = _axis_smoother(np.asarray(hf.y, np.float64))
    Bx, Lx = sp.csr_matrix(ax[2]), sp.csr_matrix(ax[3])
    By, Ly = sp.csr_matrix(ay[2]), sp.csr_matrix(ay[3])
    ncx, ncy = Bx.shape[1], By.shape[1]
    B = sp.kron(Bx, By, format="csr")                     # rows: ix * ny + iy (z.T raveled)
    P = (sp.kron(Lx.T @ Lx, sp.identity(ncy)) + sp.kron(sp.identity(ncx), Ly.T @ Ly)).tocsr()
    ridge = 1e-10 * sp.identity(ncx * ncy, format="csr")
    target = np.asarray(target, np.float64).T.ravel()    # the fit's node targets (`rim_targets`)
    top, bottom = top.T.ravel(), bottom.T.ravel()          # the plateaus, in the fit's node order
    censored = top | bottom

    def surface(coef: np.ndarray, lam: float):
        if floors:
            coef = _raise_to_floors(coef, ax[0], ay[0], floors, hf, z_lo, z_hi)
        surf = SmoothSurface(TensorSpline(ax[0], ay[0], coef, ax[1], ay[1]), z_lo, float(z_hi),
                             tuple(floors), lam)
        return surf, surf.grid(hf.x, hf.y) - z

    if censored.all():
        # One flat plane (every node inside a plateau): with nothing free to fit, the ridge
        # alone set the spline, to z = 0, and only the sensor floors lifted it back to the
        # plane. Clipped, the face was right, but the STEP's clip boolean cut a spline far
        # below the plane that touched it at one wall and came out empty: a flat reflector
        # at a wall sensor's top edge (the diffuse optimum) lost 61-80 % of its STEP volume
        # and was refused. The spline is the plane itself (the B-splines sum to one), and
        # every penalty keeps it, so the largest is reported.
        return surface(np.full((ncx, ncy), float(target[0])), float(np.exp(_LOG_LAM_HI)))

    def fit(lam: float, weight: np.ndarray):
        W = sp.diags(weight)
        A = (B.T @ W @ B + lam * P + ridge).tocsc()   # the ridge keeps A definite where no node weighs
        coef = solve_spd(A, B.T @ (weight * target)).reshape(ncx, ncy)
        return coef, B @ coef.ravel()

    def attempt(lam: float):
        weight = (~censored).astype(np.float64)
        for _ in range(8):
            coef, s = fit(lam, weight)
            broken = (top & (s < z_hi - fit_mm)) | (bottom & (s > z_lo + fit_mm))
            broken &= weight == 0
            if not broken.any():
                break
            weight[broken] = 1.0
        free = weight > 0
        ok = not free.any() or np.abs(s - target)[free].max() <= fit_mm
        return ok, coef

    lo, hi = _LOG_LAM_LO, _LOG_LAM_HI
    ok, coef = attempt(float(np.exp(lo)))
    if not ok:
        return None
    best_lam = float(np.exp(lo))
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        good, c = attempt(float(np.exp(mid)))
        if good:
            coef, best_lam, lo = c, float(np.exp(mid)), mid
        else:
            hi = mid
        if hi - lo < 4 * _LOG_LAM_RESOLUTION:
            break
    return surface(coef, best_lam)


def smooth_heightfield(hf: Heightfield, tolerance: float, z_hi: float,
                       floors: tuple = (), max_departure: float | None = None,
                       max_slope_deg: float | None = None,
                       min_radius: float | None = None,
                       exact_fits: tuple = EXACT_FITS,
                       wall_reach: float = 0.0) -> SmoothingResult:
    """Fit the smoothest P-spline whose node departures meet both bounds.

    Parameters
    ----------
    hf : Heightfield
        The optimised surface (validated: inside the box).
    tolerance : float, mm
        Largest RMS of f(x_i, y_j) - z_ij over the nodes.
    z_hi : float, mm
        The box height (the surface never rises above it).
    floors : tuple
        See `SmoothSurface.floors`.
    max_departure : float, mm, or None (= tolerance: every node within it)
        Largest |f(x_i, y_j) - z_ij| at any node.
    max_slope_deg : float or None
        Steepest the smoothed face may be (degrees from horizontal).  It wins
        over the departure bounds: where they allow only a steeper fit, the
        penalty grows until the slope is met, and the departures (then beyond
        their bounds) are reported as they are, with ``limited_by``.
    min_radius : float or None, mm
        With `max_slope_deg`: an input already within both limits (the
        optimiser's surfaces) is not smoothed but fitted through its nodes
        (`_censored_fit`), since smoothing it could only move it off its
        optimum.
    exact_fits : tuple of mm
        The node tolerances that fit tries, tightest first (`EXACT_FITS`).
    wall_reach : float, mm
        With `max_slope_deg`: how far from each wall the smoothed face is held
        to it (the thinnest printable wall); one grid cell at least
        (`_wall_slopes`).
    """
    z = np.asarray(hf.z, np.float64)
    max_departure = float(tolerance if max_departure is None else max_departure)
    z_lo = float(z.min())
    clipped = {"ceiling": float(np.mean(z >= z_hi - 1e-9)), "floor": float(np.mean(z <= z_lo + 1e-9))}
    make = _separable_maker(hf, z, z_lo, z_hi, floors)
    buildable = is_buildable(hf, z_hi, max_slope_deg, min_radius)
    for fit_mm in exact_fits if buildable else ():
        exact = _exact_fit(hf, z, z_lo, z_hi, floors, fit_mm)
        if exact is not None:
            surf, res = exact
            dep = np.abs(res)
            j, i = np.unravel_index(int(np.argmax(dep)), dep.shape)
            return SmoothingResult(
                surf, float(dep.max()), float(np.sqrt(np.mean(res**2))), float(tolerance), max_departure,
                float(np.mean(dep > tolerance)),
                (float(hf.x[i]), float(hf.y[j]), float(z[j, i]), float(z[j, i] + res[j, i])), clipped,
                "already buildable: fitted through the nodes", max_slope_deg, exact=True,
                exact_fit_mm=float(fit_mm))

    def ok(res) -> bool:
        return np.sqrt(np.mean(res**2)) <= tolerance and np.abs(res).max() <= max_departure

    best, best_res = _largest_penalty(make, ok)
    limited_by = "departure bounds"
    if max_slope_deg is not None:
        best, best_res, raised = _wall_slopes(make, best, hf, z, max_slope_deg, floors, wall_reach)
        if raised:
            limited_by = f"departure bounds; max_slope at the walls (raised {raised:.3g} mm at most)"
    if floors and max_slope_deg is None:  # the sensor floors, reported in the departures
        best, best_res = make(best.smoothing_factor, raise_floors=True)
    dep = np.abs(best_res)
    j, i = np.unravel_index(int(np.argmax(dep)), dep.shape)
    return SmoothingResult(
        best, float(dep.max()), float(np.sqrt(np.mean(best_res**2))), float(tolerance), max_departure,
        float(np.mean(dep > tolerance)),
        (float(hf.x[i]), float(hf.y[j]), float(z[j, i]), float(z[j, i] + best_res[j, i])), clipped,
        limited_by, max_slope_deg)
