"""The design's sensors as the optimiser sees them: one or several, each with a centre point.

A design holds ``sensors`` (several ``[[sensor]]`` tables) or, in files
written before several sensors existed, the one ``sensor``; the optimiser's
families and bounds treat every sensor alike.
"""

from __future__ import annotations

import numpy as np


def design_sensors(design) -> tuple:
    """Every sensor of `design`, as a tuple."""
    sensors = getattr(design, "sensors", None)
    if sensors:
        return tuple(sensors)
    return (design.sensor,)


def sensor_point(box, sensor) -> np.ndarray:
    """The sensor's centre as a point in the box frame, ``(3,)`` mm."""
    cu, cv = sensor.center
    w, d = box.width, box.depth
    return np.array({
        "window": (cu, cv, 0.0), "x0": (0.0, cu, cv), "x1": (w, cu, cv),
        "y0": (cu, 0.0, cv), "y1": (cu, d, cv),
    }[sensor.face], dtype=np.float64)
