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
from pipeline.ga.chromosome import FourierChromosome, LegendreChromosome, make_chromosome
from pipeline.ga.fabrication import FabricationLimits
from pipeline.ga.portfolio import Portfolio, Request
from pipeline.ga.population import (focused_radii, focused_sections, plane_heights,
                                   sphere_radii, sphere_sections)
from pipeline.ga.screen import finalist_count, screened_samples
from pipeline.ga.settings import grid_axes, grid_nodes, output_axes, output_refine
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


def plane_scan_seed(seed: int) -> int:
    """The independent seed of the final scan for the best flat plane."""
    return _seed(seed, 6)


@dataclass(frozen=True)
class Problem:
    """The grid, chromosome and fabrication limits of a design (ga, cmaes): genes -> heightfields."""

    design: object
    x: np.ndarray
    y: np.ndarray
    chromosome: FourierChromosome | LegendreChromosome
    limits: FabricationLimits

    @classmethod
    def from_design(cls, design) -> "Problem":
        x, y = grid_axes(design)
        basis, modes = design.surface.resolved(design.ga.optimizer)
        return cls(design, x, y, make_chromosome(basis, x.size, y.size, modes),
                   FabricationLimits.from_design(design, x, y))

    @property
    def floor(self) -> np.ndarray:
        """Lowest allowed height at each node, ``(ny, nx)`` mm."""
        return self.limits.lower

    def heights(self, genes: np.ndarray) -> np.ndarray:
        """Valid heightfields ``(P, ny, nx)`` (or ``(ny, nx)``) of genes ``(P, G)`` (or ``(G,)``)."""
        return self.limits.project(self.chromosome.decode(genes))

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
            # flat planes: decoding puts the sensor skirts back (`FabricationLimits.project`)
            heights = plane_heights(self.design, self.floor, n_planes)
            z[population - n_planes:] = heights[:, None, None]
        return self.chromosome.encode(z)


class GenesLoop:
    """The GA or pycma's CMA-ES behind the driver's Request protocol.

    They ask for genes on a fixed chromosome and `photons` per evaluation;
    this turns genes into heightfields and remembers the initial best.
    """

    def __init__(self, inner, problem: Problem):
        self.inner = inner
        self.problem = problem
        self.kind = inner.kind
        self._asked = None
        self.initial_genes = None
        self.initial_fitness = float("nan")

    generation = property(lambda self: self.inner.generation)
    evaluations = property(lambda self: self.inner.evaluations)

    def stop(self) -> bool:
        return self.inner.generation >= self.problem.design.ga.generations_to_run()

    def ask(self) -> Request:
        ga = self.problem.design.ga
        self._asked = self.inner.ask()
        return Request(self.problem.heights(self._asked), ga.photons,
                       photon_seed(ga.seed, self.inner.generation + 1))

    def carried(self) -> int:
        """Rows of the next asked population carried from the last (GA only)."""
        return self.inner.carried()

    def tell(self, samples, reevaluate=None, full=None) -> GenerationRecord:
        first = self.inner.generation < 0
        genes_fn = None
        if reevaluate is not None:
            g = self.inner.generation + 1
            seed = reevaluation_seed(self.problem.design.ga.seed, g)

            def genes_fn(genes):
                return reevaluate(self.problem.heights(np.asarray(genes)), seed)
        if first:   # generation 0 is never screened: every row holds all its photons
            k = int(np.argmax(np.asarray(samples).mean(axis=1)))
            self.initial_genes = np.array(self._asked[k])
            self.initial_fitness = float(np.asarray(samples)[k].mean())
        if full is not None:
            return self.inner.tell(samples, reevaluate=genes_fn, full=full)
        return self.inner.tell(samples, reevaluate=genes_fn)

    def result(self):
        return self.inner.result()

    def heights(self, genes) -> np.ndarray:
        return self.problem.heights(genes)

    def initial(self):
        return self.initial_genes, self.initial_fitness

    def state(self):
        arrays, meta = self.inner.state()
        arrays = dict(arrays)
        if self.initial_genes is not None:
            arrays["loop_initial_genes"] = self.initial_genes
        return arrays, meta | {"initial_fitness": self.initial_fitness}

    def restore_initial(self, arrays: dict, meta: dict) -> None:
        if "loop_initial_genes" in arrays:
            self.initial_genes = np.array(arrays["loop_initial_genes"], dtype=np.float64)
        self.initial_fitness = float(meta.get("initial_fitness", float("nan")))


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
    """What a checkpoint must match to be resumed (everything but the budget of ga / cmaes)."""
    ga = dataclasses.asdict(design.ga)
    budget = ("generations", "retrace_photons")
    if design.ga.optimizer != "portfolio":
        budget += ("evaluations",)
    if not design.ga.screened():
        # a checkpoint written before screening existed still matches
        budget += ("screen", "finalists")
    for key in budget:
        ga.pop(key)
    fp = {
        "box": dataclasses.asdict(design.box), "sensor": dataclasses.asdict(design.sensor),
        "source": dataclasses.asdict(design.source), "optics": dataclasses.asdict(design.optics),
        "surface": dataclasses.asdict(design.surface), "ga": ga}
    if design.ga.objective == "robust":   # issue 12: the tolerance model is part of the objective
        from pipeline.ga.robust import model_fingerprint
        fp["tolerance"] = model_fingerprint(design)
    return json.loads(json.dumps(fp))


def _new_optimizer(design):
    ga = design.ga
    rng = np.random.default_rng(np.random.SeedSequence(ga.seed, spawn_key=(0,)))
    if ga.optimizer == "portfolio":
        return Portfolio(design, *grid_axes(design), rng, _output_grid(design))
    problem = Problem.from_design(design)
    genes = problem.initial_genes(ga.population)
    if ga.optimizer == "cmaes":
        from pipeline.ga.cmaes import CMAES
        return GenesLoop(CMAES(genes, ga, ga.sigma * design.box.height, _seed(ga.seed, 3) or 1), problem)
    from pipeline.ga.mutation import per_gene_size
    size = per_gene_size(ga.mutation_size * design.box.height, problem.chromosome.levels,
                         ga.mutation_decay)
    return GenesLoop(GeneticAlgorithm(genes, ga, size, rng), problem)


def _output_grid(design):
    """The result's grid when it is not the optimiser's (`output_axes`), else None."""
    return output_axes(design) if output_refine(design) > 1 else None


def _restore(design, arrays, meta):
    if meta["optimizer"] == "portfolio":
        return Portfolio.restore(design, *grid_axes(design), arrays, meta["state"], _output_grid(design))
    problem = Problem.from_design(design)
    if meta["optimizer"] == "cmaes":
        from pipeline.ga.cmaes import CMAES
        loop = GenesLoop(CMAES.restore(arrays, meta["state"], design.ga), problem)
    else:
        loop = GenesLoop(GeneticAlgorithm.restore(arrays, meta["state"], design.ga), problem)
    loop.restore_initial(arrays, meta["state"])
    return loop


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
    if meta["optimizer"] == "portfolio":
        missing = [k for k in Portfolio.META if k not in meta.get("state", {})]
        if missing:
            raise InputError(str(path), "state", f"checkpoint was written by an earlier version of the "
                             f"portfolio optimiser (no {missing[0]!r}): run again without --resume")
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
        Use this one instead of building it (tests, notebooks).  For the
        portfolio on a directed beam and a wall sensor it must also trace the
        result's finer grid (`Evaluator.on_grid`, which every subclass has).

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
    if resume:
        from pipeline.atomic import remove_temporaries

        remove_temporaries(out_dir)        # a killed run's half-written checkpoint, if any

    x, y = grid_axes(design)
    scene = Scene.from_design(design)
    own_evaluator = evaluator is None
    if own_evaluator:
        from pipeline.ga.evaluate import make_evaluator
        try:
            if ga.objective == "robust":   # issue 12: the robust objective wraps the evaluator
                from pipeline.ga.robust import make_robust_evaluator
                evaluator = make_robust_evaluator(design, x, y, workers=workers, scheduler=scheduler)
            else:
                evaluator = make_evaluator(scene, x, y, ga.photons, ga.batches,
                                           workers=workers, scheduler=scheduler)
        except (OSError, TimeoutError) as exc:
            raise InputError("command line", "--scheduler", f"cannot reach {scheduler}: {exc}") from None

    # the portfolio's final race on the result's grid (`Request.grid`)
    output = _output_grid(design)
    out_evaluator = evaluator if output is None else evaluator.on_grid(*output)

    def reevaluate(zs, seed):
        return evaluator.samples(zs, seed).mean(axis=1)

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
            opt = _new_optimizer(design)
            elapsed0 = 0.0
            history.start(hist_path)
        t0 = time.perf_counter()
        fp = fingerprint(design)
        while not opt.stop():
            req = opt.ask()
            # The GA's screened generations (pipeline/ga/screen.py); generation 0 fills
            # the elites from the whole population, so it is traced in full.
            if ga.screened() and opt.generation >= 0:
                samples, full = screened_samples(
                    evaluator, req.heights, req.seed, req.photons, ga.screen_photons(), opt.carried(),
                    finalist_count(ga.population, ga.finalists))
                record = opt.tell(samples, reevaluate=reevaluate, full=full)
            else:
                on = out_evaluator if req.grid == "output" else evaluator
                samples = on.samples(req.heights, req.seed, req.photons, req.guides)
                record = opt.tell(samples, reevaluate=reevaluate)
            seconds = elapsed0 + time.perf_counter() - t0
            history.append(hist_path, record, seconds)
            arrays, opt_meta = opt.state()
            checkpoint.save_checkpoint(out_dir / checkpoint.NAME, arrays, {
                "optimizer": opt.kind, "fingerprint": fp, "seconds": seconds, "state": opt_meta})
            if on_generation is not None:
                on_generation(record, seconds)
        return _finish(design, scene, opt, x, y, out_dir)
    finally:
        if own_evaluator:
            evaluator.close()


#: Batches of the final re-trace's paired comparisons (initial best, best plane).
FINAL_BATCHES = 100
#: Planes of the final scan for the best flat plane, and photons each.
PLANE_SCAN = 16
PLANE_SCAN_PHOTONS = 10_000


def best_plane(design, scene, x, y, seed: int) -> tuple[np.ndarray, float]:
    """The best flat plane (with the sensor skirts), scanned on fresh photons: (heights, mm)."""
    from pipeline.trace.kernel import trace_population

    limits = FabricationLimits.from_design(design, x, y)
    H = design.box.height
    levels = np.linspace(float(limits.lower.min()), H, PLANE_SCAN)
    tops = [min(s.center[1] + s.size[1] / 2, H) for s in _sensors(design) if s.face != "window"]
    levels = np.unique(np.concatenate([levels, tops]))
    zs = limits.project(np.broadcast_to(levels[:, None, None], (levels.size, y.size, x.size)))
    res = trace_population(scene, x, y, zs, PLANE_SCAN_PHOTONS, seed)
    k = int(np.argmax(res.detected))
    return zs[k], float(levels[k])


def _sensors(design):
    from pipeline.ga.sensors import design_sensors
    return design_sensors(design)


def _versus(a: np.ndarray, b: np.ndarray, photons: int) -> dict:
    from pipeline.ga.race import paired_difference

    out = paired_difference(a, b)
    if not np.isfinite(out["z"]):
        # every batch differs by the same amount (e.g. a plane that detects nothing): no
        # spread, no finite z; surface.json stays strict JSON (no Infinity), the sign is kept
        out["z"], out["z_unbounded"] = None, ("above" if out["z"] > 0 else "below")
    return {"efficiency": float(b.mean()), "stderr": float(np.sqrt(max(b.mean() * (1 - b.mean()), 0) / photons)),
            **out}


def _z(comparison: dict) -> float:
    """A comparison's z, infinite where _versus recorded it as unbounded."""
    if comparison["z"] is not None:
        return comparison["z"]
    return float("inf") if comparison["z_unbounded"] == "above" else float("-inf")


def _finish(design, scene, opt, x, y, out_dir: Path) -> OptimizeResult:
    from pipeline.trace.kernel import trace_heightfield, trace_population

    ga = design.ga
    genes, fitness = opt.result()
    # the result on its output grid (finer than the optimiser's for a directed beam on a wall
    # sensor: `output_axes`), the same surface between the optimiser's nodes
    output = _output_grid(design)
    if output is not None:
        # only the portfolio has an output grid; its decoder there is the final race's
        (xo, yo), decoder = output, opt.output_decoder
    else:
        xo, yo, decoder = x, y, opt
    hf = Heightfield(xo.copy(), yo.copy(), decoder.heights(genes).reshape(yo.size, xo.size))
    seed = retrace_seed(ga.seed)
    init_genes, init_fitness = opt.initial()
    init_z = opt.heights(init_genes).reshape(y.size, x.size)
    # [ga] guide: the result (and the initial best) each with its own light guide
    guide_at = getattr(opt, "guide_bottom", lambda g: None)
    bottom, init_bottom = guide_at(genes), guide_at(init_genes)
    init_scene = scene
    if bottom is not None:
        from pipeline.ga.guide import design_with_guide, scene_with_guide

        design = design_with_guide(design, float(bottom[0]))
        scene, init_scene = scene_with_guide(scene, float(bottom[0])), scene_with_guide(scene, float(init_bottom[0]))
    tr = trace_heightfield(scene, hf, ga.retrace_photons, seed)
    # the initial best and the best plane on the same fresh photons: paired comparisons
    # (the error of a difference is the spread of the batch differences: valid even where
    # the initial best's own guide makes the pairs less alike)
    plane_z, plane_height = best_plane(design, scene, x, y, plane_scan_seed(ga.seed))
    batches = FINAL_BATCHES if ga.retrace_photons % FINAL_BATCHES == 0 and ga.retrace_photons >= 2 * FINAL_BATCHES else 1
    # (each traced apart: the result's grid may not be theirs; the same photon ids, so paired)
    result = trace_population(scene, hf.x, hf.y, hf.z[None], ga.retrace_photons, seed, batches)
    first = trace_population(init_scene, x, y, init_z[None], ga.retrace_photons, seed, batches)
    best = trace_population(scene, x, y, plane_z[None], ga.retrace_photons, seed, batches)
    per_batch = np.concatenate([result.detected_by_batch, first.detected_by_batch,
                                best.detected_by_batch]) / (ga.retrace_photons / batches)
    limits = FabricationLimits.from_design(design, hf.x, hf.y)
    level = float(np.median(hf.z))
    is_plane = bool(np.allclose(hf.z, limits.project(np.full_like(hf.z, level)), atol=1e-9))
    plane = _versus(per_batch[0], per_batch[2], ga.retrace_photons) | {"height": plane_height}
    if batches > 1:
        plane["verdict"] = ("beats the best plane" if _z(plane) > 1.645 else
                            "no better than the best plane" if _z(plane) > -1.645 else
                            "worse than the best plane")
    else:
        plane["verdict"] = "not tested (too few photons)"
    if is_plane:
        plane["verdict"] += f" (the result is a plane at {level:.4g} mm)"
    initial = _versus(per_batch[0], per_batch[1], ga.retrace_photons) | {"selection_fitness": init_fitness}
    summary = {
        "design": design.name,
        "efficiency": tr.efficiency,
        "stderr": tr.stderr,
        "photons": int(tr.photons),
        "seed": seed,
        "fates": tr.fates.to_dict() if tr.fates is not None else None,
        "guide": None if bottom is None else {"bottom": float(bottom[0]),
                                              "initial_bottom": float(init_bottom[0])},
        "generation": int(opt.generation),
        "evaluations": int(opt.evaluations),
        "initial": initial,
        "versus_best_plane": plane,
        "made_by": {
            "stage": "optimize",
            "optimizer": opt.kind,
            "run_seed": ga.seed,
            "selection_fitness": fitness,
            "selection_photons": ga.photons,
            "grid": list(grid_nodes(design)),
            "output_grid": [int(hf.x.size), int(hf.y.size)],
            "genes": int(np.asarray(genes).size),
            "surface": dataclasses.asdict(design.surface),
            "ga": dataclasses.asdict(design.ga),
            "pipeline": __version__,
        },
    }
    if getattr(opt, "log", None):
        # keys sorted, as the checkpoint stores them, so a resumed run writes the same bytes
        summary["made_by"]["log"] = json.loads(json.dumps(opt.log, sort_keys=True))
    save_surface(out_dir / "surface.npz", hf)
    save_surface(out_dir / "initial.npz", Heightfield(x.copy(), y.copy(), init_z))
    write_json(out_dir / "surface.json", summary)
    return OptimizeResult(hf, tr.efficiency, tr.stderr, int(tr.photons), int(opt.generation),
                          int(opt.evaluations), fitness, summary)
