"""Design-file sections of the optimiser stage: `[surface]` and `[ga]`.

Every setting has a default, so a design without these sections is valid.
The command line (`pipeline optimize --population ...`) overrides the `[ga]`
values through `override`, with the same checks.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from pipeline.errors import InputError
from pipeline.schema import at_least, in_range, one_of, positive, setting


@dataclass(frozen=True)
class SurfaceSettings:
    nx: int = setting(64, at_least(2), "grid nodes along x (the optimiser's default grid)")
    ny: int = setting(64, at_least(2), "grid nodes along y")
    modes: int = setting(8, at_least(0), "chromosome: keep the lowest K x K Fourier modes "
                         "(|ky| < K, kx < K); 0 keeps every mode of the grid (the paper)")
    floor: float = setting(0.02, in_range(0.0, 1.0, open_lo=True),
                           "lowest allowed height, as a fraction of the box height")

    @staticmethod
    def validate_against(s: "SurfaceSettings", design) -> tuple[str, str] | None:
        if s.modes and 2 * s.modes - 1 > s.ny:
            return "modes", f"2*modes-1 = {2 * s.modes - 1} exceeds ny = {s.ny}"
        if s.modes and s.modes > s.nx // 2 + 1:
            return "modes", f"modes = {s.modes} exceeds nx//2+1 = {s.nx // 2 + 1}"
        return None


@dataclass(frozen=True)
class GASettings:
    optimizer: str = setting("ga", one_of("ga", "cmaes"), "ga (the paper's) or cmaes")
    population: int = setting(200, at_least(2), "individuals per generation (paper: 200)")
    generations: int = setting(250, at_least(0), "generations to run")
    photons: int = setting(2000, at_least(1), "photons per fitness evaluation")
    seed: int = setting(1, at_least(0), "the run's one seed")
    batches: int = setting(10, at_least(1), "M: paired samples per individual for the sign test "
                           "(the photons are split into M equal groups)")
    survival: float = setting(0.3, in_range(0.0, 1.0, open_lo=True),
                              "fraction of the population kept by truncation (the mating pool)")
    elites: int = setting(2, at_least(0), "best individuals copied unchanged (and re-evaluated)")
    mutation_rate: float = setting(0.05, in_range(0.0, 1.0), "probability that a gene mutates")
    mutation_size: float = setting(0.02, positive, "largest mutation of a gene, as a fraction "
                                   "of the box height (genes are Fourier amplitudes in mm)")
    mutation_decay: float = setting(0.0, at_least(0.0), "a gene of frequency level k = max(|ky|, kx) "
                                    "mutates by at most mutation_size / (1 + k)^decay; 0: one size for all (the paper)")
    retrace_photons: int = setting(200_000, at_least(1),
                                   "fresh photons for the final re-trace of the best")
    sigma: float = setting(0.05, positive, "cmaes: initial step size, fraction of the box height")

    @staticmethod
    def validate_against(s: "GASettings", design) -> tuple[str, str] | None:
        if s.photons % s.batches:
            return "photons", f"{s.photons} photons do not split into batches = {s.batches} equal groups"
        if s.elites >= s.population:
            return "elites", f"must be < population ({s.population}), got {s.elites}"
        return None


def override(settings: GASettings, source: str = "command line", **values) -> GASettings:
    """Return `settings` with the non-None `values` replaced, each checked like the file.

    Raises
    ------
    InputError
        Naming the option (``--population``) and the problem.
    """
    fields = {f.name: f for f in dataclasses.fields(GASettings)}
    changes = {}
    for name, value in values.items():
        if value is None:
            continue
        check = fields[name].metadata.get("check")
        problem = check(value) if check else None
        if problem:
            raise InputError(source, f"--{name}", problem)
        changes[name] = value
    out = dataclasses.replace(settings, **changes)
    problem = GASettings.validate_against(out, None)
    if problem:
        raise InputError(source, f"--{problem[0]}", problem[1])
    return out
