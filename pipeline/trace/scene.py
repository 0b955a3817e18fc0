"""The trap as numbers: what every tracer needs from a design.

`Scene` holds the box, the sensors, the source and the optics as plain
Python attributes (what an engine outside numba, e.g. Geant4, reads).  The
numba engines take the same scene packed into one float64 vector,
`Scene.params`, laid out by the `P_*` indices below, so no jitclass is
needed.  The vector has a fixed head, then one block of `SENSOR_STRIDE`
numbers per sensor from `P_SENSORS`, then the dichroic's transmission table
(angles in degrees, then the probabilities) at the offset `params[P_TABLE]`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

# Surface ids, also the sensor face codes (DESIGN.md face names in this order).
WINDOW, X0, X1, Y0, Y1, REFLECTOR, GUIDE_BOTTOM, GUIDE_TOP = 0, 1, 2, 3, 4, 5, 6, 7
#: Photon regions: the cavity medium below the guide (the whole cavity when
#: there is none), inside the guide, the cavity medium above the guide.
LOW, GUIDE, HIGH = 0, 1, 2
FACE_CODES = {"window": WINDOW, "x0": X0, "x1": X1, "y0": Y0, "y1": Y1}
SOURCE_CODES = {"parallel": 0, "isotropic": 1, "lambertian": 2, "guide": 3}
WINDOW_CODES = {"mirror": 0, "dichroic": 1}

#: Start height of the window sources above the window, mm: a hair above
#: z = 0 so that no engine reports the window a photon sits on (halved when a
#: guide lies lower still).
START_Z = 1e-4

# Indices into Scene.params: the head.
P_WIDTH, P_DEPTH, P_HEIGHT = 0, 1, 2
P_SOURCE, P_MAXREF, P_START_Z = 3, 4, 5
P_R_REFLECTOR, P_R_WALLS, P_R_WINDOW = 6, 7, 8
P_D_REFLECTOR, P_D_WALLS, P_D_WINDOW = 9, 10, 11
P_WINDOW_KIND, P_MEDIUM_INDEX = 12, 13
P_GUIDE, P_G_BOTTOM, P_G_TOP, P_G_INDEX, P_G_ATTENUATION = 14, 15, 16, 17, 18
P_N_SENSORS, P_TABLE, P_TABLE_N = 19, 20, 21
#: First sensor block; sensor k's numbers start at P_SENSORS + SENSOR_STRIDE * k.
P_SENSORS = 24
#: Offsets inside a sensor block.
S_FACE, S_U0, S_U1, S_V0, S_V1, S_EFFICIENCY, S_REFLECTIVITY = 0, 1, 2, 3, 4, 5, 6
SENSOR_STRIDE = 8


@dataclass(frozen=True)
class SceneSensor:
    """One photosensor: an axis-aligned rectangle on a face.

    face : "window" | "x0" | "x1" | "y0" | "y1"
    rect : (u0, u1, v0, v1), mm, in the face's own (u, v): window (x, y);
        x0/x1 (y, z); y0/y1 (x, z).
    efficiency : probability that a photon reaching it is detected (PDE).
    reflectivity : probability that a photon reaching it and not detected is
        reflected specularly (else it is absorbed).
    """

    face: str
    rect: tuple[float, float, float, float]
    efficiency: float = 1.0
    reflectivity: float = 0.0


@dataclass(frozen=True)
class SceneGuide:
    """The light guide: a slab bottom < z < top across the whole box (mm)."""

    bottom: float
    top: float
    index: float
    attenuation_length: float = math.inf


@dataclass(frozen=True)
class Scene:
    """Box (mm), sensors, source kind and optics.

    Attributes
    ----------
    width, depth, height : float, mm
    sensors : tuple of SceneSensor
        At least one; detections are counted per sensor, in this order.
    source : str
        "parallel" | "isotropic" | "lambertian" (from the window) | "guide".
    max_reflections : int
        Reflections a photon may make; the next one loses it (every
        reflection counts: surfaces, sensors, the guide's faces).
    r_reflector, r_walls, r_window : float
        Survival probability per reflection on each kind of surface.
    diffuse_reflector, diffuse_walls, diffuse_window : float
        Fraction of the reflections on that kind that are Lambertian.
    window : str
        "mirror" | "dichroic".
    transmission : tuple of (angle_deg, T)
        The dichroic's transmission table (angles in the cavity medium).
    medium_index : float
        Refractive index of the cavity medium.
    guide : SceneGuide or None
    """

    width: float
    depth: float
    height: float
    sensors: tuple[SceneSensor, ...]
    source: str
    max_reflections: int = 50
    r_reflector: float = 1.0
    r_walls: float = 1.0
    r_window: float = 1.0
    diffuse_reflector: float = 0.0
    diffuse_walls: float = 0.0
    diffuse_window: float = 0.0
    window: str = "mirror"
    transmission: tuple[tuple[float, float], ...] = ()
    medium_index: float = 1.0
    guide: SceneGuide | None = None

    def __post_init__(self):
        if not self.sensors:
            raise ValueError("a scene needs at least one sensor")
        if self.source == "guide" and self.guide is None:
            raise ValueError('source "guide" needs a guide')
        if self.window == "dichroic" and len(self.transmission) < 2:
            raise ValueError("a dichroic window needs its transmission table")

    @classmethod
    def from_design(cls, design) -> "Scene":
        o = design.optics
        g = design.guide
        return cls(
            width=design.box.width, depth=design.box.depth, height=design.box.height,
            sensors=tuple(SceneSensor(s.face, s.rect, s.efficiency, s.reflectivity)
                          for s in design.sensors),
            source=design.source.kind,
            max_reflections=o.max_reflections,
            r_reflector=o.reflectivity.reflector, r_walls=o.reflectivity.walls,
            r_window=o.reflectivity.window,
            diffuse_reflector=o.diffuse.reflector, diffuse_walls=o.diffuse.walls,
            diffuse_window=o.diffuse.window,
            window=o.window.kind,
            transmission=tuple((float(a), float(t)) for a, t in o.window.transmission),
            medium_index=o.medium_index,
            guide=None if g is None else SceneGuide(g.bottom, g.top, g.index, g.attenuation_length),
        )

    # -- the first sensor, for call sites written for one -------------------
    @property
    def face(self) -> str:
        return self.sensors[0].face

    @property
    def rect(self) -> tuple[float, float, float, float]:
        return self.sensors[0].rect

    @property
    def sensor_efficiency(self) -> float:
        return self.sensors[0].efficiency

    @property
    def n_sensors(self) -> int:
        return len(self.sensors)

    @property
    def params(self) -> np.ndarray:
        n_table = len(self.transmission)
        table_at = P_SENSORS + SENSOR_STRIDE * len(self.sensors)
        p = np.zeros(table_at + 2 * n_table, dtype=np.float64)
        p[P_WIDTH], p[P_DEPTH], p[P_HEIGHT] = self.width, self.depth, self.height
        p[P_SOURCE] = SOURCE_CODES[self.source]
        p[P_MAXREF] = self.max_reflections
        start_z = START_Z
        if self.guide is not None:
            start_z = min(START_Z, 0.5 * self.guide.bottom)
        p[P_START_Z] = start_z
        p[P_R_REFLECTOR], p[P_R_WALLS], p[P_R_WINDOW] = self.r_reflector, self.r_walls, self.r_window
        p[P_D_REFLECTOR], p[P_D_WALLS], p[P_D_WINDOW] = (self.diffuse_reflector, self.diffuse_walls,
                                                         self.diffuse_window)
        p[P_WINDOW_KIND] = WINDOW_CODES[self.window]
        p[P_MEDIUM_INDEX] = self.medium_index
        if self.guide is not None:
            g = self.guide
            p[P_GUIDE] = 1.0
            p[P_G_BOTTOM], p[P_G_TOP], p[P_G_INDEX] = g.bottom, g.top, g.index
            p[P_G_ATTENUATION] = g.attenuation_length
        else:
            p[P_G_BOTTOM] = p[P_G_TOP] = np.inf
            p[P_G_INDEX] = self.medium_index
            p[P_G_ATTENUATION] = np.inf
        p[P_N_SENSORS] = len(self.sensors)
        for k, s in enumerate(self.sensors):
            b = P_SENSORS + SENSOR_STRIDE * k
            p[b + S_FACE] = FACE_CODES[s.face]
            p[b + S_U0], p[b + S_U1], p[b + S_V0], p[b + S_V1] = s.rect
            p[b + S_EFFICIENCY] = s.efficiency
            p[b + S_REFLECTIVITY] = s.reflectivity
        p[P_TABLE] = table_at
        p[P_TABLE_N] = n_table
        for k, (angle, t) in enumerate(self.transmission):
            p[table_at + k] = angle
            p[table_at + n_table + k] = t
        return p

    def replace(self, **changes) -> "Scene":
        return dataclasses.replace(self, **changes)
