"""Design-file sections of the optimiser stage: `[surface]` and `[ga]`."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.schema import at_least, in_range, one_of, positive, setting


@dataclass(frozen=True)
class SurfaceSettings:
    nx: int = setting(64, at_least(2), "grid nodes along x (the optimiser's default grid)")
    ny: int = setting(64, at_least(2), "grid nodes along y")


@dataclass(frozen=True)
class GASettings:
    optimizer: str = setting("ga", one_of("ga", "cmaes"), "ga (the paper's) or cmaes")
    population: int = setting(200, at_least(2), "individuals per generation (paper: 200)")
    generations: int = setting(250, at_least(0), "generations to run")
    photons: int = setting(2000, at_least(1), "photons per fitness evaluation")
    seed: int = setting(1, at_least(0), "the run's one seed")
