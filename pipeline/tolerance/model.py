"""The tolerance model: what may differ between the designed part and the one mounted in the box.

One `Perturbation` holds every way a part may differ: a rigid z offset and
tilts about x and y (mounting), a smooth warp (cooling), layer terraces
along the build axis (printing) and the reflector's finish (its Lambertian
fraction and reflectivity as built).  They act in the order they happen:
the part is printed (terraces, in its own frame), warps, and is then
mounted (tilted about the centre of its mounting plane -- the wall tops,
``(W/2, D/2, H)`` -- and offset along z).

From `[tolerance]` come the one-at-a-time cases (`one_at_a_time`: each
tolerance alone, at ``k/steps`` of its size on either side) and the random
parts (`random_parts`: every tolerance at once, the mounting and warp drawn
uniformly within their bands, the layers and finish those of the process).

The same model acts on a triangle mesh (`mount_mesh`, for the analysis of
a real part) and on heightfields on a grid (`perturb_heights`, for the
robust objective of the optimiser), and on the scene (`as_built`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from pipeline.tolerance.warp import Warp

#: Spawn keys of the tolerance analysis' seeds (under `[tolerance] seed`).
KEY_WARP, KEY_PARTS = 1, 2
#: A perturbed reflector is kept this far (mm) above the window (or the guide's
#: top face): a part cannot pass through them, it rests on them.
CLEARANCE_MM = 1e-3


@dataclass(frozen=True)
class Perturbation:
    """How one part differs from the design (zero: not at all).

    Attributes
    ----------
    offset : float, mm
        Rigid shift along +z.
    tilt_x, tilt_y : float, degrees
        Rotations about the x axis (the line y = D/2, z = H) and the y axis
        (x = W/2, z = H), right-handed; tilt_x first.
    warp : float, mm
        Signed peak amplitude of warp field number `warp_index`.
    warp_index : int
    layer : float, mm
        Layer height of the terraces along the build axis; 0: none.
    diffuse : float or None
        The reflector's Lambertian fraction as built (the design's when it is larger).
    reflectivity : float or None
        The reflector's reflectivity as built (the design's when it is smaller).
    """

    offset: float = 0.0
    tilt_x: float = 0.0
    tilt_y: float = 0.0
    warp: float = 0.0
    warp_index: int = 0
    layer: float = 0.0
    diffuse: float | None = None
    reflectivity: float | None = None

    @property
    def moves(self) -> bool:
        """Does it move or bend the surface (beyond layers and finish)?"""
        return bool(self.offset or self.tilt_x or self.tilt_y or self.warp)

    def to_dict(self) -> dict:
        return {"offset_mm": self.offset, "tilt_x_deg": self.tilt_x, "tilt_y_deg": self.tilt_y,
                "warp_mm": self.warp, "warp_index": self.warp_index, "layer_mm": self.layer,
                "diffuse": self.diffuse, "reflectivity": self.reflectivity}


@dataclass(frozen=True)
class Case:
    """One one-at-a-time case: the tolerance's kind, its value (in `unit`) and the perturbation."""

    kind: str
    value: float
    unit: str
    perturbation: Perturbation


#: The one-at-a-time kinds, in the order the analysis lists them, with their units.
KINDS = {"offset": "mm", "tilt_x": "degrees", "tilt_y": "degrees", "warp": "mm",
         "layer": "mm", "diffuse": "fraction", "reflectivity": "fraction"}


def one_at_a_time(settings, design) -> list[Case]:
    """Each tolerance of `settings` alone, at k/steps of its size (both signs where it has two)."""
    n = settings.steps
    fractions = [k / n for k in range(1, n + 1)]
    signed = [-f for f in reversed(fractions)] + fractions
    cases = []
    for kind, size in (("offset", settings.offset), ("tilt_x", settings.tilt), ("tilt_y", settings.tilt)):
        if size > 0:
            cases += [Case(kind, f * size, KINDS[kind], Perturbation(**{kind: f * size})) for f in signed]
    if settings.warp > 0:
        cases += [Case("warp", f * settings.warp, "mm", Perturbation(warp=f * settings.warp)) for f in signed]
    if settings.layer > 0:
        cases += [Case("layer", f * settings.layer, "mm", Perturbation(layer=f * settings.layer))
                  for f in fractions]
    d0 = design.optics.diffuse.reflector
    if settings.diffuse > d0:
        cases += [Case("diffuse", d0 + f * (settings.diffuse - d0), "fraction",
                       Perturbation(diffuse=d0 + f * (settings.diffuse - d0))) for f in fractions]
    r0 = design.optics.reflectivity.reflector
    if settings.reflectivity < r0:
        cases += [Case("reflectivity", r0 + f * (settings.reflectivity - r0), "fraction",
                       Perturbation(reflectivity=r0 + f * (settings.reflectivity - r0))) for f in fractions]
    return cases


def random_parts(settings, n: int, seed: int) -> list[Perturbation]:
    """`n` parts with every tolerance at once: offset and tilts uniform in +-their size, a warp
    of its own shape (field 1, 2, ...) and amplitude uniform in [0, warp], the process's layers
    and finish."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(KEY_PARTS,)))
    parts = []
    for k in range(n):
        o, tx, ty, w = rng.uniform(-1.0, 1.0, 3).tolist() + [float(rng.uniform(0.0, 1.0))]
        parts.append(Perturbation(offset=o * settings.offset, tilt_x=tx * settings.tilt,
                                  tilt_y=ty * settings.tilt, warp=w * settings.warp, warp_index=k + 1,
                                  layer=settings.layer, diffuse=settings.diffuse,
                                  reflectivity=settings.reflectivity))
    return parts


def warp_field(settings, design, index: int, seed: int) -> Warp:
    """Warp field number `index` of the analysis seeded by `seed`."""
    ss = np.random.SeedSequence(seed, spawn_key=(KEY_WARP, int(index)))
    return Warp.from_seed(design.box.width, design.box.depth, settings.warp_degree, ss)


def as_built(scene, p: Perturbation):
    """The scene with the reflector's finish of `p` (never better than the design's)."""
    changes = {}
    if p.diffuse is not None and p.diffuse > scene.diffuse_reflector:
        changes["diffuse_reflector"] = float(p.diffuse)
    if p.reflectivity is not None and p.reflectivity < scene.r_reflector:
        changes["r_reflector"] = float(p.reflectivity)
    return scene.replace(**changes) if changes else scene


def rotation(tilt_x: float, tilt_y: float) -> np.ndarray:
    """R = R_y(tilt_y) R_x(tilt_x), degrees, ``(3, 3)``."""
    a, b = math.radians(tilt_x), math.radians(tilt_y)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(a), -math.sin(a)], [0.0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0.0, math.sin(b)], [0.0, 1.0, 0.0], [-math.sin(b), 0.0, math.cos(b)]])
    return ry @ rx


def floor_height(design) -> float:
    """The lowest a perturbed reflector may reach, mm: just above the window or the guide."""
    return design.reflector_floor + CLEARANCE_MM


def mount_mesh(vertices: np.ndarray, p: Perturbation, design, warp: Warp | None) -> tuple[np.ndarray, float]:
    """Vertices ``(n, 3)`` (box frame, mm) warped and mounted as `p` says; and how far (mm) the part
    would have dipped below `floor_height` (it is kept there: it rests on the window or guide)."""
    b = design.box
    v = np.array(vertices, dtype=np.float64)
    if p.warp:
        v[:, 2] += p.warp * warp(v[:, 0], v[:, 1])
    if p.tilt_x or p.tilt_y:
        pivot = np.array([0.5 * b.width, 0.5 * b.depth, b.height])
        v = (v - pivot) @ rotation(p.tilt_x, p.tilt_y).T + pivot
    v[:, 2] += p.offset
    return _kept_above(v, design)


def _kept_above(v: np.ndarray, design) -> tuple[np.ndarray, float]:
    floor = floor_height(design)
    dip = float(max(0.0, floor - v[:, 2].min()))
    if dip:
        v[:, 2] = np.maximum(v[:, 2], floor)
    return v, dip


def layer_top(design) -> float:
    """Build height origin of a heightfield printed face up (`pipeline shape`'s print copy): the
    part's top, mm -- the flange's top, or the back's when the shell is thicker than the flange."""
    g = design.geometry
    return design.box.height + max(g.flange_thickness, g.thickness)


def quantise_heights(z: np.ndarray, layer: float, top: float) -> np.ndarray:
    """Heights of a face printed face up in layers: build height ``top - z`` rounded to whole layers."""
    return top - layer * np.floor((top - z) / layer + 0.5)


def perturb_heights(zs: np.ndarray, x: np.ndarray, y: np.ndarray, p: Perturbation, design,
                    warp: Warp | None) -> np.ndarray:
    """Heightfields ``(P, ny, nx)`` (mm) perturbed as `p` says, on the same grid.

    Layers are the heights quantised along z (`quantise_heights`, face-up
    print); the tilts move each node along z only (the sideways shift,
    ``(z - H) sin(tilt)``, under 0.1 mm for a 15 mm box at 0.3 degrees, is
    left out: the grid stays the grid).  The result is kept above
    `floor_height`.
    """
    b = design.box
    z = np.array(zs, dtype=np.float64)
    if p.layer > 0:
        z = quantise_heights(z, p.layer, layer_top(design))
    X, Y = np.meshgrid(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
    if p.warp:
        z = z + p.warp * warp(X, Y)
    if p.tilt_x or p.tilt_y:
        a, c = math.radians(p.tilt_x), math.radians(p.tilt_y)
        # z of R_y(c) R_x(a) applied about (W/2, D/2, H)
        z1 = b.height + (Y - 0.5 * b.depth) * math.sin(a) + (z - b.height) * math.cos(a)
        z = b.height + (z1 - b.height) * math.cos(c) - (X - 0.5 * b.width) * math.sin(c)
    z = z + p.offset
    return np.maximum(z, floor_height(design))


def with_finish(p: Perturbation, settings) -> Perturbation:
    """`p` with the process's layers and finish of `settings`."""
    return replace(p, layer=settings.layer, diffuse=settings.diffuse, reflectivity=settings.reflectivity)
