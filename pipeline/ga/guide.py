"""The light guide's height as one more gene (`[ga] guide = true`): the paper's X-ARAPUCA step.

The paper (Sec. 5) proposes to optimise "not only the reflective surface but
also the height of the light guide".  With ``[ga] guide = true`` the guide's
``bottom`` (mm above the window) joins the genes; its thickness, index and
absorption stay the design's.  It moves within what keeps it clear of the
window and of the reflector: from `surface.floor` of the box height above
the window up to where the reflector, at least a gap above the guide's top
face, still fits under the box top.  Each candidate's reflector floor
follows its guide (`floor`), and each is traced with its own guide
(`scene`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pipeline.ga.fabrication import GUIDE_CLEARANCE


class GuideGene:
    """The range of the guide's bottom and what a value of it means.

    Attributes
    ----------
    lo, hi : float, mm
        The bottom's range.
    start : float, mm
        The design's own bottom (clipped into the range): where the search starts.
    """

    def __init__(self, design):
        g = design.guide
        H = design.box.height
        self.thickness = float(g.thickness)
        self.gap = GUIDE_CLEARANCE * H
        self.surface_floor = float(design.surface.floor * H)
        self.lo = self.surface_floor
        # the reflector's floor (guide top + gap) must leave room below the box top
        self.hi = max(self.lo, H - self.thickness - self.gap - self.surface_floor)
        self.start = float(np.clip(g.bottom, self.lo, self.hi))

    def clip(self, bottom) -> np.ndarray:
        """The guide's bottom clipped into its range, mm."""
        return np.clip(np.asarray(bottom, dtype=np.float64), self.lo, self.hi)

    def floor(self, bottom) -> np.ndarray:
        """The reflector's lowest height over a guide at `bottom`, mm."""
        return np.maximum(self.surface_floor, self.clip(bottom) + self.thickness + self.gap)

    def span(self) -> float:
        return float(self.hi - self.lo)


def scene_with_guide(scene, bottom: float):
    """`scene` with its light guide moved to `bottom` (same thickness and optics)."""
    g = scene.guide
    thickness = g.top - g.bottom
    return scene.replace(guide=dataclasses.replace(g, bottom=float(bottom), top=float(bottom) + thickness))


def design_with_guide(design, bottom: float):
    """`design` with its [guide] bottom at `bottom` (for shape and verify of the result)."""
    return design.replace(guide=dataclasses.replace(design.guide, bottom=float(bottom)))
