"""From a decoded grid to a valid reflector: heights in (0, height], sensor uncovered.

The chromosome itself is unconstrained; every decoded grid is clipped
node-wise to ``[floor, height]``.  For each sensor on a wall, the floor on that
wall's nodes (over the sensor's span, widened by one node each side) is the
sensor's top edge, so the reflector never hangs in front of a sensor.  With a
light guide the floor is at least a hair above the guide's top face.
"""

from __future__ import annotations

import numpy as np

#: Gap kept between the guide's top face and the reflector, as a fraction of
#: the box height (the tracers refuse a reflector touching the guide).
GUIDE_CLEARANCE = 1e-3


def height_floor(design, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Lowest allowed height at each node, ``(ny, nx)`` mm.

    ``design.surface.floor * height`` everywhere, and above the guide's top
    face (by GUIDE_CLEARANCE of the box height) when there is a guide; on a
    wall holding sensors, at least each sensor's top edge over its span.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    height = design.box.height
    lowest = design.surface.floor * height
    guide = getattr(design, "guide", None)
    if guide is not None:
        lowest = max(lowest, guide.top + GUIDE_CLEARANCE * height)
    floor = np.full((y.size, x.size), min(lowest, height))
    for sensor in getattr(design, "sensors", (design.sensor,)):
        face = sensor.face
        if face == "window":
            continue
        (cu, cv), (su, sv) = sensor.center, sensor.size
        top = min(cv + sv / 2, height)
        along = y if face in ("x0", "x1") else x
        step = np.max(np.diff(along))
        span = (along >= cu - su / 2 - step) & (along <= cu + su / 2 + step)
        if face == "x0":
            floor[span, 0] = np.maximum(floor[span, 0], top)
        elif face == "x1":
            floor[span, -1] = np.maximum(floor[span, -1], top)
        elif face == "y0":
            floor[0, span] = np.maximum(floor[0, span], top)
        else:
            floor[-1, span] = np.maximum(floor[-1, span], top)
    return floor


def clip_heights(z: np.ndarray, floor: np.ndarray, height: float) -> np.ndarray:
    """Clip grids ``(..., ny, nx)`` node-wise into ``[floor, height]`` (a new array)."""
    return np.clip(np.asarray(z, dtype=np.float64), floor, float(height))
