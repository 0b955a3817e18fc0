"""The design file (TOML): load, validate, and hold it as plain data.

The contract keys (`name`, `[box]`, `[sensor]`, `[source]`, `[optics]`) are
defined in DESIGN.md; stage sections (`[surface]`, `[ga]`, `[geometry]`,
`[export]`, `[verify]`) are declared by their stages and all optional.
Every mistake is a `DesignError` naming the file and the dotted key.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.errors import DesignError
from pipeline.schema import (
    at_least,
    in_range,
    length,
    one_of,
    parse_section,
    positive,
    setting,
)
from pipeline.ga.settings import GASettings, SurfaceSettings
from pipeline.geometry.settings import ExportSettings, GeometrySettings
from pipeline.verify.settings import VerifySettings

FACES = ("window", "x0", "x1", "y0", "y1")
SOURCES = ("parallel", "isotropic", "lambertian")


@dataclass(frozen=True)
class Box:
    width: float = setting(check=positive, doc="window extent along x, mm")
    depth: float = setting(check=positive, doc="window extent along y, mm")
    height: float = setting(check=positive, doc="wall height, mm: the reflector lies in (0, height]")


@dataclass(frozen=True)
class Sensor:
    face: str = setting(check=one_of(*FACES), doc="face holding the sensor")
    center: tuple[float, ...] = setting(check=length(2), doc="centre in the face's (u, v), mm")
    size: tuple[float, ...] = setting(check=length(2, positive), doc="extent along (u, v), mm")
    efficiency: float = setting(1.0, in_range(0.0, 1.0), "probability that a photon reaching the sensor is detected (else absorbed)")


@dataclass(frozen=True)
class Source:
    kind: str = setting(check=one_of(*SOURCES), doc="parallel (+z) | isotropic (upper hemisphere) | lambertian")


@dataclass(frozen=True)
class Reflectivity:
    reflector: float = setting(1.0, in_range(0.0, 1.0), "survival probability per reflection on the reflector")
    walls: float = setting(1.0, in_range(0.0, 1.0), "same, on the four walls")
    window: float = setting(1.0, in_range(0.0, 1.0), "same, on the window (the dichroic filter)")


@dataclass(frozen=True)
class Optics:
    max_reflections: int = setting(50, at_least(0), "a photon still undetected after this many reflections is lost")
    reflectivity: Reflectivity = field(default_factory=Reflectivity)


@dataclass(frozen=True)
class Design:
    """A validated design.  `path` is the file it came from (for messages)."""

    name: str
    box: Box
    sensor: Sensor
    source: Source
    optics: Optics = field(default_factory=Optics)
    surface: SurfaceSettings = field(default_factory=SurfaceSettings)
    ga: GASettings = field(default_factory=GASettings)
    geometry: GeometrySettings = field(default_factory=GeometrySettings)
    export: ExportSettings = field(default_factory=ExportSettings)
    verify: VerifySettings = field(default_factory=VerifySettings)
    path: str = "<design>"

    def replace(self, **changes) -> "Design":
        return dataclasses.replace(self, **changes)

    def sensor_face_extent(self) -> tuple[float, float]:
        """Size of the sensor's face along its (u, v) axes, mm."""
        return face_extent(self.box, self.sensor.face)


#: Stage sections, each optional: name -> declaring dataclass.
STAGE_SECTIONS = {
    "surface": SurfaceSettings,
    "ga": GASettings,
    "geometry": GeometrySettings,
    "export": ExportSettings,
    "verify": VerifySettings,
}
CONTRACT_SECTIONS = ("box", "sensor", "source", "optics")
TOP_KEYS = ("name",) + CONTRACT_SECTIONS + tuple(STAGE_SECTIONS)


def face_extent(box: Box, face: str) -> tuple[float, float]:
    """(u, v) extent of a face: window (x, y); x0/x1 (y, z); y0/y1 (x, z)."""
    if face == "window":
        return box.width, box.depth
    if face in ("x0", "x1"):
        return box.depth, box.height
    return box.width, box.height


def load_design(path: str | Path) -> Design:
    """Read and validate a design file.

    Raises
    ------
    DesignError
        One line naming the file, the key and the problem.
    """
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DesignError(source, None, "no such design file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DesignError(source, None, f"cannot read: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(source, None, f"not valid TOML: {exc}") from None
    return design_from_dict(data, source)


def design_from_dict(data: dict, source: str = "<design>") -> Design:
    """Validate an already-parsed design table (what `load_design` does after TOML)."""
    for key in data:
        if key not in TOP_KEYS:
            raise DesignError(source, key, "unknown key (known: " + ", ".join(TOP_KEYS) + ")")
    name = data.get("name")
    if name is None:
        raise DesignError(source, "name", "missing (required)")
    if not isinstance(name, str) or not name.strip():
        raise DesignError(source, "name", f"must be a non-empty string, got {name!r}")
    for section in ("box", "sensor", "source"):
        if section not in data:
            raise DesignError(source, section, "missing section (required)")

    box = parse_section(data["box"], Box, source, "box")
    sensor = parse_section(data["sensor"], Sensor, source, "sensor")
    src = parse_section(data["source"], Source, source, "source")

    optics_table = data.get("optics", {})
    if not isinstance(optics_table, dict):
        raise DesignError(source, "optics", "must be a table")
    optics_table = dict(optics_table)
    refl_table = optics_table.pop("reflectivity", {})
    optics = parse_section(optics_table, Optics, source, "optics")
    refl = parse_section(refl_table, Reflectivity, source, "optics.reflectivity")
    optics = dataclasses.replace(optics, reflectivity=refl)

    _check_sensor_on_face(box, sensor, source)

    stages = {
        key: parse_section(data.get(key, {}), cls, source, key)
        for key, cls in STAGE_SECTIONS.items()
    }
    design = Design(name=name, box=box, sensor=sensor, source=src, optics=optics,
                    path=source, **stages)
    for key, cls in STAGE_SECTIONS.items():
        # Cross-section checks (e.g. a grid that needs the box) live with the stage.
        validate = getattr(cls, "validate_against", None)
        if validate is not None:
            problem = validate(stages[key], design)
            if problem:
                sub, text = problem
                raise DesignError(source, f"{key}.{sub}", text)
    return design


def _check_sensor_on_face(box: Box, sensor: Sensor, source: str) -> None:
    extent_u, extent_v = face_extent(box, sensor.face)
    (cu, cv), (su, sv) = sensor.center, sensor.size
    axis = {"window": ("x", "y"), "x0": ("y", "z"), "x1": ("y", "z"),
            "y0": ("x", "z"), "y1": ("x", "z")}[sensor.face]
    for c, s, extent, name in ((cu, su, extent_u, axis[0]), (cv, sv, extent_v, axis[1])):
        lo, hi = c - s / 2, c + s / 2
        if lo < -1e-9 or hi > extent + 1e-9:
            raise DesignError(
                source, "sensor.center",
                f"sensor spans {name} in [{lo:g}, {hi:g}] mm, outside its face "
                f'"{sensor.face}" ({name} in [0, {extent:g}])')
