"""Mounting features as plain numbers: flange, locating lip, holes (box frame, mm).

Both the mesh (manifold3d) and the STEP (OCP) builders read this one layout,
so the two exports are the same part.

The part, as a set (see docs/geometry.md):

    Part = (Above ∩ Keep) − Holes
    Above = {z >= h(x, y) inside the opening} ∪ {z >= H over the flange}
    Keep  = Back ∪ Rim        (shell)   |   {z <= z_top}   (flat back)
    Rim   = flange outline minus the lip's inner outline, z <= flange top
    Back  = {z <= back(x, y)} over the opening shrunk by lip_width / 2

so the optical face is the only thing below the wall tops inside the box,
besides the lip, whose outer faces are flush with the inner wall faces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Layout:
    width: float           # W, mm
    depth: float           # D, mm
    height: float          # H, the wall tops, mm
    flange_width: float
    flange_bottom: float   # = H: the flange rests on the walls
    flange_top: float
    lip_width: float
    back: str              # "shell" | "flat"
    z_top: float           # flat back plane (flat) or the highest point of the part (shell)
    z_low: float           # below everything (construction only)
    holes: tuple           # ((x, y), ...)
    hole_diameter: float
    hole_segments: int

    @property
    def outline(self) -> tuple[float, float, float, float]:
        """Flange outline x0, x1, y0, y1."""
        f = self.flange_width
        return (-f, self.width + f, -f, self.depth + f)

    def inset(self, d: float) -> tuple[float, float, float, float]:
        """The box opening shrunk by d on every side: x0, x1, y0, y1."""
        return (d, self.width - d, d, self.depth - d)

    def summary(self) -> dict:
        return {
            "flange": {"outline_mm": list(self.outline), "bottom_z_mm": self.flange_bottom,
                       "top_z_mm": self.flange_top, "width_mm": self.flange_width,
                       "thickness_mm": self.flange_top - self.flange_bottom},
            "lip": {"width_mm": self.lip_width, "outer": "flush with the inner wall faces",
                    "inner_outline_mm": list(self.inset(self.lip_width))},
            "holes": [{"x_mm": x, "y_mm": y, "diameter_mm": self.hole_diameter,
                       "z_mm": [self.flange_bottom, self.flange_top]} for x, y in self.holes],
            "back": self.back,
        }


def make_layout(design, z_face_max: float, z_back_max: float) -> Layout:
    """The feature layout for a design whose optical face peaks at z_face_max.

    z_back_max : highest point of the offset back (shell), mm.
    """
    g = design.geometry
    box = design.box
    flange_top = box.height + g.flange_thickness
    if g.back == "flat":
        z_top = max(z_face_max + g.thickness, flange_top)
        flange_top = z_top                     # one flat plane: prints without supports
    else:
        z_top = max(z_back_max, flange_top)
    return Layout(
        width=box.width, depth=box.depth, height=box.height,
        flange_width=g.flange_width, flange_bottom=box.height, flange_top=flange_top,
        lip_width=g.lip_width, back=g.back, z_top=z_top, z_low=-1.0,
        holes=tuple(g.hole_centres(box.width, box.depth)),
        hole_diameter=g.hole_diameter, hole_segments=g.hole_segments,
    )


def hole_polygon_radius(diameter: float, segments: int) -> float:
    """Circumradius of a regular polygon whose inscribed circle has `diameter`."""
    return 0.5 * diameter / np.cos(np.pi / segments)


def hole_polygon_area(diameter: float, segments: int) -> float:
    r = hole_polygon_radius(diameter, segments)
    return 0.5 * segments * r * r * np.sin(2 * np.pi / segments)
