"""Design-file section of the verification stage: `[verify]`.

Every length is in mm, every angle in degrees.  Defaults and where they come
from are in docs/verification.md.
"""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.schema import at_least, in_range, length, non_negative, one_of, positive, setting


@dataclass(frozen=True)
class VerifySettings:
    photons: int = setting(1_000_000, at_least(1), "photons for the re-trace of the exported part")
    geant4_photons: int = setting(
        20_000, at_least(1),
        "photons for the re-trace with --engine geant4 (Geant4 traces ~1,000 photons/s on an ARAPUCA "
        "part on 2 cores: docs/benchmarks.md)")
    seed: int = setting(
        2, at_least(0),
        "photon seed of the re-trace (differs from the optimiser's claim seeds, so the samples are independent)")
    tolerance: float = setting(
        3.0, positive,
        "allowed difference between re-traced and claimed efficiency, in combined standard errors")
    max_loss: float = setting(
        0.02, in_range(0.0, 1.0),
        "fraction of the optimiser's claimed efficiency the exported part may lose (what smoothing "
        "and meshing may cost), on top of `tolerance` standard errors")
    min_wall: float = setting(0.8, positive, "thinnest wall the printer can make, mm")
    max_overhang: float = setting(
        45.0, in_range(0.0, 90.0), "largest overhang (face angle from the vertical) printable without supports, degrees")
    supports: str = setting(
        "auto", one_of("auto", "yes", "no"),
        "may the print use supports: auto = yes for geometry.back = \"shell\", no for \"flat\"")
    printer_volume: tuple[float, ...] = setting(
        (250.0, 210.0, 220.0), length(3, positive), "printer build volume x, y, z, mm (the part may turn about z)")
    hole_tolerance: float = setting(0.2, positive, "allowed hole diameter and position error, mm")
    box_tolerance: float = setting(0.05, non_negative, "how far the part may stray out of the box frame, mm")
    step_tolerance: float = setting(0.01, positive, "absolute linear deflection of the STEP tessellation, mm")
    frame_rays: int = setting(4096, at_least(16), "rays up through the window that must all meet the optical face")
