"""The default optimiser: screen physical families, search coarse, refine fine, race on fresh photons.

No per-design setting: every number below is a default for all designs,
measured on the generated zoo (benchmarks/design_zoo.py, docs/results.md).

1. **Screen.**  Every member of the physical families (`families.py`:
   planes at every height, paraboloids over each sensor, wedges towards
   each wall sensor) and a Latin hypercube of random quadratics, traced on
   cheap photons (`photons / 4`) on common random numbers.
2. **Plane scan.**  The best plane's height, scanned on common photons (two
   passes of `PLANE_LEVELS` heights; for a faint diffuse cell on more photons,
   enough to resolve its planes).
   **Funnel scan** (diffuse light on a window sensor, `funnel.py`): planes with
   a funnel down to each window sensor, on common photons beside the best plane
   and the best so far; the funnel's depth and slope are two more genes of every
   later run, so the search and the refine can keep, reshape or drop it.
3. **Radial scan and runs** (a directed beam and a wall sensor).  Each wall
   sensor's radial profile (`radial.py`: a ceiling symmetric about the
   sensor's foot sends every photon of the beam towards it; at most
   `RADIAL_SENSORS`, those whose screened profiles did best) is scanned on a
   grid of its quadratic and cubic terms, the vertex at the sensor's top
   edge, on common photons; then CMA-ES in the profile's four genes runs from
   the best screened profile and from each of the best distinct scan cells,
   within `RADIAL_SHARE` of the budget; each candidate traced as its image in
   the fine chromosome.
4. **Search.**  CMA-ES (`cma_search.py`) in the coarse chromosome, Legendre
   total degree <= 2 (6 genes: every plane, wedge, paraboloid and saddle),
   restarted from the best distinct screened surfaces in turn (every fourth
   run from the best so far with a wider step and twice the population,
   IPOP style), each run with its own photon count that doubles, up to
   `photons`, whenever the population's spread falls to the binomial noise;
   for diffuse light (no narrow resonances) every run is a wide one.
   A run ends when its step is below 0.05 % of the box height or it stalls.
5. **Race.**  The mean of every finished run and its best individual race
   on fresh photons (`race.py`); the winner is refined.
6. **Refine.**  CMA-ES in the fine chromosome (degree < `surface.modes` per
   axis), from the winner embedded exactly, with a small step, the higher
   orders smaller still; a run that ends early hands its mean to a new one
   (for directed light, only a run that reached its start's fitness: one that
   did not leaves the start to the next run, a radial one where the start is
   a radial profile, and a fine run's step halves: `REFINE_FAIL_SHRINK`).
   For diffuse light the first refine run searches the middle chromosome
   (degree < 4 per axis) with a larger step, then the fine runs follow.
7. **Final race.**  The refined mean and best, the first race's winner and
   the planes (the scan's best, each wall sensor's top edge) race on fresh
   photons; the plane at the highest wall sensor top (else the best plane)
   is kept unless a challenger beats it (an undecided leader first races it
   alone for up to `FINAL_DUEL_ROUNDS` more rounds), and the winner is the result,
   and its race estimate (photons that did not choose it) is the selection
   fitness reported.  Where the result is written on a finer grid than the
   optimiser's (`output`: a directed beam on a wall sensor), the final race
   traces every candidate there, the surface that is shaped and verified.

Every candidate goes through the fabrication limits (`fabrication.py`): heights
clipped into the buildable range, slope and curvature scored, so what is
returned can be shaped without changing it.

The loop is ask/tell: `ask()` gives a `Request` (heightfields, photons, seed),
`tell(samples)` takes the fitness on M paired batches.  `state()` /
`restore()` hold everything as arrays and JSON, so a resumed run is
bit-identical to an uninterrupted one.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from pipeline import libm
from pipeline.ga.algorithm import GenerationRecord
from pipeline.ga.chromosome import LegendreChromosome
from pipeline.ga.cma_search import CMASearch
from pipeline.ga.fabrication import FabricationLimits
from pipeline.ga.families import random_quadratics, starting_surfaces
from pipeline.ga.funnel import FunnelGenes, has_funnel
from pipeline.ga.guide import GuideGene
from pipeline.ga.sensors import design_sensors
from pipeline.ga.race import Race
from pipeline.ga.radial import radial_basis, radial_scan, wall_sensors

#: Legendre terms per axis of the coarse chromosome: degree <= 2 (planes, wedges, quadrics),
#: total degree (6 genes: every quadric) rather than per axis (the tensor's 9).
COARSE_MODES = 3
COARSE_TOTAL = True
#: Surfaces screened: the families, topped up with random quadratics to this many.
SCREEN_SIZE = 200
#: Fractions of the evaluation budget: search (coarse), refine (fine).  The races and the
#: screen take the rest (about 5 % and 200 evaluations).
SEARCH_SHARE = 0.52
REFINE_SHARE = 0.40
#: Start step of a search run from a screened surface, and of the wide (IPOP) runs:
#: the RMS height change of one step over the window, as fractions of the box height.
#: (A gene step means little by itself: 9 genes moved by 1 mm move the surface by
#: about 1.2 mm RMS, 36 genes by more; `surface_rms` converts.)
START_STEP = 0.003
WIDE_STEP = 0.15
#: Diffuse light (isotropic, Lambertian, a guide's emission): averaged over directions its
#: efficiency has no narrow resonances, its optimum is broad, and at the default photons
#: the noise hides what a step of START_STEP or REFINE_STEP changes.  So every search run
#: is a wide run (large steps, IPOP populations) and the refine starts at this step.
#: Measured on the zoo: beside pycma and NGOpt on a generic chromosome with large steps,
#: small-step restarts ended 3-6 % below them on 7 of 16 diffuse designs (results.md).
DIFFUSE_REFINE_STEP = 0.02
#: Diffuse light, first refine run: CMA-ES in the middle chromosome (Legendre degree < 4 per
#: axis, 16 genes: a dome can lean and narrow, which the coarse 6 cannot), from the race's
#: winner, with this step (RMS height change, fraction of the height), twice the usual
#: population, and at most this share of the refine budget (0: no middle run); the fine runs
#: follow from its mean.
MIDDLE_MODES = 4
MIDDLE_STEP = 0.05
MIDDLE_SHARE = 0.5
#: After the screen, the best plane's height is scanned: this many heights from the
#: floor to the top (and each wall sensor's top edge), then as many again within one
#: step of the best, on `PLANE_PHOTONS` x `photons` common photons: for isotropic light
#: the best surfaces measured are planes, their efficiencies differ by less than the
#: screen's noise, and a scan on common photons compares them as pairs.
PLANE_LEVELS = 16
PLANE_PHOTONS = 8
#: Diffuse light: when the best screened plane catches so little light that
#: `PLANE_PHOTONS` x `photons` would leave a plane's efficiency a relative standard error
#: above PLANE_REL_NOISE, the scan traces each plane on as many photons as bring it to
#: that (binomial; at most PLANE_MAX_PHOTONS x `photons`).  Planes cost the kernel a fifth
#: of what curved surfaces do, and on faint cells (efficiency 0.01-0.04) the scan at 8 x
#: chose planes up to 10 % below the best one (docs/optimizer.md).  A parallel beam's planes
#: are never its result and keep the 8 x.
PLANE_REL_NOISE = 0.02
PLANE_MAX_PHOTONS = 64
#: Every this-many-th run is a wide run from the best so far with twice the population
#: (doubling every second wide run), its step alternating WIDE_STEP and a third of it.
WIDE_EVERY = 4
#: A run stops when its step (RMS height change) is below this fraction of the height ...
END_STEP = 0.0005
#: ... or when its population's median over this many generations is no better than
#: over the same number before (at the most photons; with fewer, they double first).
STALL_GENERATIONS = 10
#: The most of the search budget one coarse run may spend.
RUN_SHARE = 0.2
#: Directed light: a coarse run whose best after DOMINATED_GENERATIONS generations is below
#: DOMINATED_FRACTION of the best found so far ends ("dominated"), and after DOMINATED_RUNS
#: such runs in a row the search ends: the refine takes the search budget they leave.  A
#: directed beam's surfaces differ by factors, not percents: on seed 11's tall box four
#: coarse runs (three from screened paraboloids, one wide) took 1,782 evaluations to reach
#: 0.21-0.40 beside a radial run's 0.94; ended so, two took 180, and the refine, given the
#: rest, took the result from 0.9455 to 0.9621 (docs/optimizer.md, "Dominated coarse
#: runs").  Diffuse light's surfaces lie within percents of each other and every run of it
#: starts from the best: the rule is for directed light only.
DOMINATED_FRACTION = 0.5
DOMINATED_GENERATIONS = STALL_GENERATIONS
DOMINATED_RUNS = 2
#: A directed beam and a wall sensor: the share of the budget (after the screen) the
#: radial scan and runs take, before the coarse runs (0: no radial scan or runs).  The
#: refine runs give up RADIAL_FROM_REFINE of it, the coarse runs the rest: the refine
#: keeps enough for the radial refine to finish the winning profile (with real mirrors
#: the light still climbs after several hundred evaluations in one profile's basin).
#: Diffuse light has no resonance for a profile to tune, so it has neither.
RADIAL_SHARE = 0.3
RADIAL_FROM_REFINE = 0.15
#: With more wall sensors than this, the radial scan and runs go to this many: those whose
#: best screened radial profile traced the most (the share split over more leaves each
#: too few evaluations: with four sensors, 8 runs of 72-80 evaluations).
RADIAL_SENSORS = 2
#: The radial scan (`radial.radial_scan`): per radial sensor, RADIAL_SCAN_LEVELS x
#: RADIAL_SCAN_LEVELS profiles (vertex at the sensor's top edge, the quadratic and cubic
#: terms on a grid), on `photons` common photons; fewer levels per sensor with two sensors
#: (the same total) and where the scans would take more than RADIAL_SCAN_SHARE of the
#: radial share (small budgets).
RADIAL_SCAN_LEVELS = 25
RADIAL_SCAN_SHARE = 0.5
#: Then the radial runs, CMA-ES in the profile's four genes, the radial share left split
#: evenly over them: first from the best screened surface that is a radial profile about
#: the sensor (a symmetric paraboloid over its foot, `_radial_fit`; its vertex free, where
#: the scan's sits at the top edge: with real mirrors the best can lie above it), step
#: RADIAL_FIT_STEP of the height on each gene; then from each of the RADIAL_SCAN_STARTS
#: best scan cells of the sensor, each more than RADIAL_SCAN_GAP grid steps from a better
#: one (another ridge), step RADIAL_LOCAL_STEP; those cells race in the final race too
#: (`_scan_cells`).
RADIAL_SCAN_STARTS = 3
RADIAL_SCAN_GAP = 2
RADIAL_LOCAL_STEP = 0.02
RADIAL_FIT_STEP = 0.03
#: When the first race's winner is a radial profile (a radial run's result, or a screened
#: paraboloid over a wall sensor's foot), the first refine run goes on in that profile's
#: genes, step RADIAL_FIT_STEP, for at most this share of the refine budget (0: never);
#: the fine runs follow from its mean.  The radial runs' share (a few hundred evaluations
#: each) ends most of them before they converge, and a profile's four genes converge in
#: far fewer evaluations than the fine chromosome's 36 (docs/optimizer.md).
RADIAL_REFINE_SHARE = 0.5
#: A fine surface is a radial profile when its least-squares profile matches it to this
#: RMS (fraction of the height): a lifted profile does to rounding.
RADIAL_MATCH_RMS = 1e-6
#: Refinement: start step (RMS height change, fraction of the height), the extra
#: shrink of the higher orders (per Legendre level beyond the coarse chromosome), and
#: the most refine runs (each from the last one's mean, afresh), within its budget.
REFINE_STEP = 0.002
REFINE_ORDER_SHRINK = 0.5
REFINE_RUNS = 8
#: Directed light: a refine run none of whose samples reached its start's fitness (its best
#: below the start's race estimate, or below the best of the run that handed it on) has fallen
#: off a resonance narrower than its step, and its mean is further off still: the next run
#: starts from the same start, in the start's radial profile where it is one (after a fine
#: run), and a fine run's step is this fraction of the last (at least twice END_STEP).  Handed
#: on regardless, such means led the refine off the ridge run after run (zoo seed 21's
#: parallel-wall-2: 0.92, then 0.84, 0.76, 0.80; docs/optimizer.md, "The final race on the
#: output grid; refine runs keep a start they could not beat").
REFINE_FAIL_SHRINK = 0.5
#: Distinct starts: two screened surfaces closer than this (RMS, fraction of the height)
#: are one start.
DISTINCT_RMS = 0.05
#: The best distinct screened surfaces that race beside the search results.
SCREENED_IN_RACE = 3
#: The final race keeps the best plane unless its leader beats it at this one-sided
#: level, corrected for the number of challengers, every other candidate (Bonferroni: with 10, z > 2.81).
PLANE_ALPHA = 0.025
#: `[ga] guide`: guide positions the screen tries every plane at, and the guide gene's
#: first step (fraction of its range) in local, wide and refine runs.
GUIDE_LEVELS = 5
GUIDE_STEPS = (0.05, 0.25, 0.02)
#: Isotropic or Lambertian light on a window sensor (`funnel.py`): after the plane scan,
#: planes with a funnel over each window sensor are scanned on FUNNEL_PHOTONS x `photons`
#: common photons, beside the best plane and the best so far: caps at these fractions of the
#: height above the floor, depths at these fractions of the cap's height (1: the spout
#: reaches the floor), slopes at these fractions of the steepest buildable
#: (`geometry.max_slope`).  0 levels: no funnel genes.
FUNNEL_CAPS = (0.1, 0.2, 0.3, 0.45, 0.6, 0.8)
FUNNEL_DEPTHS = (0.5, 1.0)
FUNNEL_SLOPES = (0.25, 0.5, 0.75, 1.0)
FUNNEL_LEVELS = len(FUNNEL_CAPS) * len(FUNNEL_DEPTHS) * len(FUNNEL_SLOPES)
FUNNEL_PHOTONS = 2
#: Race photons in the first round, as a multiple of `photons`; rounds double it.
RACE_PHOTONS = 2
RACE_ROUNDS = 4
#: The final race: when after its rounds the leader has not beaten the incumbent plane at
#: the corrected level and the plane is still in the race, the two race on alone for up to
#: this many rounds more (the photons doubling) before the plane is kept.  A race of a dozen
#: candidates ends its four rounds undecided even where every curved one is ahead: on a
#: zoo cell the leader, 11 % above the plane (z = 2.8 against 2.89), lost it to the plane.
FINAL_DUEL_ROUNDS = 2


@dataclass(frozen=True)
class Request:
    """What the driver traces next: heightfields ``(P, ny, nx)`` on `photons` photons of `seed`.

    `guides` ``(P,)``, mm: with ``[ga] guide``, each surface's light-guide bottom.
    `grid`: "search", the optimiser's grid (the evaluator's); "output", the grid
    the result is written on (the portfolio's `output`, for its final race).
    """

    heights: np.ndarray
    photons: int
    seed: int
    guides: np.ndarray | None = None
    grid: str = "search"


def _seed(seed: int, *key: int) -> int:
    return int(np.random.SeedSequence(seed, spawn_key=key).generate_state(1, np.uint32)[0])


def surface_rms(chromosome, scales=None) -> float:
    """RMS height change (mm) over the grid of one unit step of every gene (times `scales`).

    `chromosome`: anything with a ``basis`` ``(G, ny, nx)``, or that basis itself.
    """
    basis = np.asarray(getattr(chromosome, "basis", chromosome), dtype=np.float64)
    G = basis.shape[0]
    s = np.ones(G) if scales is None else np.asarray(scales, dtype=np.float64)
    per_gene = np.mean(basis.reshape(G, -1) ** 2, axis=1)
    return float(np.sqrt(np.sum(s**2 * per_gene)))


def _photons(n: float, batches: int) -> int:
    """`n` rounded up to a whole number of photons per batch (at least one each)."""
    return int(max(1, np.ceil(n / batches)) * batches)


class Portfolio:
    """The portfolio optimiser behind ``ask / tell / stop / result / state / restore``.

    Parameters
    ----------
    design : Design
    x, y : (nx,), (ny,) float, mm
        The optimiser's grid.
    rng : numpy.random.Generator
        Every operator's randomness (the run's one Generator).
    output : ((nx',), (ny',)) float, mm, optional
        The grid the result is written on, when it is not the optimiser's
        (`settings.output_axes`): the final race traces its candidates there
        and asks with ``Request.grid = "output"``; `output_decoder` is this
        design's portfolio on that grid (its `heights` there), else None.
    """

    kind = "portfolio"

    def __init__(self, design, x, y, rng: np.random.Generator, output=None):
        self.design = design
        self.output_decoder = None if output is None else self.on_grid(*output)
        ga, surface = design.ga, design.surface
        self.limits = FabricationLimits.from_design(design, x, y)
        self.height = float(design.box.height)
        self.coarse = LegendreChromosome(len(x), len(y), COARSE_MODES, total=COARSE_TOTAL)
        self._coarse_rms = surface_rms(self.coarse)
        fine_modes = max(surface.resolved("portfolio")[1], COARSE_MODES)
        self.middle = LegendreChromosome(len(x), len(y), min(MIDDLE_MODES, fine_modes))
        self.fine = LegendreChromosome(len(x), len(y), fine_modes)
        self.rng = rng
        self.budget = int(ga.evaluations)
        self.batches = int(ga.batches)
        self.max_photons = int(ga.photons)
        self.min_photons = _photons(ga.photons / 4, self.batches)
        self.seed = int(ga.seed)
        # [ga] guide: the light guide's bottom is one more gene, after the surface's; else, for
        # diffuse light on a window sensor, the funnel's two (`funnel.py`)
        self.guide = GuideGene(design) if ga.guide else None
        self.funnel = FunnelGenes(design, x, y) if has_funnel(design) and FUNNEL_LEVELS else None
        self.extra = 1 if self.guide is not None else FunnelGenes.size if self.funnel is not None else 0
        # loop state: everything `state()` saves is in ARRAYS and META
        G, g = self.fine.size + self.extra, self.coarse.size + self.extra
        self.generation = -1
        self.evaluations = 0
        self.phase = "screen"
        self.best_genes, self.best_fitness = np.zeros(G), float("nan")
        self.initial_genes, self.initial_fitness = np.zeros(G), float("nan")
        self.screen_genes, self.screen_fitness = np.zeros((0, g)), np.zeros(0)
        self.screen_names: list[str] = []
        self.starts: list[int] = []          # screened indices not yet used as starts
        self.screened_best: list[int] = []   # the best distinct screened, raced
        self.plane_genes = np.zeros(G)       # the best plane (screen, then scan)
        self.plane_fitness = float("nan")
        self.plane_pass = 0
        self.runs = 0
        self.refine_runs = 0
        self.run_meta: dict = {}
        self.cand_genes = np.zeros((0, G))   # race candidates, fine genes
        self.cand_labels: list[str] = []
        self.race_photons = 0
        self.race_genes = np.zeros((0, G))   # the first race's field and its leader
        self.race_labels: list[str] = []
        self.race_leader = -1
        self.refine_start = np.zeros(G)      # the next refine run's start and step
        self.diffuse = design.source.kind != "parallel"       # no narrow resonances
        # the radial runs' wall sensors, each with its profile basis and that basis's least-squares
        # image in the fine chromosome (profile genes @ image = fine genes)
        sensors = wall_sensors(design) if not self.diffuse and self.guide is None and RADIAL_SHARE > 0 else []
        self.radial_sensors = sensors
        self.radial_bases = [radial_basis(design, s, x, y) for s in sensors]
        self.radial_lifts = [self.fine.encode(b) for b in self.radial_bases]
        self.radial_order: list[int] = []    # the wall sensors the radial scans take, in turn
        self.radial_scanned = 0
        self.radial_starts: list = []        # [wall sensor, profile genes, origin, step] per radial run
        self.radial_runs = 0
        self.refine_step = self._refine_step()
        self.refine_start_fitness = float("nan")   # the start's race estimate, or its run's best
        self.refine_retry = False            # the last fine run kept its start: the next is radial
        self.refine_first = 0                # first refine candidate in cand_genes
        self.log: list[dict] = []            # one entry per finished run or race
        self.es: CMASearch | None = None
        self.race: Race | None = None
        self._pending: dict = {}

    ARRAYS = ("best_genes", "initial_genes", "screen_genes", "screen_fitness", "plane_genes",
              "cand_genes", "race_genes", "refine_start")
    META = ("generation", "evaluations", "phase", "best_fitness", "initial_fitness", "screen_names",
            "starts", "screened_best", "plane_fitness", "plane_pass", "runs", "refine_runs", "radial_runs",
            "radial_order", "radial_scanned", "radial_starts", "run_meta", "cand_labels", "race_photons",
            "race_labels", "race_leader", "refine_step", "refine_start_fitness", "refine_retry",
            "refine_first", "log")

    # ---- genes and heights ------------------------------------------------------

    def _to_fine(self, genes: np.ndarray, chromosome=None) -> np.ndarray:
        """Genes of `chromosome` (default the coarse one; guide gene last, if any) as fine genes."""
        chromosome = chromosome or self.coarse
        genes = np.asarray(genes, dtype=np.float64)
        g = chromosome.size
        return np.concatenate([self.fine.embed(genes[..., :g], chromosome), genes[..., g:]], axis=-1)

    def _to_coarse(self, genes: np.ndarray, chromosome=None) -> np.ndarray:
        """Fine genes truncated to `chromosome`'s terms (default the coarse one), guide gene kept."""
        chromosome = chromosome or self.coarse
        genes = np.asarray(genes, dtype=np.float64)
        G = self.fine.size
        return np.concatenate([self.fine.project_to(genes[..., :G], chromosome), genes[..., G:]], axis=-1)

    def guide_bottom(self, genes: np.ndarray, fine: bool = True) -> np.ndarray | None:
        """The guide's bottom (mm) each of genes ``(P, G)`` puts it at, None without the guide gene."""
        if self.guide is None:
            return None
        size = (self.fine if fine else self.coarse).size
        return self.guide.clip(np.atleast_2d(genes)[:, size])

    def heights(self, genes: np.ndarray, fine: bool = True) -> np.ndarray:
        """Buildable heights of genes ``(P, G)`` of the fine (or coarse) chromosome."""
        chrom = self.fine if fine else self.coarse
        genes = np.atleast_2d(genes)
        z = chrom.decode(genes[:, :chrom.size])
        if self.funnel is not None:
            z = z - self.funnel.dip(genes[:, chrom.size:chrom.size + FunnelGenes.size])
        floor = None
        if self.guide is not None:
            floor = self.guide.floor(self.guide_bottom(genes, fine))[:, None, None]
        return self.limits.project(z, floor)

    def on_grid(self, x: np.ndarray, y: np.ndarray) -> "Portfolio":
        """This design's portfolio on another grid, for its `heights` there: the genes are
        polynomial amplitudes (and a funnel's depth and slope), the same surface on any grid.
        A fresh one, not this run's state."""
        return Portfolio(self.design, x, y, np.random.default_rng(0))

    def _violation(self, z: np.ndarray, genes: np.ndarray, fine: bool) -> np.ndarray:
        bottom = self.guide_bottom(genes, fine)
        return self.limits.violation(z, None if bottom is None else self.guide.floor(bottom))

    def _request(self, genes: np.ndarray, fine: bool, photons: int, seed: int) -> Request | None:
        """Trace the buildable ones among `genes`; the others are scored by their violation."""
        z = self.heights(genes, fine)
        viol = self._violation(z, genes, fine)
        ok = viol == 0
        self._pending = {"genes": np.array(genes), "ok": ok, "violation": viol, "fine": fine,
                         "photons": photons}
        bottom = self.guide_bottom(genes, fine)
        return Request(z[ok], photons, seed, None if bottom is None else bottom[ok])

    # ---- ask / tell -------------------------------------------------------------

    def stop(self) -> bool:
        return self.phase == "done"

    def ask(self) -> Request:
        step = self.generation + 1
        fresh = _seed(self.seed, 5, step)
        common = _seed(self.seed, 1, step)
        if self.phase == "screen":
            genes = self._screen_genes()
            return self._request(genes, False, self.min_photons, common)
        if self.phase == "planes":
            return self._request(self._plane_genes(), False, self._plane_photons(), common)
        if self.phase == "radial_scan":
            return self._request(self._radial_scan_genes(), True, self.max_photons, common)
        if self.phase == "funnel_scan":
            return self._request(self._funnel_scan_genes(), False,
                                 _photons(FUNNEL_PHOTONS * self.max_photons, self.batches), common)
        if self.phase in ("search", "refine"):
            if self.es is None:
                self._start_run()
            es_genes = self.es.ask(self.rng)
            req = self._request(self._lift(es_genes), self._run_fine(), self.run_meta["photons"], common)
            self._pending["es_genes"] = es_genes
            return req
        if self.phase in ("race", "final"):
            genes = self.cand_genes[self.race.alive]
            self._pending = {"genes": genes, "ok": np.ones(len(genes), bool),
                             "violation": np.zeros(len(genes)), "fine": True,
                             "photons": self.race_photons}
            if self.phase == "final" and self.output_decoder is not None:
                # what is written and shaped is the surface on the output grid, and a directed
                # beam's resonance moves with the facets: the final race ranks that surface
                return Request(self.output_decoder.heights(genes), self.race_photons, fresh,
                               self.guide_bottom(genes), grid="output")
            return Request(self.heights(genes), self.race_photons, fresh, self.guide_bottom(genes))
        raise RuntimeError("the optimiser has finished: nothing to ask")

    def tell(self, samples: np.ndarray, reevaluate=None) -> GenerationRecord:
        """Take the fitness of the last request's traced surfaces, ``(n_traced, M)``."""
        pend = self._pending
        samples = np.asarray(samples, dtype=np.float64)
        n_ok = int(pend["ok"].sum())
        if samples.shape[:1] != (n_ok,) or samples.ndim != 2:
            raise ValueError(f"expected samples of shape ({n_ok}, M), got {samples.shape}")
        fitness = np.where(pend["ok"], 0.0, -pend["violation"])
        fitness[pend["ok"]] = samples.mean(axis=1)
        self.generation += 1
        self.evaluations += len(fitness)
        getattr(self, f"_tell_{self.phase}")(pend["genes"], fitness, samples)
        traced = fitness[pend["ok"]] if n_ok else fitness
        return GenerationRecord(self.generation, float(self.best_fitness), float(np.mean(traced)),
                                float(np.std(traced)), self.evaluations)

    # ---- phases ---------------------------------------------------------------------

    def _screen_genes(self) -> np.ndarray:
        fam = starting_surfaces(self.design, self.limits.x, self.limits.y, float(self.limits.lower.min()))
        genes = self.coarse.encode(fam.z)
        names = list(fam.names)
        extra = SCREEN_SIZE - len(genes)
        if extra > 0:
            genes = np.concatenate([genes, random_quadratics(self.coarse, self.height, extra, self.rng)])
            names += [f"random quadratic {k}" for k in range(extra)]
        if self.funnel is not None:
            genes = np.column_stack([genes, np.zeros((len(genes), FunnelGenes.size))])   # no funnel
        if self.guide is not None:
            # every surface over the design's guide; the planes also over guides across the range
            genes = np.column_stack([genes, np.full(len(genes), self.guide.start)])
            flat = np.flatnonzero(self._is_plane(genes))
            for b in np.linspace(self.guide.lo, self.guide.hi, GUIDE_LEVELS):
                moved = genes[flat].copy()
                moved[:, -1] = b
                genes = np.concatenate([genes, moved])
                names += [f"{names[k]}, guide at {b:.3g} mm" for k in flat]
        self.screen_names = names
        return genes

    def _tell_screen(self, genes, fitness, samples) -> None:
        self.screen_genes, self.screen_fitness = genes, fitness
        order = np.argsort(-fitness, kind="stable")
        self.initial_genes = self._to_fine(genes[order[0]])
        self.initial_fitness = float(fitness[order[0]])
        self._set_best(self.initial_genes, self.initial_fitness)
        # the best screened plane (mean height only): where the plane scan starts
        planes = np.flatnonzero(self._is_plane(genes))
        if planes.size:
            self.plane_genes = self._to_fine(genes[planes[np.argmax(fitness[planes])]])
        self.starts = self._distinct(order)
        self.screened_best = self.starts[:SCREENED_IN_RACE]
        self.phase = "planes"

    def _plane_genes(self) -> np.ndarray:
        """The plane scan's heights as coarse genes: coarse (first pass) or around the best."""
        H = self.height
        low = float(self.limits.floor)
        if self.plane_pass == 0:
            tops = [min(s.center[1] + s.size[1] / 2.0, H) for s in design_sensors(self.design)
                    if s.face != "window"]
            levels = np.unique(np.concatenate([np.linspace(low, H, PLANE_LEVELS), tops]))
        else:
            h = float(self.plane_genes[0])
            step = (H - low) / (PLANE_LEVELS - 1)
            levels = np.unique(np.append(np.linspace(max(low, h - step), min(H, h + step), PLANE_LEVELS), h))
        genes = np.zeros((levels.size, self.coarse.size + self.extra))
        genes[:, 0] = levels
        if self.guide is not None:
            genes[:, -1] = self.plane_genes[-1]        # over the best screened plane's guide
        return genes

    def _tell_planes(self, genes, fitness, samples) -> None:
        # the second pass holds the first's best too: its argmax is a paired choice
        best = int(np.argmax(fitness))
        self.plane_genes, self.plane_fitness = self._to_fine(genes[best]), float(fitness[best])
        self.plane_pass += 1
        if self.plane_pass == 2:
            self.log.append({"phase": "planes", "run": "plane scan", "height": float(self.plane_genes[0]),
                             "fitness": self.plane_fitness, "photons": self._plane_photons()})
            self.phase = "funnel_scan" if self.funnel is not None else "search"
            if self.radial_sensors and self.evaluations < self._radial_end():
                self.radial_order = self._radial_sensors_first()
                self.phase = "radial_scan"

    def _funnel_scan_genes(self) -> np.ndarray:
        """The funnel scan as coarse genes: planes with a funnel over every window sensor (caps
        FUNNEL_CAPS of the height above the floor; depths FUNNEL_DEPTHS of the cap's; slopes
        FUNNEL_SLOPES of the steepest), then the best plane and the best so far, all on the
        same photons, so the scan's best is a paired choice among them."""
        low, H = float(self.limits.floor), self.height
        cells = [(low + c * (H - low), d * c * (H - low), k * self.funnel.slope_max)
                 for c in FUNNEL_CAPS for d in FUNNEL_DEPTHS for k in FUNNEL_SLOPES]
        g = self.coarse.size
        genes = np.zeros((len(cells) + 2, g + FunnelGenes.size))
        genes[:len(cells), 0] = [c[0] for c in cells]
        genes[:len(cells), g] = [c[1] for c in cells]
        genes[:len(cells), g + 1] = [c[2] for c in cells]
        genes[-2] = self._to_coarse(self.plane_genes)
        genes[-1] = self._to_coarse(self.best_genes)
        return genes

    def _tell_funnel_scan(self, genes, fitness, samples) -> None:
        best = int(np.argmax(fitness))
        # the best so far was traced beside the cells, on the same photons: it may stay the best
        self._set_best(self._to_fine(genes[best]), float(fitness[best]))
        depth, slope = self.funnel.clip(genes[best, self.coarse.size:])
        self.log.append({"phase": "funnel scan", "run": "funnel scan",
                         "cells": len(genes) - 2, "best_noisy": float(fitness[best]),
                         "best": ("the best so far" if best == len(genes) - 1 else
                                  "the best plane" if best == len(genes) - 2 else
                                  f"cap {genes[best, 0]:.3g} mm, depth {depth[0]:.3g} mm, "
                                  f"slope {slope[0]:.3g}"),
                         "best_plane_noisy": float(fitness[-2]),
                         "best_so_far_noisy": float(fitness[-1])})
        self.phase = "search"

    def _is_plane(self, genes: np.ndarray) -> np.ndarray:
        """Which rows of coarse genes ``(P, g)`` are planes: every term but the mean height zero
        (and no funnel)."""
        flat = np.all(np.abs(genes[:, 1:self.coarse.size]) < 1e-9, axis=1)
        if self.funnel is not None:
            flat &= genes[:, self.coarse.size] <= 0.0
        return flat

    def _plane_photons(self) -> int:
        """The plane scan's photons per plane: `PLANE_PHOTONS` x `photons`, or for diffuse light
        as many as bring the best screened plane to PLANE_REL_NOISE (binomial), within the cap."""
        base = _photons(PLANE_PHOTONS * self.max_photons, self.batches)
        planes = self._is_plane(self.screen_genes)
        if not self.diffuse or not planes.any():
            return base
        e = float(self.screen_fitness[planes].max())
        cap = _photons(PLANE_MAX_PHOTONS * self.max_photons, self.batches)
        if e <= 0.0:
            return cap
        return max(base, min(cap, _photons((1.0 - e) / (e * PLANE_REL_NOISE**2), self.batches)))

    def _distinct(self, order: np.ndarray) -> list[int]:
        """Screened indices, best first, skipping surfaces close to a better one."""
        z = self.heights(self.screen_genes, fine=False)
        chosen: list[int] = []
        tol = DISTINCT_RMS * self.height
        for i in order:
            if self.screen_fitness[i] <= 0:
                break
            if all(np.sqrt(np.mean((z[i] - z[j]) ** 2)) > tol for j in chosen):
                chosen.append(int(i))
        return chosen

    def _refine_step(self) -> float:
        return DIFFUSE_REFINE_STEP if self.diffuse else REFINE_STEP

    def _start_run(self) -> None:
        """The next search or refine run: its CMA-ES and bookkeeping."""
        H = self.height
        kind = "full"
        lift_base = None
        sensor = radial_end = None        # a radial run's wall sensor and where its share ends
        if self.phase == "refine" and self.diffuse and MIDDLE_SHARE > 0 and self.refine_runs == 0:
            # the middle chromosome, the start's other fine terms (if any) held
            start = self._to_coarse(self.refine_start, self.middle)
            lift_base = self.refine_start - self._to_fine(start, self.middle)
            sigma = MIDDLE_STEP * H / surface_rms(self.middle)
            pop = 2 * (4 + int(3 * math.log(self.middle.size)))
            self.es = CMASearch(start, sigma, popsize=pop,
                                scales=self._with_extras(np.ones(self.middle.size), sigma, GUIDE_STEPS[1],
                                                         MIDDLE_STEP))
            self.refine_runs += 1
            label = f"refine {self.refine_runs}: middle chromosome, step {MIDDLE_STEP:g} H, population {pop}"
            kind = "middle"
        elif (self.phase == "refine" and (self.refine_runs == 0 or self.refine_retry)
              and (profile := self._start_profile()) is not None):
            sensor, start = profile
            self.es = CMASearch(start, RADIAL_FIT_STEP * H)
            self.refine_runs += 1
            label = f"refine {self.refine_runs}: radial profile about wall sensor {sensor}"
            end = self._phase_end(SEARCH_SHARE + REFINE_SHARE)
            radial_end = self.evaluations + int(RADIAL_REFINE_SHARE * max(end - self.evaluations, 0))
            kind = "radial"
        elif self.phase == "refine":
            start, step = self.refine_start, self.refine_step
            levels = self.fine.levels
            scales = libm.power(REFINE_ORDER_SHRINK, np.maximum(levels - (COARSE_MODES - 1), 0))
            sigma = step * H / surface_rms(self.fine, scales)
            self.es = CMASearch(start, sigma, scales=self._with_extras(scales, sigma, GUIDE_STEPS[2], step))
            self.refine_runs += 1
            label = f"refine {self.refine_runs}"
        elif self._radial_due():
            sensor, start, origin, step = self.radial_starts[self.radial_runs]
            self.es = CMASearch(np.asarray(start, dtype=np.float64), step * H)
            label = f"radial profile about wall sensor {sensor}, from {origin}"
            self.radial_runs += 1
            # the radial share left, split evenly over the radial runs left (this one included)
            left = len(self.radial_starts) - self.radial_runs + 1
            radial_end = self.evaluations + (self._radial_end() - self.evaluations) // left
            kind = "radial"
        else:
            wide = self.diffuse or self.runs % WIDE_EVERY == WIDE_EVERY - 1 or not self.starts
            if wide:
                start = self._to_coarse(self.best_genes)
                k = self.runs if self.diffuse else self.runs // WIDE_EVERY     # wide runs so far
                pop = 2 * (4 + int(3 * math.log(self.coarse.size))) * (1 + k // 2)
                step = WIDE_STEP if k % 2 == 0 else WIDE_STEP / 3    # far, then nearer
                sigma = step * H / self._coarse_rms
                self.es = CMASearch(start, sigma, popsize=pop,
                                    scales=self._with_extras(np.ones(self.coarse.size), sigma, GUIDE_STEPS[1],
                                                             step))
                label = f"wide from the best, step {step:.3g} H, population {pop}"
            else:
                i = self.starts.pop(0)
                sigma = START_STEP * H / self._coarse_rms
                self.es = CMASearch(self.screen_genes[i], sigma,
                                    scales=self._with_extras(np.ones(self.coarse.size), sigma, GUIDE_STEPS[0],
                                                             START_STEP))
                label = f"from {self._screen_label(i)}"
            self.runs += 1
        self.run_meta = {"label": label, "kind": kind, "radial": sensor, "radial_end": radial_end,
                         "photons": self.min_photons if self.phase == "search"
                         else self.max_photons, "best": -np.inf, "stall": 0, "medians": [],
                         "start_evaluations": self.evaluations,
                         "lift_base": None if lift_base is None else lift_base.tolist()}
        self.run_meta["best_genes"] = self._lift(self.es.mean).tolist()

    def _with_extras(self, scales: np.ndarray, sigma: float, fraction: float,
                     step: float) -> np.ndarray | None:
        """Per-gene scales with the extra genes': the guide's first step `fraction` of its
        range; the funnel's `step`, the run's own step as a fraction of the height, of each of
        its ranges (a funnel moved further than the surface around it is a new start, not a
        step)."""
        if self.funnel is not None:
            return np.append(scales, self.funnel.scales(step, sigma))
        if self.guide is None:
            return scales
        return np.append(scales, fraction * max(self.guide.span(), 1e-9) / sigma)

    def _screen_label(self, i: int) -> str:
        return self.screen_names[i]

    def _tell_search(self, genes, fitness, samples) -> None:
        self._tell_run(genes, fitness, samples, fine=self._run_fine(),
                       end=self._phase_end(self._search_share()))

    def _tell_refine(self, genes, fitness, samples) -> None:
        self._tell_run(genes, fitness, samples, fine=True,
                       end=self._phase_end(SEARCH_SHARE + REFINE_SHARE))

    def _phase_end(self, share: float) -> int:
        screened = len(self.screen_fitness)
        return int(screened + share * max(self.budget - screened, 0))

    def _search_share(self) -> float:
        """Where the search phase ends: the radial share, then the coarse runs (RADIAL_FROM_REFINE more)."""
        return SEARCH_SHARE + (RADIAL_FROM_REFINE if self.radial_sensors else 0.0)

    def _radial_end(self) -> int:
        return self._phase_end(RADIAL_SHARE)

    def _radial_due(self) -> bool:
        """Whether the next search run is a radial one: one per scan start, within their share."""
        return self.radial_runs < len(self.radial_starts) and self.evaluations < self._radial_end()

    def _radial_scan_levels(self) -> int:
        """Levels per term of each radial sensor's scan: RADIAL_SCAN_LEVELS for one sensor, the
        same total for more, within RADIAL_SCAN_SHARE of the radial share (at least 3)."""
        k = max(len(self.radial_order), 1)
        share = RADIAL_SCAN_SHARE * (self._radial_end() - len(self.screen_fitness))
        levels = min(RADIAL_SCAN_LEVELS / np.sqrt(k), np.sqrt(max(share, 0) / k))
        return max(3, int(levels))

    def _radial_scan_cells(self) -> tuple[int, int, np.ndarray]:
        """(wall sensor, levels, profile genes ``(levels**2, 4)``) of the next radial scan."""
        k = self.radial_order[self.radial_scanned]
        levels = self._radial_scan_levels()
        return k, levels, radial_scan(self.design, self.radial_sensors[k], float(self.limits.floor), levels)

    def _radial_scan_genes(self) -> np.ndarray:
        """The next radial sensor's scan, as fine genes."""
        k, _, profiles = self._radial_scan_cells()
        return profiles @ self.radial_lifts[k]

    def _tell_radial_scan(self, genes, fitness, samples) -> None:
        k, levels, profiles = self._radial_scan_cells()
        # the best cells, each more than RADIAL_SCAN_GAP grid steps from every better one
        chosen: list[int] = []
        for i in np.argsort(-fitness, kind="stable"):
            if fitness[i] <= 0 or len(chosen) == RADIAL_SCAN_STARTS:
                break
            a, b = divmod(int(i), levels)
            if all(max(abs(a - p), abs(b - q)) > RADIAL_SCAN_GAP
                   for p, q in (divmod(j, levels) for j in chosen)):
                chosen.append(int(i))
        # and before them, from the best screened profile about the sensor (its vertex free: a
        # real mirror's best can sit above the sensor's top edge)
        fit = self._radial_fit(k)
        if fit is not None:
            self.radial_starts.append([k, fit[0].tolist(), "the best screened", RADIAL_FIT_STEP])
        self.radial_starts += [[k, profiles[i].tolist(), f"scan cell {rank + 1}", RADIAL_LOCAL_STEP]
                               for rank, i in enumerate(chosen)]
        best = int(np.argmax(fitness))
        if fitness[best] > self.best_fitness:
            self._set_best(genes[best], float(fitness[best]))
        self.log.append({"phase": "radial scan", "run": f"radial scan about wall sensor {k}",
                         "levels": levels, "best_noisy": float(fitness[best]),
                         "starts": [float(fitness[i]) for i in chosen]})
        self.radial_scanned += 1
        if self.radial_scanned == len(self.radial_order):
            self.phase = "search"

    def _radial_sensors_first(self) -> list[int]:
        """The wall sensors the radial runs take: the RADIAL_SENSORS whose best screened profile traced most."""
        fits = [self._radial_fit(k) for k in range(len(self.radial_sensors))]
        best = [-np.inf if f is None else f[1] for f in fits]
        order = sorted(range(len(best)), key=lambda k: (-best[k], k))
        return order[:RADIAL_SENSORS]

    def _radial_fit(self, k: int) -> tuple[np.ndarray, float] | None:
        """(profile genes, screened fitness) of the best screened surface that is a radial profile about sensor k.

        The screen's paraboloids over the sensor, symmetric ones among them,
        are such profiles; a screened surface counts when the least-squares
        profile matches it within DISTINCT_RMS of the height.  None: no
        screened surface is one.
        """
        basis = self.radial_bases[k]
        A = basis.reshape(basis.shape[0], -1).T
        z = self.heights(self.screen_genes, fine=False).reshape(len(self.screen_genes), -1)
        coef, *_ = np.linalg.lstsq(A, z.T, rcond=None)
        resid = np.sqrt(np.mean((A @ coef - z.T) ** 2, axis=0))
        ok = (resid <= DISTINCT_RMS * self.height) & (self.screen_fitness > 0)
        if not ok.any():
            return None
        best = np.flatnonzero(ok)[np.argmax(self.screen_fitness[ok])]
        return coef[:, best], float(self.screen_fitness[best])

    def _start_profile(self) -> tuple[int, np.ndarray] | None:
        """(wall sensor, profile genes) when the refine's start is a radial profile about that sensor, else None."""
        if RADIAL_REFINE_SHARE <= 0:
            return None
        start = np.asarray(self.refine_start, dtype=np.float64)
        for k, lift in enumerate(self.radial_lifts):
            profile, *_ = np.linalg.lstsq(lift.T, start, rcond=None)
            off = self.fine.decode((start - profile @ lift)[None])[0]
            if np.sqrt(np.mean(off ** 2)) <= RADIAL_MATCH_RMS * self.height:
                return k, profile
        return None

    def _run_fine(self) -> bool:
        """Whether the running CMA-ES's candidates are fine genes (refine and radial runs)."""
        return self.phase == "refine" or self.run_meta.get("kind") == "radial"

    def _lift(self, es_genes: np.ndarray) -> np.ndarray:
        """The run's genes in its search chromosome: the middle and radial runs' in the fine one, else as they are."""
        k = self.run_meta.get("radial")
        if k is not None:
            return np.asarray(es_genes, dtype=np.float64) @ self.radial_lifts[k]
        base = self.run_meta.get("lift_base")
        if base is None:
            return es_genes
        return self._to_fine(es_genes, self.middle) + np.asarray(base)

    def _tell_run(self, genes, fitness, samples, fine: bool, end: int) -> None:
        es, meta = self.es, self.run_meta
        es.tell(self._pending["es_genes"], fitness)
        i = int(np.argmax(fitness))
        p = max(float(fitness[i]), 1.0 / meta["photons"])
        noise = np.sqrt(p * (1 - p) / meta["photons"])
        # progress: the population's median, compared over two windows of generations
        meta["medians"].append(float(np.median(fitness)))
        W = STALL_GENERATIONS
        m = meta["medians"]
        if len(m) >= 2 * W and np.median(m[-W:]) <= np.median(m[-2 * W:-W]):
            if meta["photons"] < self.max_photons:
                # stalled in the noise: look closer before giving up
                meta["photons"] = min(_photons(2 * meta["photons"], self.batches), self.max_photons)
                meta["medians"] = []
            else:
                meta["stall"] = W
        if fitness[i] > meta["best"]:
            meta["best"] = float(fitness[i])
            meta["best_genes"] = genes[i].tolist()
        if fitness[i] > self.best_fitness or not np.isfinite(self.best_fitness):
            self._set_best(genes[i] if fine else self._to_fine(genes[i]), float(fitness[i]))
        traced = fitness[fitness >= 0]
        if traced.size > 2 and np.std(traced) < 2 * noise and meta["photons"] < self.max_photons:
            meta["photons"] = min(_photons(2 * meta["photons"], self.batches), self.max_photons)
        converged = self._run_step(fine) < END_STEP * self.height
        stalled = meta["stall"] >= STALL_GENERATIONS
        dominated = (self.phase == "search" and not self.diffuse and meta["kind"] == "full"
                     and self.evaluations - meta["start_evaluations"] >= DOMINATED_GENERATIONS * es.popsize
                     and 0.0 < self.best_fitness and meta["best"] < DOMINATED_FRACTION * self.best_fitness)
        if not fine and self.evaluations - meta["start_evaluations"] > RUN_SHARE * (
                self._phase_end(SEARCH_SHARE) - len(self.screen_fitness)):
            stalled = True      # one run may not take the whole search: other starts wait
        if meta["kind"] == "middle" and self.evaluations - meta["start_evaluations"] > (
                MIDDLE_SHARE * (end - meta["start_evaluations"])):
            stalled = True      # the fine runs get the rest
        if meta["kind"] == "radial" and self.evaluations + es.popsize > meta["radial_end"]:
            stalled = True      # its share is spent: the next radial run or the coarse runs get the rest
        out_of_budget = self.evaluations + es.popsize > end
        if converged or stalled or out_of_budget or dominated:
            self._end_run(fine, "converged" if converged else "stalled" if stalled
                          else "budget" if out_of_budget else "dominated")
            if (out_of_budget or (self.phase == "refine" and self.refine_runs >= REFINE_RUNS)
                    or self._dominated_in_a_row() >= DOMINATED_RUNS):
                self._next_phase()

    def _dominated_in_a_row(self) -> int:
        """How many of the last search runs in a row ended dominated (from the log: no state of its own)."""
        n = 0
        for entry in reversed(self.log):
            if entry.get("phase") != "search" or entry.get("ended") != "dominated":
                break
            n += 1
        return n

    def _run_step(self, fine: bool) -> float:
        """The running CMA-ES's step as the RMS height change it makes, mm (the guide gene aside)."""
        es = self.es
        sd = np.sqrt(np.diag(es.C))
        kind = self.run_meta["kind"]
        if kind == "radial":
            basis = self.radial_bases[self.run_meta["radial"]]
        else:
            basis = (self.middle if kind == "middle" else self.fine if fine else self.coarse).basis
        return es.sigma * surface_rms(basis, sd[:len(basis)])

    def _end_run(self, fine: bool, why: str) -> None:
        """Keep the run's mean and best as race candidates; log the run.

        A refine run that ends before the budget hands its mean to the next
        one, which starts afresh (step and covariance) from there.
        """
        meta = self.run_meta
        kept = False
        if self.phase == "refine":
            kept = not self.diffuse and meta["best"] < self.refine_start_fitness
            self.refine_retry = kept and meta["kind"] == "full"
            if not kept:
                self.refine_start = self._lift(self.es.mean)
                self.refine_start_fitness = meta["best"]
            elif meta["kind"] == "full":
                self.refine_step = max(self.refine_step * REFINE_FAIL_SHRINK, 2 * END_STEP)
        for genes in (self._lift(self.es.mean), np.asarray(meta["best_genes"])):
            g = genes if fine else self._to_fine(genes)
            self.cand_genes = np.concatenate([self.cand_genes, g[None]])
        self.cand_labels += [f"{meta['label']}: mean", f"{meta['label']}: best"]
        entry = {"phase": self.phase, "run": meta["label"], "ended": why,
                 "evaluations": self.evaluations - meta["start_evaluations"],
                 "best_noisy": meta["best"], "last_photons": meta["photons"]}
        if kept:
            entry["kept_start"] = True      # the next refine run starts where this one did
        self.log.append(entry)
        self.es = None

    def _next_phase(self) -> None:
        if self.es is not None:
            self._end_run(self.phase == "refine", "budget")
        screened = [self._to_fine(self.screen_genes[i]) for i in self.screened_best]
        names = [f"screened: {self._screen_label(i)}" for i in self.screened_best]
        if self.phase == "search":
            self.cand_genes = np.concatenate([self.cand_genes, np.reshape(screened, (-1, self.fine.size + self.extra))])
            self.cand_labels += names
            self._start_race("race")
        elif self.phase == "refine":
            lead = self.race_leader
            refined = self.cand_genes[self.refine_first:]
            cells, cell_labels = self._scan_cells()
            planes, plane_labels = self._final_planes()
            self.cand_genes = np.concatenate([refined, self.race_genes[lead][None], cells, planes])
            self.cand_labels = (self.cand_labels[self.refine_first:]
                                + [self.race_labels[lead]] + cell_labels + plane_labels)
            self._start_race("final")

    def _scan_cells(self) -> tuple[np.ndarray, list[str]]:
        """The radial scans' chosen cells (the radial runs' starts), fine genes, for the final race.

        A directed beam's ridge can be narrower than a radial run's first
        step: then the run's mean and best lie below the cell it started
        from, and what the scan found is lost (zoo seed 18's
        parallel-wall-0: a cell at 0.97 beside runs that ended at 0.86-0.90).
        In the final race, not the first, so that they never choose where
        the refine starts: a cell's vertex is held at the sensor's top edge,
        and with real mirrors a run that has freed it is the better start
        (docs/optimizer.md, "Scan cells in the final race").
        """
        picked = [(k, g, o) for k, g, o, _ in self.radial_starts if o.startswith("scan cell")]
        genes = np.zeros((len(picked), self.fine.size + self.extra))
        for row, (k, profile, _) in enumerate(picked):
            genes[row, :self.fine.size] = np.asarray(profile, dtype=np.float64) @ self.radial_lifts[k]
        return genes, [f"radial scan about wall sensor {k}: {o}" for k, _, o in picked]

    def _final_planes(self) -> tuple[np.ndarray, list[str]]:
        """The final race's planes: the scan's best and each wall sensor's top edge.

        Near its best height a plane's efficiency changes by less than the
        scan's paired noise, so the scan's argmax drifts to the luckiest of
        several near-equal heights; the lowest plane that leaves a wall
        sensor uncovered (the best measured for isotropic light) races
        beside it on fresh photons.
        """
        H, low = self.height, float(self.limits.floor)
        heights = [float(self.plane_genes[0])]
        for s in design_sensors(self.design):
            top = min(s.center[1] + s.size[1] / 2.0, H)
            if s.face != "window" and top >= low and all(abs(top - h) > 1e-6 for h in heights):
                heights.append(top)
        genes = np.repeat(self.plane_genes[None], len(heights), axis=0)
        genes[:, 1:self.fine.size] = 0.0
        if self.funnel is not None:
            genes[:, self.fine.size:] = 0.0
        genes[:, 0] = heights
        return genes, ["best plane"] + [f"plane at sensor top {h:.2f} mm" for h in heights[1:]]

    def _start_race(self, phase: str) -> None:
        self.phase = phase
        # only buildable candidates race (a search mean can break a limit its samples kept)
        ok = self.limits.violation(self.heights(self.cand_genes)) == 0
        self.cand_genes = self.cand_genes[ok]
        self.cand_labels = [lab for lab, keep in zip(self.cand_labels, ok) if keep]
        self.race = Race(len(self.cand_genes))
        self.race_photons = _photons(RACE_PHOTONS * self.max_photons, self.batches)
        if len(self.cand_genes) == 1:
            self._finish_race()

    def _tell_race(self, genes, fitness, samples) -> None:
        self._race_round(samples)

    def _tell_final(self, genes, fitness, samples) -> None:
        self._race_round(samples)

    def _race_round(self, samples) -> None:
        self.race.add_round(samples)
        self.race_photons *= 2
        if self.race.done() or self.race.rounds >= RACE_ROUNDS:
            self._finish_race()

    def _finish_race(self) -> None:
        lead = self.race.leader()
        if self.phase == "final":
            # the planes are last; the best of them is the incumbent, and the leader of the
            # others is the best of that many challengers: Bonferroni
            from scipy.special import ndtri  # norm.isf(q) is -ndtri(q); scipy.stats costs 2 s to import

            n_planes = sum(lab.startswith(("best plane", "plane at")) for lab in self.cand_labels)
            first = len(self.cand_genes) - n_planes
            plane = self._incumbent_plane(first)
            z = float(-ndtri(PLANE_ALPHA / max(len(self.cand_genes) - 1, 1)))
            lead = self.race.leader_over(plane, z)
            leader = self.race.leader()
            if lead == plane != leader and self.race.rounds < RACE_ROUNDS + FINAL_DUEL_ROUNDS:
                duel = np.zeros_like(self.race.alive)
                duel[[leader, plane]] = True
                self.race.alive = duel             # undecided: the leader and the plane race on
                return
        est = self.race.estimates()
        self.log.append({"phase": self.phase, "run": "race", "winner": self.cand_labels[lead],
                         "rounds": self.race.rounds,
                         "estimates": {lab: (None if np.isnan(e) else float(e))
                                       for lab, e in zip(self.cand_labels, est)}})
        self._set_best(self.cand_genes[lead], float(est[lead]))
        if self.phase == "race":
            self.race_genes = self.cand_genes.copy()
            self.race_labels = list(self.cand_labels)
            self.race_leader = lead
            self.refine_start, self.refine_step = self.cand_genes[lead].copy(), self._refine_step()
            self.refine_start_fitness = float(est[lead])
            self.refine_first = len(self.cand_genes)
            self.phase = "refine"
            if self.evaluations >= self._phase_end(SEARCH_SHARE + REFINE_SHARE):
                self._next_phase()
        else:
            self.phase = "done"

    def _incumbent_plane(self, first: int) -> int:
        """The final race's incumbent among its planes (candidates `first` on).

        The plane at the highest wall sensor top (the lowest plane that leaves
        every wall sensor uncovered: the best measured for diffuse light) when
        it is still in the race; else the best alive plane.  Planes a few
        tenths of a mm apart differ by less than the race resolves: taking
        the best of them on race photons picked a plane 0.2 mm above the
        sensor top on arapuca-isotropic that 200,000 fresh photons put
        0.0011 below it (z = -1.9); the other planes challenge it like any
        candidate.
        """
        idx = range(first, len(self.cand_genes))
        tops = [i for i in idx if self.cand_labels[i].startswith("plane at sensor top") and self.race.alive[i]]
        if tops:
            return max(tops, key=lambda i: self.cand_genes[i][0])
        est = self.race.estimates()
        alive = [i for i in idx if self.race.alive[i]]
        return max(alive, key=lambda i: est[i]) if alive else first    # none alive: the leader

    def _set_best(self, genes: np.ndarray, fitness: float) -> None:
        self.best_genes = np.array(genes, dtype=np.float64)
        self.best_fitness = float(fitness)

    # ---- results and checkpoints ---------------------------------------------------

    def result(self) -> tuple[np.ndarray, float]:
        """(fine genes, fitness) of the best: after the final race, its winner on fresh photons."""
        return self.best_genes.copy(), self.best_fitness

    def initial(self) -> tuple[np.ndarray, float]:
        """(fine genes, noisy fitness) of the best screened surface."""
        return self.initial_genes.copy(), self.initial_fitness

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        arrays = {k: getattr(self, k) for k in self.ARRAYS}
        if self.es is not None:
            arrays |= self.es.state("es_")
        if self.race is not None:
            arrays |= self.race.state("race_")
        meta = {k: getattr(self, k) for k in self.META}
        meta |= {"rng": self.rng.bit_generator.state, "has_es": self.es is not None,
                 "has_race": self.race is not None}
        return arrays, json.loads(json.dumps(meta))

    @classmethod
    def restore(cls, design, x, y, arrays: dict, meta: dict, output=None) -> "Portfolio":
        bitgen = getattr(np.random, meta["rng"]["bit_generator"])()
        bitgen.state = meta["rng"]
        opt = cls(design, x, y, np.random.Generator(bitgen), output)
        for key in cls.ARRAYS:
            setattr(opt, key, np.array(arrays[key], dtype=np.float64))
        for key in cls.META:
            setattr(opt, key, meta[key])
        if meta["has_es"]:
            opt.es = CMASearch.from_state(arrays, "es_")
        if meta["has_race"]:
            opt.race = Race.from_state(arrays, "race_")
        return opt
