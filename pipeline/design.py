"""The design file (TOML): load, validate, and hold it as plain data.

The contract keys (`name`, `[box]`, `[sensor]`, `[source]`, `[optics]`) are
defined in DESIGN.md; the physics keys of issue 9 extend them: several
sensors (`[[sensor]]`, an array of tables; one `[sensor]` table stays valid),
`[optics] diffuse` and `medium_index`, `[optics.window]` (a mirror or a
dichroic with its transmission table) and `[guide]` (an X-ARAPUCA light
guide).  Stage sections (`[surface]`, `[ga]`, `[geometry]`, `[export]`,
`[verify]`, `[tolerance]`) are declared by their stages and all optional.  Every mistake is
a `DesignError` naming the file and the dotted key (a sensor of an array as
``sensor[i]``, counted from 0).
"""

from __future__ import annotations

import dataclasses
import math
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
from pipeline.tolerance.settings import ToleranceSettings
from pipeline.verify.settings import VerifySettings

FACES = ("window", "x0", "x1", "y0", "y1")
SOURCES = ("parallel", "isotropic", "lambertian", "guide")
WINDOW_KINDS = ("mirror", "dichroic")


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
    efficiency: float = setting(1.0, in_range(0.0, 1.0), "photon detection efficiency (PDE): probability that "
                                "a photon reaching the sensor is detected")
    reflectivity: float = setting(0.0, in_range(0.0, 1.0), "probability that a photon reaching the sensor and "
                                  "not detected is reflected (specularly), else it is absorbed")

    @property
    def rect(self) -> tuple[float, float, float, float]:
        """(u0, u1, v0, v1) in the face's own (u, v), mm."""
        (cu, cv), (su, sv) = self.center, self.size
        return (cu - su / 2, cu + su / 2, cv - sv / 2, cv + sv / 2)


@dataclass(frozen=True)
class Source:
    kind: str = setting(check=one_of(*SOURCES), doc="parallel (+z) | isotropic (upper hemisphere) | lambertian "
                        "(all from the window) | guide (inside the [guide], isotropic over the full sphere: "
                        "the wavelength shifter's re-emission)")


@dataclass(frozen=True)
class Reflectivity:
    reflector: float = setting(1.0, in_range(0.0, 1.0), "survival probability per reflection on the reflector")
    walls: float = setting(1.0, in_range(0.0, 1.0), "same, on the four walls")
    window: float = setting(1.0, in_range(0.0, 1.0), "same, on the window (for a dichroic: of the light it "
                            "does not transmit)")


@dataclass(frozen=True)
class Diffuse:
    reflector: float = setting(0.0, in_range(0.0, 1.0), "fraction of the reflector's reflections that are "
                               "Lambertian (cosine-weighted about the normal), the rest specular")
    walls: float = setting(0.0, in_range(0.0, 1.0), "same, on the four walls")
    window: float = setting(0.0, in_range(0.0, 1.0), "same, on the window")


def _transmission_table(rows) -> str | None:
    """A dichroic's [[angle_deg, T], ...]: increasing angles covering 0..90, T in [0, 1]."""
    if len(rows) < 2:
        return f"needs at least 2 rows [angle_deg, T], got {len(rows)}"
    for k, row in enumerate(rows):
        if len(row) != 2:
            return f"row {k} must be [angle_deg, T], got {len(row)} numbers"
        if not 0.0 <= row[1] <= 1.0:
            return f"row {k}: T = {row[1]:g} must lie in [0, 1]"
        if k and row[0] <= rows[k - 1][0]:
            return f"row {k}: angles must increase, got {row[0]:g} after {rows[k - 1][0]:g} degrees"
    if rows[0][0] != 0.0 or rows[-1][0] != 90.0:
        return (f"must cover 0 to 90 degrees (first row at 0, last at 90), got "
                f"{rows[0][0]:g} .. {rows[-1][0]:g}")
    return None


@dataclass(frozen=True)
class Window:
    kind: str = setting("mirror", one_of(*WINDOW_KINDS), "mirror: reflects with reflectivity.window | "
                        "dichroic: transmits (the photon escapes) with the probability of `transmission` "
                        "at its angle of incidence, else reflects with reflectivity.window")
    transmission: tuple[tuple[float, ...], ...] = setting(
        (), _transmission_table, "dichroic only: [[angle_deg, T], ...], T the probability that a photon "
        "hitting the window at that angle from the normal (in the cavity medium) leaves through it, "
        "interpolated linearly; increasing angles covering 0 to 90")


@dataclass(frozen=True)
class Optics:
    max_reflections: int = setting(50, at_least(0), "a photon still undetected after this many reflections "
                                   "is lost (every reflection counts, the guide's included; a refraction does not)")
    medium_index: float = setting(1.0, at_least(1.0), "refractive index of the cavity medium (liquid argon: "
                                  "1.23 at 430 nm); only the guide's Fresnel optics read it")
    reflectivity: Reflectivity = field(default_factory=Reflectivity)
    diffuse: Diffuse = field(default_factory=Diffuse)
    window: Window = field(default_factory=Window)


@dataclass(frozen=True)
class Guide:
    bottom: float = setting(check=positive, doc="height of the guide's lower face above the window, mm (> 0: "
                            "the window stays in the cavity medium)")
    thickness: float = setting(check=positive, doc="the slab's thickness, mm; it spans the whole box in x and y")
    index: float = setting(check=at_least(1.0), doc="refractive index (EJ-286: about 1.58)")
    attenuation_length: float = setting(math.inf, positive, "bulk absorption length, mm (inf: no absorption)",
                                        allow_inf=True)

    @property
    def top(self) -> float:
        return self.bottom + self.thickness


@dataclass(frozen=True)
class Design:
    """A validated design.  `path` is the file it came from (for messages)."""

    name: str
    box: Box
    sensors: tuple[Sensor, ...]
    source: Source
    optics: Optics = field(default_factory=Optics)
    guide: Guide | None = None
    surface: SurfaceSettings = field(default_factory=SurfaceSettings)
    ga: GASettings = field(default_factory=GASettings)
    geometry: GeometrySettings = field(default_factory=GeometrySettings)
    export: ExportSettings = field(default_factory=ExportSettings)
    verify: VerifySettings = field(default_factory=VerifySettings)
    #: None when the file has no [tolerance] section: `pipeline verify` analyses tolerances only
    #: for a design that asks (the others use `ToleranceSettings()`'s defaults)
    tolerance: ToleranceSettings | None = None
    path: str = "<design>"

    def replace(self, **changes) -> "Design":
        return dataclasses.replace(self, **changes)

    @property
    def sensor(self) -> Sensor:
        """The first sensor (for call sites written for one; new code iterates `sensors`)."""
        return self.sensors[0]

    def sensor_face_extent(self) -> tuple[float, float]:
        """Size of the first sensor's face along its (u, v) axes, mm."""
        return face_extent(self.box, self.sensor.face)

    @property
    def reflector_floor(self) -> float:
        """The reflector must lie strictly above this height, mm: the guide's top face, else 0."""
        return self.guide.top if self.guide is not None else 0.0


#: Stage sections, each optional: name -> declaring dataclass.
STAGE_SECTIONS = {
    "surface": SurfaceSettings,
    "ga": GASettings,
    "geometry": GeometrySettings,
    "export": ExportSettings,
    "verify": VerifySettings,
    "tolerance": ToleranceSettings,
}
#: Stage sections that stay None when the file leaves them out (their presence switches something on).
PRESENCE_SECTIONS = ("tolerance",)
CONTRACT_SECTIONS = ("box", "sensor", "source", "optics", "guide")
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
    sensors = _parse_sensors(data["sensor"], box, source)
    src = parse_section(data["source"], Source, source, "source")
    optics = _parse_optics(data.get("optics", {}), source)
    guide = None
    if "guide" in data:
        guide = parse_section(data["guide"], Guide, source, "guide")
        if guide.top >= box.height:
            raise DesignError(source, "guide", f"bottom + thickness = {guide.top:g} mm reaches box.height = "
                              f"{box.height:g} mm: no room for the reflector above the guide")
    if src.kind == "guide" and guide is None:
        raise DesignError(source, "source.kind", '"guide" needs a [guide] section (the light guide to emit from)')

    stages = {
        key: parse_section(data.get(key, {}), cls, source, key)
        for key, cls in STAGE_SECTIONS.items()
        if key in data or key not in PRESENCE_SECTIONS
    }
    design = Design(name=name, box=box, sensors=sensors, source=src, optics=optics, guide=guide,
                    path=source, **stages)
    for key, cls in STAGE_SECTIONS.items():
        # Cross-section checks (e.g. a grid that needs the box) live with the stage.
        validate = getattr(cls, "validate_against", None)
        if validate is not None and key in stages:
            problem = validate(stages[key], design)
            if problem:
                sub, text = problem
                raise DesignError(source, f"{key}.{sub}", text)
    return design


def _parse_sensors(table, box: Box, source: str) -> tuple[Sensor, ...]:
    """`[sensor]` (one table) or `[[sensor]]` (an array of tables): each on its face, none overlapping."""
    if isinstance(table, dict):
        items = [("sensor", table)]
    elif isinstance(table, list) and table and all(isinstance(t, dict) for t in table):
        items = [(f"sensor[{k}]", t) for k, t in enumerate(table)]
    else:
        raise DesignError(source, "sensor", "must be a table [sensor] or an array of tables [[sensor]] "
                          "(at least one)")
    sensors = []
    for key, t in items:
        sensor = parse_section(t, Sensor, source, key)
        _check_sensor_on_face(box, sensor, source, key)
        for k, other in enumerate(sensors):
            if other.face == sensor.face and _overlap(other.rect, sensor.rect):
                raise DesignError(source, key, f'overlaps sensor[{k}] on face "{sensor.face}" '
                                  "(sensors on one face must not overlap)")
        sensors.append(sensor)
    return tuple(sensors)


def _overlap(a, b) -> bool:
    """Do rectangles (u0, u1, v0, v1) share an area (touching edges do not count)?"""
    eps = 1e-9
    return min(a[1], b[1]) - max(a[0], b[0]) > eps and min(a[3], b[3]) - max(a[2], b[2]) > eps


def _parse_optics(table, source: str) -> Optics:
    if not isinstance(table, dict):
        raise DesignError(source, "optics", "must be a table")
    table = dict(table)
    subs = {name: table.pop(name, {}) for name in ("reflectivity", "diffuse", "window")}
    optics = parse_section(table, Optics, source, "optics")
    refl = parse_section(subs["reflectivity"], Reflectivity, source, "optics.reflectivity")
    diffuse = parse_section(subs["diffuse"], Diffuse, source, "optics.diffuse")
    window = parse_section(subs["window"], Window, source, "optics.window")
    given = isinstance(subs["window"], dict) and "transmission" in subs["window"]
    if window.kind == "dichroic" and not given:
        raise DesignError(source, "optics.window.transmission", 'missing (required for kind = "dichroic")')
    if window.kind == "mirror" and given:
        raise DesignError(source, "optics.window.transmission",
                          'given, but kind is "mirror" (set kind = "dichroic" to use it)')
    return dataclasses.replace(optics, reflectivity=refl, diffuse=diffuse, window=window)


def _check_sensor_on_face(box: Box, sensor: Sensor, source: str, key: str = "sensor") -> None:
    extent_u, extent_v = face_extent(box, sensor.face)
    (cu, cv), (su, sv) = sensor.center, sensor.size
    axis = {"window": ("x", "y"), "x0": ("y", "z"), "x1": ("y", "z"),
            "y0": ("x", "z"), "y1": ("x", "z")}[sensor.face]
    for c, s, extent, name in ((cu, su, extent_u, axis[0]), (cv, sv, extent_v, axis[1])):
        lo, hi = c - s / 2, c + s / 2
        if lo < -1e-9 or hi > extent + 1e-9:
            raise DesignError(
                source, f"{key}.center",
                f"sensor spans {name} in [{lo:g}, {hi:g}] mm, outside its face "
                f'"{sensor.face}" ({name} in [0, {extent:g}])')


def check_reflector_clear(design: Design, zmin: float, source: str, key: str | None = None) -> None:
    """Refuse a reflector whose lowest point is not above the guide's top face.

    Raises
    ------
    InputError
        Naming `source` (the surface, mesh or option) and what is wrong.
    """
    from pipeline.errors import InputError

    if design.guide is not None and not zmin > design.guide.top:
        raise InputError(source, key, f"the reflector dips into the guide: its lowest point is at "
                         f"{zmin:g} mm, the guide's top face at {design.guide.top:g} mm "
                         "(the reflector must stay above it)")
