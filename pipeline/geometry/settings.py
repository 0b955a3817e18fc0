"""Design-file sections of the geometry stage: `[geometry]` and `[export]`.

Every length is in mm, in the box frame (DESIGN.md).  The cross-field checks
that need the box (flange vs walls, holes on the flange) are in
`GeometrySettings.validate_against`, which `pipeline.design` calls after
parsing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pipeline.schema import at_least, in_range, non_negative, one_of, positive, setting


def _pairs(v) -> str | None:
    if len(v) % 2:
        return f"must be a flat list x1, y1, x2, y2, ... (an even count), got {len(v)} numbers"
    return None


@dataclass(frozen=True)
class GeometrySettings:
    # -- smoothing --------------------------------------------------------
    smoothing_tolerance: float = setting(
        0.1, positive,
        "RMS departure of the smoothed optical face from the optimised heights at the grid nodes, mm")
    smoothing_max: float = setting(
        1.0, positive,
        "largest departure of the smoothed optical face from the optimised heights at any grid node, mm "
        "(reached where the optimiser clipped its surface or jumped steeply: the creases smoothing rounds)")
    max_slope: float = setting(
        50.0, in_range(1.0, 89.0),
        "steepest the optical face may be, degrees from horizontal: steeper faces make blades thinner "
        "than min_wall where they meet the walls or each other. The optimiser holds its whole face to "
        "it; smoothing a surface from elsewhere enforces it at the walls (wins over the departure "
        "bounds, reported), and geometry.json's optical_face_limits reports a face steeper elsewhere")
    min_radius: float = setting(
        2.0, non_negative,
        "smallest radius of curvature of the optical face, mm (a ball-end mill's radius; 0: no limit): "
        "the optimiser proposes nothing tighter, a surface within this and max_slope is fitted "
        "exactly instead of smoothed, and geometry.json's optical_face_limits reports a tighter face")
    sensor_clearance: float = setting(
        1.0, non_negative,
        "in front of a wall sensor, over its span widened by this and this deep into the box, the "
        "optical face stays above the sensor's top edge, mm (beyond, it may fall at max_slope)")
    mesh_tolerance: float = setting(
        0.05, positive,
        "largest departure of the meshed optical face from the smoothed surface (chord error), mm")
    max_refine: int = setting(
        32, in_range(1, 64),
        "largest subdivision of a grid cell (powers of two, cell by cell) used to meet mesh_tolerance")
    # -- the shell ----------------------------------------------------------
    thickness: float = setting(2.0, positive, "shell thickness behind the optical face, along the normal, mm")
    back: str = setting(
        "shell", one_of("shell", "flat"),
        'shell: a back offset along the normal; flat: a flat back, printable optical face up without supports')
    # -- mounting features ----------------------------------------------------
    wall_thickness: float = setting(8.0, positive, "thickness of the box walls the flange rests on, mm")
    flange_width: float = setting(8.0, positive, "flange extent outward from the inner wall faces, mm")
    flange_thickness: float = setting(3.0, positive, "flange plate thickness above the wall tops (z = box.height), mm")
    lip_width: float = setting(
        2.0, positive,
        "locating lip: a rim inside the box opening, flush with the inner wall faces, this wide, mm")
    holes: bool = setting(True, None, "drill the mounting (screw clearance) holes")
    hole_diameter: float = setting(3.4, positive, "screw clearance hole diameter, mm (M3: 3.4)")
    hole_positions: tuple[float, ...] = setting(
        (), _pairs,
        "hole centres as a flat list x1, y1, x2, y2, ... in the box frame, mm; "
        "empty: one over each corner of the walls")
    hole_segments: int = setting(48, at_least(8), "polygon sides of a meshed hole (circumscribed: never narrower)")
    # -- checks -----------------------------------------------------------------
    min_wall: float = setting(0.8, positive, "thinnest wall the printer can make, mm (checked on the part)")
    efficiency_photons: int = setting(
        20000, at_least(0),
        "photons traced on the optimised and the smoothed surface (same seed) to show what smoothing cost; 0 skips")

    def hole_centres(self, width: float, depth: float) -> list[tuple[float, float]]:
        """Hole centres in the box frame, mm (the default: over each wall corner)."""
        if not self.holes:
            return []
        if self.hole_positions:
            p = self.hole_positions
            return [(float(p[k]), float(p[k + 1])) for k in range(0, len(p), 2)]
        c = -0.5 * min(self.wall_thickness, self.flange_width)
        return [(c, c), (width - c, c), (width - c, depth - c), (c, depth - c)]

    def validate_against(self, design) -> tuple[str, str] | None:
        """Cross-field checks against the box: (key, problem) or None."""
        box = design.box
        w, d = box.width, box.depth
        if 2 * self.lip_width >= min(w, d):
            return "lip_width", f"{self.lip_width:g} mm leaves no opening in a {w:g} x {d:g} mm box"
        if self.lip_width < self.min_wall:
            return "lip_width", f"{self.lip_width:g} mm is thinner than min_wall ({self.min_wall:g} mm)"
        for key in ("thickness", "flange_thickness"):
            if getattr(self, key) < self.min_wall:
                return key, f"{getattr(self, key):g} mm is thinner than min_wall ({self.min_wall:g} mm)"
        r = self.hole_diameter / 2
        reach = min(self.wall_thickness, self.flange_width)
        for k, (hx, hy) in enumerate(self.hole_centres(w, d)):
            where = f"hole {k + 1} at ({hx:g}, {hy:g})"
            # distance outside the opening (>0 when over the walls) and inside the flange edge
            out = max(-hx, hx - w, -hy, hy - d)
            edge = min(hx + self.flange_width, w + self.flange_width - hx,
                       hy + self.flange_width, d + self.flange_width - hy)
            if out < r + self.min_wall:
                return ("hole_positions",
                        f"{where}: must sit over the walls, at least {r + self.min_wall:g} mm "
                        f"outside the box opening (is {out:g} mm)")
            if edge < r + self.min_wall:
                return ("hole_positions",
                        f"{where}: needs {r + self.min_wall:g} mm to the flange edge (has {edge:g} mm)")
            if out > reach + 1e-9:
                return "hole_positions", f"{where}: not over the walls (they are {self.wall_thickness:g} mm thick)"
        centres = self.hole_centres(w, d)
        for a in range(len(centres)):
            for b in range(a):
                if math.dist(centres[a], centres[b]) < 2 * r + self.min_wall:
                    return "hole_positions", f"holes {b + 1} and {a + 1} overlap"
        return None


@dataclass(frozen=True)
class ExportSettings:
    stl: bool = setting(True, None, "write reflector.stl (binary, box frame)")
    threemf: bool = setting(True, None, "write reflector.3mf (box frame)")
    step: bool = setting(True, None, "write reflector.step (B-spline optical face, box frame)")
    print_stl: bool = setting(True, None, "write reflector-print.stl, oriented for printing (transform in geometry.json)")
    gdml: bool = setting(True, None, "write reflector.gdml (the part for Geant4) and trap.gdml (the whole trap, "
                                     "a runnable Geant4 world; docs/geant4.md)")
    step_volume_tolerance: float = setting(
        0.01, in_range(0.0, 1.0, open_lo=True), "largest relative STEP vs STL volume difference (checked)")
