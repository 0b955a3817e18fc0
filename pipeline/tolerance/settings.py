"""Design-file section of the tolerance analysis: `[tolerance]`.

Lengths in mm, angles in degrees.  The defaults are what an FDM print of a
part this size, mounted on its flange, should be expected to hold; where each
comes from is in its doc string and in docs/tolerance.md.  A design without
the section still gets these defaults from `pipeline tolerance` and from the
robust objective; `pipeline verify` runs the analysis only for a design that
has the section (it traces dozens of perturbed parts).
"""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.schema import at_least, in_range, non_negative, setting


@dataclass(frozen=True)
class ToleranceSettings:
    photons: int = setting(
        20_000, at_least(0),
        "photons per case, the same photons for the nominal part and every perturbed one (paired); "
        "0: `pipeline verify` skips the analysis")
    seed: int = setting(3, at_least(0), "seed of the common photons and of the random parts (differs from "
                        "verify's and the optimiser's seeds)")
    samples: int = setting(16, at_least(0), "random parts (every tolerance drawn at once) for p5, median "
                           "and worst")
    steps: int = setting(2, at_least(1), "one-at-a-time cases per side of each tolerance: values "
                         "k/steps x the tolerance, k = 1..steps (the plot's points)")
    offset: float = setting(
        0.3, non_negative,
        "rigid z offset of the mounted part, +- mm: the general tolerance of a 30-120 mm length "
        "(ISO 2768-m, +-0.3 mm) and an FDM part's dimensional accuracy (+-0.2-0.3 mm)")
    tilt: float = setting(
        0.2, in_range(0.0, 10.0),
        "tilt about x and about y, +- degrees: 0.3 mm of height difference across a flange ~90 mm "
        "wide (ISO 2768-K flatness over 30-100 mm is 0.2 mm)")
    warp: float = setting(
        0.3, non_negative,
        "peak amplitude of a smooth random warp, mm: an FDM part of ~100 mm lifts 0.1-0.5 mm at "
        "its corners as it cools (PLA; ABS/PETG more)")
    warp_degree: int = setting(
        3, in_range(2, 8),
        "highest total degree of the warp's Legendre terms (degree 2 and up: degrees 0 and 1 are "
        "the offset and the tilts)")
    layer: float = setting(
        0.2, non_negative,
        "layer height, mm: terraces along the print direction of reflector-print.stl (FDM 0.1-0.3 mm; "
        "0.2 mm is the slicers' standard profile); 0: no stair-stepping (a milled, polished or "
        "foil-covered face)")
    diffuse: float = setting(
        0.05, in_range(0.0, 1.0),
        "Lambertian fraction of the reflector as built (at least the design's): 0.05 is the total "
        "integrated scatter (4 pi sigma / lambda)^2 of 8 nm RMS roughness at 430 nm, a polished "
        "coating; a raw print (micrometre roughness) is nearly 1")
    reflectivity: float = setting(
        0.98, in_range(0.0, 1.0),
        "reflectivity of the reflector as built (at most the design's): 0.98, 3M ESR / Vikuiti "
        "foil's specular reflectance in the visible")
    robust_layers: bool = setting(
        False, None,
        "the robust objective ([ga] objective = \"robust\") also rounds the heights to whole layers: "
        "a crude stand-in for terraces on the optimiser's grid (its sloped cells between levels kept "
        "0.07 of a parallel-beam design whose exact terraces keep 0.00), so off by default")
    min_efficiency: float = setting(
        0.0, in_range(0.0, 1.0),
        "check: every case and the p5 of the random parts must reach this efficiency, within "
        "[verify] tolerance standard errors; 0: no check")
    max_loss: float = setting(
        1.0, in_range(0.0, 1.0),
        "check: no case and not the p5 of the random parts may lose more than this fraction of "
        "the nominal efficiency, beyond [verify] tolerance paired standard errors; 1: no check")

    @property
    def checked(self) -> bool:
        """Does the section ask for a verdict (a threshold is set)?"""
        return self.min_efficiency > 0.0 or self.max_loss < 1.0
