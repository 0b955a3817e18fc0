"""GDML of the reflector and of the whole trap, for Geant4 (written without Geant4).

    reflector_gdml(design, vertices, faces) -> bytes   # the part, ready to place in a world
    trap_gdml(design, vertices, faces) -> bytes        # the trap as a runnable world
    heightfield_trap_gdml(design, heightfield) -> bytes

All in the box frame, in mm (DESIGN.md), so a volume placed at the origin
sits where the design says.  reflector.gdml holds the part as one
G4TessellatedSolid (facets wound outward, closed) with the design's
reflectivity as a skin surface; the trap adds the cavity medium (the
world), the window, the four walls and the sensors, each with its optical
surface, and holds the reflector as closed tiles (see `TILE_FACETS`).

The optics, written once here (`surfaces`, `medium`) so that every new
property is one more entry: every surface is a `dielectric_metal` boundary
(the photon never enters the solid) in the `unified` model, `polished`
(specular) or `ground` with a Lambertian fraction, with REFLECTIVITY from
`[optics] reflectivity`; a sensor detects with its efficiency (EFFICIENCY)
and reflects what it does not detect with its reflectivity.  Property tables
are flat over `TABLE_EV`; the photons carry `PHOTON_ENERGY_EV`.  Every name
is unique within a file (GDML resolves references by name, and two tables
both called REFLECTIVITY would collide on read-back).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Photon energy of the traced light, eV: 430 nm, the light an ARAPUCA traps.
PHOTON_ENERGY_EV = 2.883
#: Every property table spans this energy range (eV), flat: 200 to 830 nm.
TABLE_EV = (1.5, 6.2)
#: Depth of a sensor's volume behind its face, mm (sunk into the wall or window).
SENSOR_DEPTH_MM = 1.0
#: Thickness of the window slab under z = 0, mm.
WINDOW_THICKNESS_MM = 2.0
#: Lid of a heightfield reflector: its flat top this far above the box, mm.
LID_MM = 1.0
#: Facets per reflector tile in trap.gdml: Geant4 11.4's G4TessellatedSolid walks
#: its voxels to find where a ray enters, ~0.1 ms per step on one solid of
#: 16,000 facets, ~30 times less on tiles of this size (docs/geant4.md).
TILE_FACETS = 1000
MAX_TILES_PER_AXIS = 16
#: Relative difference between the tiles' volumes and the part's above which a tile
#: counts as lost.  manifold3d cuts in float32: a user's V valley on a 136 x 86 x 59 mm
#: zoo box (2,782 facets, four tiles) came out 1.2e-6 short with every tile there, and
#: the 1e-6 this was crashed `pipeline shape`; a lost tile is still caught: the smallest
#: tile is 1.3e-3 of a zoo resonance's part cut into 15 x 15 tiles, a quarter there.
TILE_VOLUME_RTOL = 1e-4
#: Free space between the outermost volume and the world's faces, mm.
WORLD_MARGIN_MM = 10.0
#: The schema named in the files (what G4GDMLParser writes).
SCHEMA = "http://service-spi.web.cern.ch/service-spi/app/releases/GDML/schema/gdml.xsd"

#: Logical volume names the Geant4 engine relies on (the fate of a photon that
#: ends on a volume is its name up to the first "_").
WORLD, REFLECTOR, WINDOW, GUIDE = "world", "reflector", "window", "guide"
SENSOR_PREFIX = "sensor_"


def _num(v: float) -> str:
    """A float as GDML text: the shortest repr that reads back exactly."""
    return repr(float(v))


@dataclass(frozen=True)
class Surface:
    """One optical surface: a G4OpticalSurface and its property table."""

    name: str
    properties: dict                      # name -> constant value over TABLE_EV
    model: str = "unified"
    finish: str = "polished"
    kind: str = "dielectric_metal"
    value: float = 0.0                    # sigma_alpha (unified), rad

    def matrices(self) -> list[str]:
        lo, hi = TABLE_EV
        return [f'    <matrix name="{self.name}_{p}" coldim="2" '
                f'values="{_num(lo)}*eV {_num(v)} {_num(hi)}*eV {_num(v)}"/>'
                for p, v in self.properties.items()]

    def element(self) -> str:
        props = "".join(f'\n      <property name="{p}" ref="{self.name}_{p}"/>' for p in self.properties)
        return (f'    <opticalsurface name="{self.name}" model="{self.model}" finish="{self.finish}" '
                f'type="{self.kind}" value="{_num(self.value)}">{props}\n    </opticalsurface>')


@dataclass(frozen=True)
class Material:
    """A one-element material; optical properties (RINDEX, ...) as constants."""

    name: str
    z: int
    a: float                              # g/mole
    density: float                        # g/cm3
    state: str = "solid"
    properties: dict = field(default_factory=dict)

    def matrices(self) -> list[str]:
        lo, hi = TABLE_EV
        return [f'    <matrix name="{self.name}_{p}" coldim="2" '
                f'values="{_num(lo)}*eV {_num(v)} {_num(hi)}*eV {_num(v)}"/>'
                for p, v in self.properties.items()]

    def element(self) -> str:
        props = "".join(f'\n      <property name="{p}" ref="{self.name}_{p}"/>' for p in self.properties)
        return (f'    <material name="{self.name}" Z="{self.z}" state="{self.state}">{props}\n'
                f'      <D value="{_num(self.density)}" unit="g/cm3"/>\n'
                f'      <atom value="{_num(self.a)}"/>\n    </material>')


@dataclass(frozen=True)
class BoxVolume:
    """An axis-aligned box [lo, hi] (mm), less any notches (boxes) cut out of it."""

    name: str
    lo: tuple
    hi: tuple
    material: str
    surface: str
    notches: tuple = ()


def medium(design) -> Material:
    """The cavity medium: the world every photon travels in, RINDEX `[optics] medium_index` (default 1)."""
    n = float(getattr(design.optics, "medium_index", 1.0))
    return Material("cavity_medium", 1, 1.008, 1e-25, "gas", {"RINDEX": n})


def guide_material(guide) -> Material:
    """The light guide's material: RINDEX its index, ABSLENGTH its attenuation length (when finite)."""
    props = {"RINDEX": float(guide.index)}
    if np.isfinite(guide.attenuation_length):
        props["ABSLENGTH"] = float(guide.attenuation_length)      # mm: Geant4's unit of length
    return Material("guide_material", 6, 12.011, 1.023, "solid", props)   # a PVT-like plastic


OPAQUE = Material("opaque_wall", 13, 26.98, 2.699)          # walls, window, sensors: aluminium
PART = Material("reflector_material", 6, 12.011, 1.25)      # the printed part (PLA-like)


def mirror(name: str, reflectivity: float, diffuse: float = 0.0) -> Surface:
    """A reflecting surface: specular, or a fraction `diffuse` of its reflections Lambertian.

    Geant4's unified model: `polished` reflects specularly; `ground` with
    sigma_alpha = 0 chooses, at each reflection, the specular spike with
    probability SPECULARSPIKECONSTANT and a Lambertian (cosine-weighted about
    the normal) reflection otherwise (the lobe and backscatter constants 0).
    """
    if diffuse <= 0.0:
        return Surface(name, {"REFLECTIVITY": reflectivity})
    return Surface(name, {"REFLECTIVITY": reflectivity, "SPECULARSPIKECONSTANT": 1.0 - diffuse,
                          "SPECULARLOBECONSTANT": 0.0, "BACKSCATTERCONSTANT": 0.0}, finish="ground")


def sensor_surface(name: str, sensor) -> Surface:
    """A sensor: detects with `efficiency`; a photon it does not detect it reflects with `reflectivity`.

    Geant4's dielectric_metal first reflects with REFLECTIVITY, then of the
    rest detects with EFFICIENCY: so REFLECTIVITY = (1 - e) r and
    EFFICIENCY = e / (1 - REFLECTIVITY) give P(detect) = e and
    P(reflect) = (1 - e) r exactly.
    """
    e, r = float(sensor.efficiency), float(getattr(sensor, "reflectivity", 0.0))
    refl = (1.0 - e) * r
    return Surface(name, {"REFLECTIVITY": refl, "EFFICIENCY": e / (1.0 - refl) if refl < 1.0 else 0.0})


def surfaces(design) -> dict[str, Surface]:
    """Every optical surface of the trap, by the name its skin surfaces use."""
    r = design.optics.reflectivity
    d = getattr(design.optics, "diffuse", None)
    out = {
        "reflector_surface": mirror("reflector_surface", r.reflector, getattr(d, "reflector", 0.0)),
        "wall_surface": mirror("wall_surface", r.walls, getattr(d, "walls", 0.0)),
        "window_surface": (dichroic("window_surface") if is_dichroic(design) else
                           mirror("window_surface", r.window, getattr(d, "window", 0.0))),
    }
    for k, s in enumerate(design_sensors(design)):
        name = f"{SENSOR_PREFIX}{k}_surface"
        out[name] = sensor_surface(name, s)
    return out


def is_dichroic(design) -> bool:
    window = getattr(design.optics, "window", None)
    return window is not None and getattr(window, "kind", "mirror") == "dichroic"


def dichroic(name: str) -> Surface:
    """A dichroic filter: Geant4's `dichroic` model, its transmission read from `dichroic_table`.

    Geant4 transmits with the table's probability at the angle of incidence
    (rounded to a whole degree) and reflects specularly otherwise, without
    absorption: so it carries `reflectivity.window` = 1 only (`missing_physics`).
    """
    return Surface(name, {}, model="dichroic", finish="polished", kind="dielectric_dichroic")


#: The dichroic table is written beside the GDML with this suffix (trap.dichroic).
DICHROIC_SUFFIX = ".dichroic"
#: Wavelengths (nm) of the dichroic table: flat in wavelength over TABLE_EV.
DICHROIC_NM = (200.0, 830.0)


def dichroic_table(design) -> bytes:
    """The window's transmission as Geant4's G4Physics2DVector text (the file G4DICHROICDATA names).

    Rows: whole degrees 0 .. 90 (Geant4 rounds the angle of incidence to a
    whole degree), the design's table interpolated linearly there; columns:
    `DICHROIC_NM`; values in percent.
    """
    rows = np.asarray(design.optics.window.transmission, dtype=np.float64)
    angles = np.arange(91, dtype=np.float64)
    t = np.interp(angles, rows[:, 0], rows[:, 1]) * 100.0
    lines = [f"0 {len(DICHROIC_NM)} {len(angles)}", " ".join(_num(x) for x in DICHROIC_NM),
             " ".join(_num(a) for a in angles)]
    lines += [" ".join([_num(v)] * len(DICHROIC_NM)) for v in t]
    return ("\n".join(lines) + "\n").encode("ascii")


def missing_physics(design) -> list[str]:
    """What of the design's physics trap.gdml does not carry (empty: all of it)."""
    out = []
    if is_dichroic(design):
        if design.optics.reflectivity.window < 1.0:
            out.append("a dichroic window with reflectivity.window < 1 (Geant4's dichroic model does not absorb)")
        if getattr(getattr(design.optics, "diffuse", None), "window", 0.0) > 0.0:
            out.append("a dichroic window with diffuse.window > 0")
    return out


def design_sensors(design) -> tuple:
    """The design's sensors (`design.sensors` once several exist; else the one `design.sensor`)."""
    sensors = getattr(design, "sensors", None)
    return tuple(sensors) if sensors else (design.sensor,)


def sensor_box(design, sensor) -> tuple[tuple, tuple]:
    """(lo, hi) of a sensor's volume: its face flush with the cavity side, sunk SENSOR_DEPTH_MM."""
    box = design.box
    (cu, cv), (su, sv) = sensor.center, sensor.size
    u0, u1, v0, v1 = cu - su / 2, cu + su / 2, cv - sv / 2, cv + sv / 2
    d = SENSOR_DEPTH_MM
    return {
        "window": ((u0, v0, -d), (u1, v1, 0.0)),
        "x0": ((-d, u0, v0), (0.0, u1, v1)),
        "x1": ((box.width, u0, v0), (box.width + d, u1, v1)),
        "y0": ((u0, -d, v0), (u1, 0.0, v1)),
        "y1": ((u0, box.depth, v0), (u1, box.depth + d, v1)),
    }[sensor.face]


def _notch(design, sensor) -> tuple[tuple, tuple]:
    """The cut in the wall (or window) that holds a sensor: its box, open towards the cavity.

    It reaches 1 mm into the cavity so that the boolean has no coincident faces.
    """
    lo, hi = (list(v) for v in sensor_box(design, sensor))
    axis, inward = {"window": (2, +1), "x0": (0, +1), "x1": (0, -1), "y0": (1, +1), "y1": (1, -1)}[sensor.face]
    if inward > 0:
        hi[axis] += 1.0
    else:
        lo[axis] -= 1.0
    return tuple(lo), tuple(hi)


def trap_boxes(design) -> list[BoxVolume]:
    """Window, walls and sensors of the trap as boxes in the box frame (mm)."""
    box, t = design.box, design.geometry.wall_thickness
    W, D, H = box.width, box.depth, box.height
    spans = {
        WINDOW: ((-t, -t, -WINDOW_THICKNESS_MM), (W + t, D + t, 0.0)),
        "wall_x0": ((-t, -t, 0.0), (0.0, D + t, H)),
        "wall_x1": ((W, -t, 0.0), (W + t, D + t, H)),
        "wall_y0": ((0.0, -t, 0.0), (W, 0.0, H)),
        "wall_y1": ((0.0, D, 0.0), (W, D + t, H)),
    }
    holder = {"window": WINDOW, "x0": "wall_x0", "x1": "wall_x1", "y0": "wall_y0", "y1": "wall_y1"}
    sensors = design_sensors(design)
    out = []
    for name, (lo, hi) in spans.items():
        notches = tuple(_notch(design, s) for s in sensors if holder[s.face] == name)
        surface = "window_surface" if name == WINDOW else "wall_surface"
        out.append(BoxVolume(name, lo, hi, OPAQUE.name, surface, notches))
    for k, s in enumerate(sensors):
        lo, hi = sensor_box(design, s)
        out.append(BoxVolume(f"{SENSOR_PREFIX}{k}", lo, hi, OPAQUE.name, f"{SENSOR_PREFIX}{k}_surface"))
    guide = getattr(design, "guide", None)
    if guide is not None:
        # no surface of its own: Geant4's default boundary between two dielectrics
        # (glisur, polished, dielectric_dielectric) is Fresnel refraction and reflection
        out.append(BoxVolume(GUIDE, (0.0, 0.0, guide.bottom), (W, D, guide.top), "guide_material", None))
    return out


def _box_solid(name: str, lo, hi) -> str:
    size = np.subtract(hi, lo)
    return f'    <box name="{name}" x="{_num(size[0])}" y="{_num(size[1])}" z="{_num(size[2])}" lunit="mm"/>'


def _centre(lo, hi) -> np.ndarray:
    return 0.5 * (np.asarray(lo, float) + np.asarray(hi, float))


def _box_volume_solids(v: BoxVolume) -> tuple[list[str], str]:
    """The solids of a box volume (with its notches subtracted); returns (xml lines, solid name)."""
    lines = [_box_solid(f"{v.name}_box", v.lo, v.hi)]
    current = f"{v.name}_box"
    c = _centre(v.lo, v.hi)
    for k, (lo, hi) in enumerate(v.notches):
        cut = f"{v.name}_notch{k}"
        lines.append(_box_solid(cut, lo, hi))
        at = _centre(lo, hi) - c          # the second solid's position in the first's frame
        result = f"{v.name}_cut{k}"
        lines.append(f'    <subtraction name="{result}">\n      <first ref="{current}"/>\n'
                     f'      <second ref="{cut}"/>\n'
                     f'      <position name="{result}_at" unit="mm" x="{_num(at[0])}" y="{_num(at[1])}" '
                     f'z="{_num(at[2])}"/>\n    </subtraction>')
        current = result
    return lines, current


def closed_outward(vertices: np.ndarray, faces: np.ndarray, source: str = "reflector") -> np.ndarray:
    """Faces of a closed, consistently wound triangle mesh, wound outward (positive signed volume).

    Raises
    ------
    ValueError
        The mesh is not closed (an edge not shared by exactly two faces), its
        winding is inconsistent, or it has no volume.
    """
    faces = np.asarray(faces, dtype=np.int64)
    v = np.asarray(vertices, dtype=np.float64)
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    _, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    if (counts != 2).any():
        raise ValueError(f"{source}: not a closed solid ({int((counts != 2).sum())} edges "
                         "not shared by exactly two faces)")
    if len(np.unique(directed, axis=0)) != len(directed):
        raise ValueError(f"{source}: faces not wound consistently (an edge runs the same way in two faces)")
    tri = v[faces]
    volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
    if abs(volume) <= 0.0:
        raise ValueError(f"{source}: encloses no volume")
    return faces if volume > 0 else faces[:, ::-1]


def _tessellated(name: str, vertices: np.ndarray, faces: np.ndarray, tag: str) -> tuple[list[str], list[str]]:
    """(define lines: one position per vertex, named `tag` + index; solid lines: the tessellated solid).

    Short vertex names and the default facet type (ABSOLUTE) keep a part of
    100,000 triangles near 11 MB instead of 18, and G4GDMLParser reads it ~20 %
    faster (measured: 3.3 s against 4.2 s).
    """
    used, inverse = np.unique(np.asarray(faces, np.int64).ravel(), return_inverse=True)
    v = np.asarray(vertices, np.float64)[used]
    f = inverse.reshape(-1, 3)
    # Coordinates that are float32 values (a mesh from manifold3d or an STL) are
    # exact in 9 significant digits; anything else gets the exact float64 repr.
    exact32 = bool(np.all(v.astype(np.float32).astype(np.float64) == v))
    text = (lambda c: f"{c:.9g}") if exact32 else repr
    defines = [f'    <position name="{tag}{k}" unit="mm" x="{text(x)}" y="{text(y)}" z="{text(z)}"/>'
               for k, (x, y, z) in enumerate(v.tolist())]
    solid = [f'    <tessellated name="{name}" aunit="deg" lunit="mm">']
    solid += [f'      <triangular vertex1="{tag}{a}" vertex2="{tag}{b}" vertex3="{tag}{c}"/>'
              for a, b, c in f.tolist()]
    solid.append("    </tessellated>")
    return defines, solid


def _world_half(extent_lo: np.ndarray, extent_hi: np.ndarray) -> np.ndarray:
    return np.maximum(np.abs(extent_lo), np.abs(extent_hi)) + WORLD_MARGIN_MM


def _document(defines, materials, solids, volumes, skins, world: str, comment: str) -> bytes:
    parts = ['<?xml version="1.0" encoding="UTF-8"?>',
             f"<!-- {comment} -->",
             f'<gdml xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
             f'xsi:noNamespaceSchemaLocation="{SCHEMA}">',
             "  <define>", *defines, "  </define>",
             "  <materials>", *materials, "  </materials>",
             "  <solids>", *solids, "  </solids>",
             "  <structure>", *volumes, *skins, "  </structure>",
             f'  <setup name="Default" version="1.0">\n    <world ref="{world}"/>\n  </setup>',
             "</gdml>", ""]
    return "\n".join(parts).encode("utf-8")


def _volume(name: str, material: str, solid: str, children: list[str] = ()) -> str:
    inner = "".join(children)
    return (f'    <volume name="{name}">\n      <materialref ref="{material}"/>\n'
            f'      <solidref ref="{solid}"/>{inner}\n    </volume>')


def _physvol(name: str, volume: str, at=None) -> str:
    pos = ""
    if at is not None and np.any(np.asarray(at) != 0.0):
        pos = (f'\n        <position name="{name}_at" unit="mm" x="{_num(at[0])}" y="{_num(at[1])}" '
               f'z="{_num(at[2])}"/>')
    return f'\n      <physvol name="{name}">\n        <volumeref ref="{volume}"/>{pos}\n      </physvol>'


def _skin(volume: str, surface: str) -> str:
    return (f'    <skinsurface name="{volume}_skin" surfaceproperty="{surface}">\n'
            f'      <volumeref ref="{volume}"/>\n    </skinsurface>')


def _header(design, what: str) -> str:
    r = design.optics.reflectivity
    text = (f"{what} of design '{design.name}', written by reflector-pipeline. Box frame, mm: window z = 0, "
            f"x in [0, {design.box.width:g}], y in [0, {design.box.depth:g}], walls to z = {design.box.height:g}. "
            f"Surfaces dielectric_metal (unified model), REFLECTIVITY reflector {r.reflector:g}, "
            f"walls {r.walls:g}, window {r.window:g}; photons of {PHOTON_ENERGY_EV} eV")
    missing = missing_physics(design)
    if missing:
        text += ". NOT MODELLED here (yet): " + ", ".join(missing)
    return text.replace("--", "-")


def reflector_gdml(design, vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """The part as GDML: logical volume "reflector" (a G4TessellatedSolid) with its skin surface.

    The setup's world is a box of the cavity medium holding the part at the
    origin; a user takes `parser.GetVolume("reflector")` and places it in their
    own world at the box frame's origin.
    """
    faces = closed_outward(vertices, faces)
    surf = surfaces(design)["reflector_surface"]
    med = medium(design)
    defines, tess = _tessellated("reflector_solid", vertices, faces, "rv")
    v = np.asarray(vertices, np.float64)[np.unique(faces)]
    half = _world_half(v.min(axis=0), v.max(axis=0))
    solids = [surf.element(), *tess, _box_solid("world_box", -half, half)]
    volumes = [_volume(REFLECTOR, PART.name, "reflector_solid"),
               _volume(WORLD, med.name, "world_box", [_physvol("reflector_pv", REFLECTOR)])]
    return _document(surf.matrices() + med.matrices() + defines, [med.element(), PART.element()],
                     solids, volumes, [_skin(REFLECTOR, surf.name)], WORLD,
                     _header(design, "The reflector part"))


def trap_gdml(design, vertices: np.ndarray, faces: np.ndarray, tiles: bool = True) -> bytes:
    """The whole trap as GDML: the world of cavity medium, window, walls, sensors and the reflector.

    `vertices`, `faces`: the reflector as a closed triangle mesh in the box frame (mm).
    With `tiles` (default) the part is cut by vertical planes into closed
    pieces of about `TILE_FACETS` facets (logical volumes "reflector_0", ...),
    which together are the part; else one G4TessellatedSolid ("reflector").
    """
    if not tiles:
        return _trap(design, [(REFLECTOR, vertices, faces)], "The photon trap")
    pieces = [(f"{REFLECTOR}_{k}", v, f) for k, (v, f) in enumerate(mesh_tiles(vertices, faces))]
    return _trap(design, pieces, "The photon trap (the reflector part cut into tiles)")


def mesh_tiles(vertices: np.ndarray, faces: np.ndarray, per_tile: int | None = None) -> list:
    """A closed mesh cut by vertical planes on an even x-y grid into closed pieces (manifold3d).

    Returns [(vertices (n, 3) float64, faces (m, 3) int64), ...], each piece
    a closed solid, together the input.  The grid has ceil(sqrt(faces / per_tile))
    columns and rows, at most `MAX_TILES_PER_AXIS`.
    """
    import manifold3d as m3d

    per_tile = per_tile or TILE_FACETS
    faces = closed_outward(vertices, faces)
    k = int(min(MAX_TILES_PER_AXIS, max(1, np.ceil(np.sqrt(len(faces) / per_tile)))))
    if k == 1:
        return [(np.asarray(vertices, np.float64), faces)]
    solid = m3d.Manifold(m3d.Mesh(vert_properties=np.asarray(vertices, np.float32),
                                  tri_verts=np.asarray(faces, np.uint32)))
    if solid.status() != m3d.Error.NoError or solid.volume() <= 0.0:
        return [(np.asarray(vertices, np.float64), faces)]    # not a manifold to cut: keep it whole
    v = np.asarray(vertices, np.float64)
    lo, hi = v.min(axis=0) - 1.0, v.max(axis=0) + 1.0
    xs, ys = np.linspace(lo[0], hi[0], k + 1), np.linspace(lo[1], hi[1], k + 1)
    pieces = []
    for a in range(k):
        for b in range(k):
            cell = m3d.Manifold.cube([xs[a + 1] - xs[a], ys[b + 1] - ys[b], hi[2] - lo[2]])
            piece = (solid ^ cell.translate([xs[a], ys[b], lo[2]])).to_mesh()
            if len(piece.tri_verts):
                pieces.append((np.asarray(piece.vert_properties[:, :3], np.float64),
                               np.asarray(piece.tri_verts, np.int64)))
    total = sum(m3d.Manifold(m3d.Mesh(vert_properties=np.asarray(pv, np.float32),
                                      tri_verts=np.asarray(pf, np.uint32))).volume() for pv, pf in pieces)
    if abs(total - solid.volume()) > TILE_VOLUME_RTOL * solid.volume():
        raise RuntimeError(f"reflector tiles hold {total:.6g} mm^3, the part {solid.volume():.6g} mm^3")
    return pieces


def heightfield_trap_gdml(design, hf, tile_cells: int = 8) -> bytes:
    """The trap with a heightfield reflector, closed by a lid at box.height + LID_MM.

    The reflector is cut into tiles of `tile_cells` x `tile_cells` grid cells,
    each a closed G4TessellatedSolid (logical volumes "reflector_0", ...), each
    with the kernel's triangulation (see `TILE_FACETS` for why tiles).
    """
    lid = design.box.height + LID_MM
    pieces = []
    nx, ny = len(hf.x), len(hf.y)
    for j0 in range(0, ny - 1, tile_cells):
        for i0 in range(0, nx - 1, tile_cells):
            j1, i1 = min(j0 + tile_cells, ny - 1), min(i0 + tile_cells, nx - 1)
            sub = type(hf)(hf.x[i0:i1 + 1], hf.y[j0:j1 + 1], hf.z[j0:j1 + 1, i0:i1 + 1])
            v, f = heightfield_solid(sub, lid)
            pieces.append((f"{REFLECTOR}_{len(pieces)}", v, f))
    return _trap(design, pieces, "The photon trap (heightfield reflector in tiles)")


def _trap(design, pieces, what: str) -> bytes:
    surf = surfaces(design)
    med = medium(design)
    boxes = trap_boxes(design)
    defines = [m for s in surf.values() for m in s.matrices()] + med.matrices()
    solids = [s.element() for s in surf.values()]
    volumes, children, skins = [], [], []
    lo = np.full(3, np.inf)
    hi = -lo
    for b in boxes:
        lines, solid = _box_volume_solids(b)
        solids += lines
        volumes.append(_volume(b.name, b.material, solid))
        children.append(_physvol(f"{b.name}_pv", b.name, _centre(b.lo, b.hi)))
        if b.surface is not None:
            skins.append(_skin(b.name, b.surface))
        lo, hi = np.minimum(lo, b.lo), np.maximum(hi, b.hi)
    for k, (name, vertices, faces) in enumerate(pieces):
        faces = closed_outward(vertices, faces, name)
        tess_defines, tess = _tessellated(f"{name}_solid", vertices, faces, f"r{k}v")
        defines += tess_defines
        solids += tess
        volumes.append(_volume(name, PART.name, f"{name}_solid"))
        children.append(_physvol(f"{name}_pv", name))
        skins.append(_skin(name, "reflector_surface"))
        v = np.asarray(vertices, np.float64)[np.unique(faces)]
        lo, hi = np.minimum(lo, v.min(axis=0)), np.maximum(hi, v.max(axis=0))
    solids.append(_box_solid("world_box", -_world_half(lo, hi), _world_half(lo, hi)))
    volumes.append(_volume(WORLD, med.name, "world_box", children))
    materials = [med, OPAQUE, PART]
    if getattr(design, "guide", None) is not None:
        materials.append(guide_material(design.guide))
        defines += materials[-1].matrices()
    return _document(defines, [m.element() for m in materials], solids, volumes,
                     skins, WORLD, _header(design, what))


def heightfield_solid(hf, lid_z: float) -> tuple[np.ndarray, np.ndarray]:
    """A heightfield reflector as a closed solid: the surface, a flat lid at `lid_z`, four sides.

    The optical face is the kernel's triangulation (`pipeline.trace.surface_mesh`),
    so Geant4 traces exactly the surface the kernel does.  Returns vertices
    (2 * ny * nx, 3) and faces wound outward.
    """
    from pipeline.trace.surface_mesh import heightfield_triangles

    verts, face_tris = heightfield_triangles(hf)       # normals down: outward for the solid below the lid
    nx, ny = len(hf.x), len(hf.y)
    n = nx * ny
    lid = verts.copy()
    lid[:, 2] = lid_z
    lid_tris = face_tris[:, ::-1] + n                   # normals up
    idx = np.arange(n).reshape(ny, nx)
    sides = []
    for ring in (idx[0, :], idx[:, -1], idx[-1, ::-1], idx[::-1, 0]):   # counter-clockwise from above
        a, b = ring[:-1], ring[1:]
        # the quad a, b (face) and b + n, a + n (lid), wound so its normal points out of the box
        sides.append(np.column_stack([a, b, b + n]))
        sides.append(np.column_stack([a, b + n, a + n]))
    faces = np.concatenate([face_tris, lid_tris, *sides])
    return np.concatenate([verts, lid]), closed_outward(np.concatenate([verts, lid]), faces, "heightfield")


def surface_tables(path) -> dict[str, float]:
    """The optical-surface property constants of a GDML this module wrote: "surface_PROPERTY" -> value.

    Reads only the file's head (the matrices come first), so it is cheap on a
    large trap.gdml; used to tell whether a trap.gdml still carries a design's optics.
    """
    import re

    pattern = re.compile(r'<matrix name="([A-Za-z0-9_]+_surface_[A-Z]+)" coldim="2" values="\S+ (\S+) ')
    out = {}
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if "<materials>" in line:
                break
            m = pattern.search(line)
            if m:
                out[m.group(1)] = float(m.group(2))
    return out


def design_tables(design) -> dict[str, float]:
    """What `surface_tables` reads back from a trap.gdml written for `design`."""
    return {f"{s.name}_{p}": float(v) for s in surfaces(design).values() for p, v in s.properties.items()}
