"""From a decoded grid to a valid reflector: heights in (0, height], sensor uncovered.

The chromosome itself is unconstrained; every decoded grid is clipped
node-wise to ``[floor, height]``.  For a sensor on a wall, the floor on that
wall's nodes (over the sensor's span, widened by one node each side) is the
sensor's top edge, so the reflector never hangs in front of the sensor.
"""

from __future__ import annotations

import numpy as np


def height_floor(design, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Lowest allowed height at each node, ``(ny, nx)`` mm.

    ``design.surface.floor * height`` everywhere; on the wall holding the
    sensor, at least the sensor's top edge over its span.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    height = design.box.height
    floor = np.full((y.size, x.size), design.surface.floor * height)
    face = design.sensor.face
    if face == "window":
        return floor
    (cu, cv), (su, sv) = design.sensor.center, design.sensor.size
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
