"""The optimiser stage as a function: `optimize(design, out_dir)`.

Builds the grid and chromosome, the spherical initial population and the
evaluator, drives the ask/tell loop (GA or CMA-ES), appends `history.csv`
and writes `checkpoint.npz` after every generation, and at the end writes
`surface.npz` and `surface.json` with the best individual re-traced on fresh
photons (an independent seed).

Seeds: from the run's one seed, `numpy.random.SeedSequence` spawns the
operators' Generator (key 0), each generation's photon seed (key 1, g) --
the same for every individual of the generation: common random numbers --
and the final re-trace's seed (key 2).  Nothing depends on the wall clock,
the worker count or the scheduler, so a resumed or distributed run ends
bit-identical to a plain one.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from pipeline import __version__
from pipeline.atomic import write_json
from pipeline.errors import InputError
from pipeline.ga import checkpoint, history
from pipeline.ga.algorithm import GenerationRecord, GeneticAlgorithm
from pipeline.ga.bounds import clip_heights, height_floor
from pipeline.ga.chromosome import FourierChromosome, LegendreChromosome, make_chromosome
from pipeline.ga.population import (focused_radii, focused_sections, plane_heights,
                                   sphere_radii, sphere_sections)
from pipeline.surface_io import Heightfield, save_surface

log = logging.getLogger(__name__)


def _seed(seed: int, *key: int) -> int:
    return int(np.random.SeedSequence(seed, spawn_key=key).generate_state(1, np.uint32)[0])


def photon_seed(seed: int, generation: int) -> int:
    """The photon seed shared by every individual of `generation`."""
    return _seed(seed, 1, generation)


def reevaluation_seed(seed: int, generation: int) -> int:
    """The photon seed of CMA-ES's noise re-evaluations in `generation`."""
    return _seed(seed, 4, generation)


def retrace_seed(seed: int) -> int:
    """The independent seed of the final re-trace."""
    return _seed(seed, 2)


@dataclass(frozen=True)
class Problem:
    """The grid, chromosome and height bounds of a design: genes -> heightfields."""

    design: object
    x: np.ndarray
    y: np.ndarray
    chromosome: FourierChromosome | LegendreChromosome
    floor: np.ndarray

    @classmethod
    def from_design(cls, design) -> "Problem":
        s = design.surface
        x = np.linspace(0.0, design.box.width, s.nx)
        y = np.linspace(0.0, design.box.depth, s.ny)
        return cls(design, x, y, make_chromosome(s), height_floor(design, x, y))

    def heights(self, genes: np.ndarray) -> np.ndarray:
        """Valid heightfields ``(P, ny, nx)`` (or ``(ny, nx)``) of genes ``(P, G)`` (or ``(G,)``)."""
        return clip_heights(self.chromosome.decode(genes), self.floor, self.design.box.height)

    def initial_genes(self, population: int) -> np.ndarray:
        """Chromosomes of the initial spherical sections (`[ga] initial`), ``(P, G)``."""
        if self.design.ga.initial == "focused":
            radii = focused_radii(self.design, population)
            z = focused_sections(self.design, self.x, self.y, radii, self.floor)
        else:
            radii = sphere_radii(self.design, population)
            z = sphere_sections(self.design, self.x, self.y, radii, self.floor)
        n_planes = int(round(self.design.ga.planes * population))
        if n_planes:
            # the largest radii are the flattest sections: planes take their places
            heights = plane_heights(self.design, self.floor, n_planes)
            z[population - n_planes:] = np.maximum(heights[:, None, None], self.floor)
        return self.chromosome.encode(z)


@dataclass(frozen=True)
class OptimizeResult:
    surface: Heightfield
    efficiency: float
    stderr: float
    photons: int
    generation: int
    evaluations: int
    selection_fitness: float
    summary: dict


def fingerprint(design) -> dict:
    """What a checkpoint must match to be resumed (everything but the budget)."""
    ga = dataclasses.asdict(design.ga)
    for key in ("generations", "retrace_photons"):
        ga.pop(key)
    return json.loads(json.dumps({
        "box": dataclasses.asdict(design.box), "sensor": dataclasses.asdict(design.sensor),
        "source": dataclasses.asdict(design.source), "optics": dataclasses.asdict(design.optics),
        "surface": dataclasses.asdict(design.surface), "ga": ga}))


def _new_optimizer(design, problem: Problem):
    ga = design.ga
    genes = problem.initial_genes(ga.population)
    if ga.optimizer == "cmaes":
        from pipeline.ga.cmaes import CMAES
        return CMAES(genes, ga, ga.sigma * design.box.height, _seed(ga.seed, 3) or 1)
    rng = np.random.default_rng(np.random.SeedSequence(ga.seed, spawn_key=(0,)))
    from pipeline.ga.mutation import per_gene_size
    size = per_gene_size(ga.mutation_size * design.box.height, problem.chromosome.levels,
                         ga.mutation_decay)
    return GeneticAlgorithm(genes, ga, size, rng)


def _restore(design, arrays, meta):
    if meta["optimizer"] == "cmaes":
        from pipeline.ga.cmaes import CMAES
        return CMAES.restore(arrays, meta["state"], design.ga)
    return GeneticAlgorithm.restore(arrays, meta["state"], design.ga)


def check_resume(design, out_dir: Path) -> tuple[dict, dict]:
    """Load DIR's checkpoint and check it belongs to this design; InputError if not."""
    path = out_dir / checkpoint.NAME
    arrays, meta = checkpoint.load_checkpoint(path)
    if meta.get("optimizer") != design.ga.optimizer:
        raise InputError(str(path), "optimizer",
                         f"checkpoint is from --optimizer {meta.get('optimizer')}, not {design.ga.optimizer}")
    if meta.get("fingerprint") != fingerprint(design):
        raise InputError(str(path), None, "checkpoint was made with other design or [ga]/[surface] "
                         "settings (only the generation budget may change on --resume)")
    return arrays, meta


def optimize(design, out_dir: str | Path, *, resume: bool = False, workers: int = 1,
             scheduler: str | None = None,
             on_generation: Callable[[GenerationRecord, float], None] | None = None,
             evaluator=None) -> OptimizeResult:
    """Optimise `design`'s reflector; write the run folder; return the result.

    Parameters
    ----------
    design : Design
        Validated; its ``[ga]`` and ``[surface]`` sections hold every setting.
    out_dir : path
        Receives surface.npz, surface.json, history.csv, checkpoint.npz.
    resume : bool
        Continue from ``out_dir/checkpoint.npz`` (the last complete generation).
    workers : int
        Local processes sharing the evaluation (1: this process, all cores).
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a dask.distributed scheduler to evaluate on.
    on_generation : callable, optional
        Called with each `GenerationRecord` and the run's seconds so far.
    evaluator : Evaluator, optional
        Use this one instead of building it (tests, notebooks).

    Raises
    ------
    InputError
        Before anything is written: bad workers, unreachable scheduler, a
        checkpoint that is missing or from another design.
    """
    from pipeline.trace.scene import Scene

    out_dir = Path(out_dir)
    ga = design.ga
    if workers < 1:
        raise InputError("command line", "--workers", f"must be >= 1, got {workers}")
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(str(out_dir), None, "--out exists and is not a folder")
    state = check_resume(design, out_dir) if resume else None

    problem = Problem.from_design(design)
    scene = Scene.from_design(design)
    own_evaluator = evaluator is None
    if own_evaluator:
        from pipeline.ga.evaluate import make_evaluator
        try:
            evaluator = make_evaluator(scene, problem.x, problem.y, ga.photons, ga.batches,
                                       workers=workers, scheduler=scheduler)
        except (OSError, TimeoutError) as exc:
            raise InputError("command line", "--scheduler", f"cannot reach {scheduler}: {exc}") from None

    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        hist_path = out_dir / history.NAME
        if state is not None:
            arrays, meta = state
            opt = _restore(design, arrays, meta)
            elapsed0 = float(meta["seconds"])
            history.truncate(hist_path, opt.generation)
            log.info("resuming %s after generation %d", out_dir, opt.generation)
        else:
            opt = _new_optimizer(design, problem)
            elapsed0 = 0.0
            history.start(hist_path)
        t0 = time.perf_counter()
        fp = fingerprint(design)
        while not opt.stop():
            genes = opt.ask()
            samples = evaluator.samples(problem.heights(genes), photon_seed(ga.seed, opt.generation + 1))
            reseed = reevaluation_seed(ga.seed, opt.generation + 1)

            def reevaluate(genes_, reseed=reseed):
                return evaluator.samples(problem.heights(np.asarray(genes_)), reseed).mean(axis=1)

            record = opt.tell(samples, reevaluate=reevaluate)
            seconds = elapsed0 + time.perf_counter() - t0
            history.append(hist_path, record, seconds)
            arrays, opt_meta = opt.state()
            checkpoint.save_checkpoint(out_dir / checkpoint.NAME, arrays, {
                "optimizer": opt.kind, "fingerprint": fp, "seconds": seconds, "state": opt_meta})
            if on_generation is not None:
                on_generation(record, seconds)
        return _finish(design, problem, scene, opt, out_dir)
    finally:
        if own_evaluator:
            evaluator.close()


def _finish(design, problem: Problem, scene, opt, out_dir: Path) -> OptimizeResult:
    from pipeline.trace.kernel import trace_heightfield

    ga = design.ga
    genes, fitness = opt.result()
    hf = Heightfield(problem.x.copy(), problem.y.copy(), problem.heights(genes))
    seed = retrace_seed(ga.seed)
    tr = trace_heightfield(scene, hf, ga.retrace_photons, seed)
    summary = {
        "design": design.name,
        "efficiency": tr.efficiency,
        "stderr": tr.stderr,
        "photons": int(tr.photons),
        "seed": seed,
        "generation": int(opt.generation),
        "evaluations": int(opt.evaluations),
        "made_by": {
            "stage": "optimize",
            "optimizer": opt.kind,
            "run_seed": ga.seed,
            "selection_fitness": fitness,
            "selection_photons": ga.photons,
            "grid": [design.surface.nx, design.surface.ny],
            "genes": int(genes.size),
            "surface": dataclasses.asdict(design.surface),
            "ga": dataclasses.asdict(design.ga),
            "pipeline": __version__,
        },
    }
    save_surface(out_dir / "surface.npz", hf)
    write_json(out_dir / "surface.json", summary)
    return OptimizeResult(hf, tr.efficiency, tr.stderr, int(tr.photons), int(opt.generation),
                          int(opt.evaluations), fitness, summary)
