"""The back of the part: an offset along the normal, or a flat back.

The offset back is the upper envelope of balls of radius `thickness` centred
on the optical face (a grey-scale dilation with a hemispherical structuring
element).  Every point of it lies exactly `thickness` from the optical face,
measured along the face's normal where the face is smooth, and it never
folds over itself where the face curves faster than 1/thickness (a naive
point-plus-normal offset does).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Dilation sample spacing as a fraction of the thickness (error ~ (1/6)^2 t / 8).
_SAMPLES_PER_THICKNESS = 6


@dataclass(frozen=True)
class OffsetBack:
    """z = back(x, y): an interpolating bicubic spline through the dilated back.

    One smooth function that both exports use: the mesh samples it, the STEP
    holds it exactly (`export_step.spline_to_geom`).
    """

    spline: object
    thickness: float
    lift: float = 0.0    # mm added so the spline never comes closer than thickness

    def __call__(self, x, y) -> np.ndarray:
        return self.spline.ev(np.asanyarray(x, np.float64), np.asanyarray(y, np.float64)) + self.lift

    def grid(self, x, y) -> np.ndarray:
        X, Y = np.meshgrid(np.asarray(x, np.float64), np.asarray(y, np.float64))
        return self(X, Y)


def offset_back(surface, rect: tuple[float, float, float, float], thickness: float,
                spacing: float) -> OffsetBack:
    """The back surface at `thickness` mm along the normal above `surface`.

    Parameters
    ----------
    surface : callable f(x, y) -> z, mm (the smoothed optical face)
    rect : (x0, x1, y0, y1), mm, where the back is needed (inside the face's domain)
    thickness : float, mm
    spacing : float, mm, node spacing of the back spline
    """
    from scipy.interpolate import RectBivariateSpline, RegularGridInterpolator
    from scipy.ndimage import grey_dilation

    x0, x1, y0, y1 = rect
    step = thickness / _SAMPLES_PER_THICKNESS
    pad = thickness  # the dilation needs the face up to one thickness beyond rect
    nx = max(int(np.ceil((x1 - x0 + 2 * pad) / step)) + 1, 2)
    ny = max(int(np.ceil((y1 - y0 + 2 * pad) / step)) + 1, 2)
    xs = np.linspace(x0 - pad, x1 + pad, nx)
    ys = np.linspace(y0 - pad, y1 + pad, ny)
    X, Y = np.meshgrid(xs, ys)
    z = surface(X, Y)
    hx, hy = xs[1] - xs[0], ys[1] - ys[0]
    rx, ry = int(np.ceil(thickness / hx)), int(np.ceil(thickness / hy))
    dx, dy = np.meshgrid(np.arange(-rx, rx + 1) * hx, np.arange(-ry, ry + 1) * hy)
    r2 = thickness**2 - dx**2 - dy**2
    footprint = r2 >= 0
    cap = np.sqrt(np.where(footprint, r2, 0.0))
    dilated = grey_dilation(z, footprint=footprint, structure=cap, mode="nearest")
    fine = RegularGridInterpolator((ys, xs), dilated, method="linear")
    gx = np.linspace(x0, x1, max(int(np.ceil((x1 - x0) / spacing)) + 1, 4))
    gy = np.linspace(y0, y1, max(int(np.ceil((y1 - y0) / spacing)) + 1, 4))
    GX, GY = np.meshgrid(gx, gy)
    zg = fine(np.stack([GY, GX], axis=-1))
    spline = RectBivariateSpline(gx, gy, zg.T, kx=3, ky=3, s=0)
    # Between its nodes the spline may dip under the envelope, and the envelope
    # of balls on samples dips between them by at most (spacing along the
    # face)^2 / (8 t): lift the back by both, so it is never nearer than t.
    inside = np.ix_((ys >= y0) & (ys <= y1), (xs >= x0) & (xs <= x1))
    below = dilated[inside] - spline.ev(X[inside], Y[inside])
    gy, gx = np.gradient(z, hy, hx)
    along = max(hx, hy) ** 2 * (1.0 + float((gx**2 + gy**2).max()))
    lift = max(0.0, float(below.max())) + along / (8.0 * thickness)
    return OffsetBack(spline, float(thickness), float(lift))


def measured_thickness(face_pts: np.ndarray, back_pts: np.ndarray, bound: float = np.inf) -> float:
    """Smallest distance from any back point to the face samples, mm.

    face_pts, back_pts : (n, 3) float, mm.  The face samples must be dense
    (spacing << thickness); the estimate errs high by under spacing^2 / (8 t).
    bound : distances beyond it are not searched (the answer is then inf).
    """
    from scipy.spatial import cKDTree

    d, _ = cKDTree(face_pts).query(back_pts, k=1, distance_upper_bound=bound)
    return float(d.min())
