"""Design-file sections of the optimiser stage: `[surface]` and `[ga]`.

Every setting has a default, so a design without these sections is valid.
The command line (`pipeline optimize --population ...`) overrides the `[ga]`
values through `override`, with the same checks.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from pipeline.errors import InputError
from pipeline.schema import at_least, in_range, one_of, parse_section, positive, setting

#: Largest grid side the optimiser accepts: a 1024 x 1024 grid is 2 M triangles per
#: individual (about 100 MB of planes each), already more than any box needs.
MAX_GRID_NODES = 1024

#: The default grid's nodes per side.
GRID_NODES = 64
#: The default grid of a parallel beam on a wall sensor under the portfolio: nodes along the
#: window's longer side, the shorter side's in proportion (square cells; at least GRID_NODES).
#: A directed beam's resonances are about +-1 mm wide, and the kernel traces two flat
#: triangles per cell: on 64 x 64 nodes the facets themselves (1-2 mm wide) decide the light
#: (on a zoo design's 97 x 59 mm window one radial profile traces 0.918 on 64 x 64 nodes, and
#: 0.959 / 0.971 / 0.980 on 128 / 256 / 512 per side: docs/optimizer.md, "A finer grid").
DIRECTED_GRID_NODES = 128
#: In that case the result is written on a grid this many times finer (each cell split in
#: OUTPUT_REFINE x OUTPUT_REFINE; `output_axes`).  The portfolio's surface is a polynomial,
#: defined between the nodes too, and the part `pipeline shape` exports is meshed to within
#: 0.05 mm of the smooth surface through the nodes, not to the optimiser's facets: on the
#: finer grid the surface the result claims is, to its facets, the part.  Measured on 37
#: perfect-mirror designs (docs/optimizer.md, "The result on a finer grid"): higher by more
#: than 0.1 % on 28, lower on 3 by at most 0.32 %, and every one >= 0.95 (the tall zoo box
#: 0.9396 -> 0.9638); 4 x finer adds a little more, at 4 x the nodes (and shape time) of 2 x.
OUTPUT_REFINE = 2


def _grid_nodes_check(v) -> str | None:
    return None if v == 0 else in_range(2, MAX_GRID_NODES)(v)


@dataclass(frozen=True)
class SurfaceSettings:
    nx: int = setting(0, _grid_nodes_check, "grid nodes along x (the optimiser's grid); 0: the "
                      f"default, {DIRECTED_GRID_NODES} nodes along the window's longer side and the "
                      f"shorter in proportion for a parallel beam on a wall sensor and the portfolio "
                      f"optimiser (at least {GRID_NODES}; its result is then written on a grid "
                      f"{OUTPUT_REFINE} times as fine, each cell split), else {GRID_NODES}; a set nx "
                      f"or ny is the result's grid too")
    ny: int = setting(0, _grid_nodes_check, "grid nodes along y; 0: the default (as nx)")
    basis: str = setting("auto", one_of("auto", "fft", "legendre"),
                         "chromosome: legendre (tensor-product Legendre polynomials: non-periodic, "
                         "quadratics exact), fft (the paper's 2-D real FFT of the grid), or auto: "
                         "legendre for the portfolio optimiser, fft for ga and cmaes")
    modes: int = setting(0, at_least(0), "fft: keep the lowest K x K Fourier modes "
                         "(|ky| < K, kx < K), 0 keeps every mode of the grid (the paper); "
                         "legendre: degrees 0..K-1 per axis, K^2 genes, 0 = 6 (the portfolio's "
                         "fine chromosome; it searches degree <= 2 first)")
    floor: float = setting(0.02, in_range(0.0, 1.0, open_lo=True),
                           "lowest allowed height, as a fraction of the box height")

    def resolved(self, optimizer: str) -> tuple[str, int]:
        """(basis, modes) in effect for `optimizer` (``auto`` and ``modes = 0`` resolved)."""
        basis = self.basis
        if basis == "auto":
            basis = "legendre" if optimizer == "portfolio" else "fft"
        modes = self.modes
        if basis == "legendre" and modes == 0:
            modes = 6
        return basis, modes

    @staticmethod
    def validate_against(s: "SurfaceSettings", design) -> tuple[str, str] | None:
        optimizer = getattr(getattr(design, "ga", None), "optimizer", "portfolio")
        basis, modes = s.resolved(optimizer)
        if design is not None:
            nx, ny = grid_nodes(design, s)
            s = dataclasses.replace(s, nx=nx, ny=ny)
        if basis == "legendre":
            if modes > min(s.nx, s.ny):
                if s.modes == 0:
                    # the user set the grid, not the modes: name the key they wrote
                    key = "nx" if s.nx < modes else "ny"
                    return key, (f"{getattr(s, key)} nodes cannot hold the default legendre chromosome "
                                 f"(degrees 0..{modes - 1}, {modes} nodes a side): set {key} >= {modes}, "
                                 f"or surface.modes <= {min(s.nx, s.ny)}")
                return "modes", f"modes = {modes} exceeds the grid ({s.nx} x {s.ny} nodes)"
            if optimizer == "portfolio" and min(s.nx, s.ny) < 3:
                return "nx", "the portfolio optimiser needs a grid of at least 3 x 3 nodes"
            return None
        if optimizer == "portfolio":
            return "basis", "the portfolio optimiser uses the legendre basis (or auto)"
        if modes and 2 * modes - 1 > s.ny:
            return "modes", f"2*modes-1 = {2 * modes - 1} exceeds ny = {s.ny}"
        if modes and modes > s.nx // 2 + 1:
            return "modes", f"modes = {modes} exceeds nx//2+1 = {s.nx // 2 + 1}"
        return None


def grid_nodes(design, surface: SurfaceSettings | None = None) -> tuple[int, int]:
    """(nx, ny): the optimiser's grid for `design` (its `[surface]` nx, ny; 0 resolved).

    A 0 takes the default: for a parallel beam on a wall sensor searched by
    the portfolio, DIRECTED_GRID_NODES along the window's longer side and the
    shorter side in proportion (at least GRID_NODES); otherwise GRID_NODES.
    A window sensor's optimum is a paraboloid focusing after one reflection,
    which the facets do not decide (on 16 zoo designs the finer grid gave the
    same results in 1.3-1.7x the time); the paper's GA and pycma keep
    GRID_NODES (their FFT chromosome has a gene per mode of the grid).
    """
    s = design.surface if surface is None else surface
    nx, ny = GRID_NODES, GRID_NODES
    if _directed_on_wall(design):
        w, d = design.box.width, design.box.depth
        cells = (DIRECTED_GRID_NODES - 1) / max(w, d)     # per mm, square cells
        nx = max(GRID_NODES, round(cells * w) + 1)
        ny = max(GRID_NODES, round(cells * d) + 1)
    return (s.nx or nx), (s.ny or ny)


def grid_axes(design) -> tuple[np.ndarray, np.ndarray]:
    """The optimiser's grid nodes ``(x (nx,), y (ny,))`` from wall to wall, mm (`grid_nodes`)."""
    nx, ny = grid_nodes(design)
    return np.linspace(0.0, design.box.width, nx), np.linspace(0.0, design.box.depth, ny)


def _directed_on_wall(design) -> bool:
    """A parallel beam, a wall sensor, the portfolio: the case whose facets decide the light."""
    optimizer = getattr(getattr(design, "ga", None), "optimizer", "portfolio")
    on_wall = any(sensor.face != "window" for sensor in design.sensors)
    return design.source.kind == "parallel" and on_wall and optimizer == "portfolio"


def output_refine(design) -> int:
    """How many times finer than the optimiser's grid its result is written (1: on it).

    OUTPUT_REFINE for a parallel beam on a wall sensor under the portfolio on
    its default grid (``[surface]`` nx and ny both 0); a grid the design sets is
    the result's grid too.
    """
    s = design.surface
    return OUTPUT_REFINE if _directed_on_wall(design) and s.nx == 0 and s.ny == 0 else 1


def output_axes(design) -> tuple[np.ndarray, np.ndarray]:
    """The grid the optimiser's result is written on: `grid_axes` with each cell split
    `output_refine` times, so the optimiser's nodes are among its nodes."""
    f = output_refine(design)
    return tuple(np.linspace(0.0, axis[-1], f * (axis.size - 1) + 1) for axis in grid_axes(design))


@dataclass(frozen=True)
class GASettings:
    optimizer: str = setting("portfolio", one_of("portfolio", "ga", "cmaes"),
                             "portfolio (ours: physical families, coarse-to-fine CMA-ES restarts, races "
                             "on fresh photons), ga (the paper's operators) or cmaes (pycma, a baseline)")
    # issue 12 (pipeline/ga/robust.py): what the fitness is
    objective: str = setting("nominal", one_of("nominal", "robust"),
                             "nominal: the efficiency of the surface as designed; robust: its mean "
                             "efficiency over random parts of the [tolerance] model (mounting offset, "
                             "tilts, warp, the reflector's finish as built), one part per batch, on "
                             "common photons (docs/tolerance.md)")
    evaluations: int = setting(5000, at_least(1), "fitness evaluations the run may spend (every "
                               "optimizer; ga and cmaes: population x (generations + 1) unless "
                               "generations is set)")
    population: int = setting(200, at_least(2), "ga and cmaes: individuals per generation (paper: 200)")
    generations: int = setting(0, at_least(0), "ga and cmaes: generations after the initial one; "
                               "0: as many as `evaluations` allows")
    photons: int = setting(2000, at_least(1), "photons per fitness evaluation (portfolio: the most; "
                           "it starts at a quarter and doubles as the search narrows)")
    seed: int = setting(1, at_least(0), "the run's one seed")
    batches: int = setting(10, at_least(1), "M: paired samples per individual for the sign test "
                           "(the photons are split into M equal groups)")
    survival: float = setting(0.3, in_range(0.0, 1.0, open_lo=True),
                              "fraction of the population kept by truncation (the mating pool)")
    initial: str = setting("spheres", one_of("spheres", "focused"),
                           "initial population: spheres centred on the detector (the paper) or "
                           "focused: spheres whose paraxial focus (R/2 below the vertex) is the detector")
    planes: float = setting(0.0, in_range(0.0, 1.0), "fraction of the initial population that are flat "
                            "planes at heights spread evenly from the lowest allowed (the sensor "
                            "uncovered) to the box height, in place of the flattest sections")
    elites: int = setting(2, at_least(0), "best individuals copied unchanged (and re-evaluated; ours, not the paper's)")
    elite_pool: bool = setting(True, None, "elites keep their fitness samples: re-evaluated every "
                               "generation on its photons and pooled, so the estimate sharpens "
                               "(false: re-ranked on one generation's photons like any child; the "
                               "paper names no elites: both are ours)")
    displace_alpha: float = setting(0.05, in_range(0.0, 1.0, open_lo=True),
                                    "with elite_pool: a child displaces the weakest elite only when "
                                    "the one-sided sign test over the M paired batches gives p < alpha")
    mutation_rate: float = setting(0.05, in_range(0.0, 1.0), "probability that a gene mutates")
    mutation_size: float = setting(0.02, positive, "largest mutation of a gene, as a fraction "
                                   "of the box height (genes are Fourier or Legendre amplitudes in mm)")
    mutation_decay: float = setting(0.0, at_least(0.0), "a gene of frequency level k = max(|ky|, kx) "
                                    "mutates by at most mutation_size / (1 + k)^decay; 0: one size for all (the paper)")
    screen: float = setting(0.1, in_range(0.0, 1.0, open_lo=True),
                            "ga: after generation 0, the share of `photons` every individual is "
                            "traced on first, rounded up to whole batches; only the carried elites, "
                            "the challenger and the best `finalists` of the rest by that screening "
                            "get all `photons` (ours; 1: every individual gets them all, the paper "
                            "exactly)")
    finalists: float = setting(0.05, in_range(0.0, 1.0, open_lo=True),
                               "ga, screened (`screen`): the share of the population, best by the "
                               "screening, that is traced on all `photons` beside the carried ones")
    retrace_photons: int = setting(200_000, at_least(1),
                                   "fresh photons for the final re-trace of the best")
    sigma: float = setting(0.05, positive, "cmaes: initial step size, fraction of the box height")
    cma_noise: bool = setting(True, None, "cmaes: pycma's NoiseHandler (UH-CMA-ES): re-evaluate a few "
                              "individuals on fresh photons each generation, raise sigma when the ranks "
                              "are noise")

    guide: bool = setting(False, None, "portfolio: the light guide's bottom is one more gene, moved "
                          "within what keeps it clear of the window and the reflector (the paper's "
                          "X-ARAPUCA step); needs a [guide]")

    def generations_to_run(self) -> int:
        """ga and cmaes: generations after the initial one (`generations`, or from `evaluations`)."""
        if self.generations:
            return self.generations
        return max(0, -(-self.evaluations // self.population) - 1)

    def screen_photons(self) -> int:
        """ga: the photons every individual of a generation is traced on first (`screen`).

        ``screen * photons`` rounded up to a whole number of photons a batch, so
        the screening splits into the same M batches as the full trace: at least
        one a batch, at most all `photons` (then the run is not screened).
        """
        per_batch = math.ceil(self.photons * self.screen / self.batches - 1e-9)
        return min(self.photons, max(1, per_batch) * self.batches)

    def screened(self) -> bool:
        """Does the GA screen its generations (fewer `screen_photons` than `photons`)?"""
        return self.optimizer == "ga" and self.screen_photons() < self.photons

    @staticmethod
    def validate_against(s: "GASettings", design) -> tuple[str, str] | None:
        if s.guide and getattr(design, "guide", None) is None and design is not None:
            return "guide", "true needs a [guide] section (the light guide to move)"
        if s.guide and s.optimizer != "portfolio":
            return "guide", f"the guide gene is the portfolio optimiser's, not {s.optimizer}'s"
        if s.photons % s.batches:
            return "photons", f"{s.photons} photons do not split into batches = {s.batches} equal groups"
        if s.elites >= s.population:
            return "elites", f"must be < population ({s.population}), got {s.elites}"
        if s.elite_pool and s.elites and 0.5 ** s.batches >= s.displace_alpha:
            return "batches", (f"the sign test over {s.batches} batches cannot reach p < displace_alpha = "
                               f"{s.displace_alpha} (the smallest p is 2^-{s.batches}): raise batches")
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


SECTIONS = {"surface": SurfaceSettings, "ga": GASettings}


def override_sections(design, assignments: list[str], source: str = "--set"):
    """`design` with ``section.key=value`` assignments (``--set``) applied to `[surface]` / `[ga]`.

    Values are TOML (``ga.elite_pool=false``, ``surface.basis="legendre"``;
    a bare word is taken as a string) and are checked exactly like the file.

    Raises
    ------
    InputError
        Naming ``--set`` and the problem.
    """
    import tomllib

    tables = {name: dataclasses.asdict(getattr(design, name)) for name in SECTIONS}
    for item in assignments or ():
        key, eq, raw = item.partition("=")
        section, dot, name = key.strip().partition(".")
        if not eq or not dot or section not in SECTIONS:
            raise InputError(source, None, f"expected surface.KEY=VALUE or ga.KEY=VALUE, got {item!r}")
        try:
            value = tomllib.loads(f"v = {raw.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw.strip()
        tables[section][name] = value
    changes = {section: parse_section(tables[section], cls, source, section)  # DesignError names the key
               for section, cls in SECTIONS.items()}
    out = design.replace(**changes)
    for section, cls in SECTIONS.items():
        problem = cls.validate_against(changes[section], out)
        if problem:
            raise InputError(source, f"{section}.{problem[0]}", problem[1])
    return out
