"""The trap as numbers: what both tracers need from a design.

The numba kernels take the scene as one float64 vector, `Scene.params`, with
the layout of the `P_*` indices below, so no jitclass is needed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Surface ids, also the sensor face codes (DESIGN.md face names in this order).
WINDOW, X0, X1, Y0, Y1, REFLECTOR = 0, 1, 2, 3, 4, 5
FACE_CODES = {"window": WINDOW, "x0": X0, "x1": X1, "y0": Y0, "y1": Y1}
SOURCE_CODES = {"parallel": 0, "isotropic": 1, "lambertian": 2}

# Indices into Scene.params.
P_WIDTH, P_DEPTH, P_HEIGHT = 0, 1, 2
P_FACE, P_U0, P_U1, P_V0, P_V1 = 3, 4, 5, 6, 7
P_SOURCE, P_MAXREF = 8, 9
P_R_REFLECTOR, P_R_WALLS, P_R_WINDOW, P_SENSOR_EFF = 10, 11, 12, 13
N_PARAMS = 14


@dataclass(frozen=True)
class Scene:
    """Box (mm), sensor rectangle on its face, source kind and optics.

    Attributes
    ----------
    width, depth, height : float, mm
    face : str
        "window" | "x0" | "x1" | "y0" | "y1".
    rect : (u0, u1, v0, v1) floats, mm
        The sensor rectangle in the face's own (u, v): window (x, y);
        x0/x1 (y, z); y0/y1 (x, z).
    source : str
        "parallel" | "isotropic" | "lambertian".
    max_reflections : int
    r_reflector, r_walls, r_window : float
        Survival probability per reflection on each kind of surface.
    sensor_efficiency : float
        Probability that a photon reaching the sensor is detected.
    """

    width: float
    depth: float
    height: float
    face: str
    rect: tuple[float, float, float, float]
    source: str
    max_reflections: int = 50
    r_reflector: float = 1.0
    r_walls: float = 1.0
    r_window: float = 1.0
    sensor_efficiency: float = 1.0

    @classmethod
    def from_design(cls, design) -> "Scene":
        (cu, cv), (su, sv) = design.sensor.center, design.sensor.size
        refl = design.optics.reflectivity
        return cls(
            width=design.box.width, depth=design.box.depth, height=design.box.height,
            face=design.sensor.face,
            rect=(cu - su / 2, cu + su / 2, cv - sv / 2, cv + sv / 2),
            source=design.source.kind,
            max_reflections=design.optics.max_reflections,
            r_reflector=refl.reflector, r_walls=refl.walls, r_window=refl.window,
            sensor_efficiency=design.sensor.efficiency,
        )

    @property
    def params(self) -> np.ndarray:
        p = np.zeros(N_PARAMS, dtype=np.float64)
        p[P_WIDTH], p[P_DEPTH], p[P_HEIGHT] = self.width, self.depth, self.height
        p[P_FACE] = FACE_CODES[self.face]
        p[P_U0], p[P_U1], p[P_V0], p[P_V1] = self.rect
        p[P_SOURCE] = SOURCE_CODES[self.source]
        p[P_MAXREF] = self.max_reflections
        p[P_R_REFLECTOR], p[P_R_WALLS], p[P_R_WINDOW] = self.r_reflector, self.r_walls, self.r_window
        p[P_SENSOR_EFF] = self.sensor_efficiency
        return p

    def replace(self, **changes) -> "Scene":
        import dataclasses
        return dataclasses.replace(self, **changes)
