"""CMA-ES (pycma) on the same Fourier chromosome, behind the GA's ask/tell interface.

Generation 0 evaluates the same spherical initial population as the GA; its
best individual (sign test) is CMA-ES's start ``x0``, with step size
``sigma * box height`` (mm, gene units).  Generations 1.. are pycma's,
minimising ``-fitness`` (the mean over the M batches, common random numbers
within a generation).

Noise (``cma_noise``, default on): pycma's `cma.NoiseHandler` (UH-CMA-ES,
Hansen et al. 2009).  After each tell a few individuals (``2 + P/20``, chosen
by the handler) are re-evaluated on fresh photons (an independent seed per
generation, `run.reevaluation_seed`); when the two rankings disagree more
than noise-free ranks would, sigma is multiplied by the handler's factor, so
the search does not shrink onto noise.  The re-evaluations are traced as one
batch (the handler's own loop would trace one individual per call) and count
as evaluations.

pycma draws from numpy's global random state, which it seeds from its
``seed`` option; a checkpoint therefore stores the start and every fitness
told, and `restore` replays the asks and tells (cheap next to tracing), which
gives back pycma's exact state without pickling it.
"""

from __future__ import annotations

import numpy as np

from pipeline.ga import sign_test
from pipeline.ga.algorithm import GenerationRecord


class CMAES:
    """pycma behind ``ask / tell / stop / result / state / restore``.

    Parameters
    ----------
    genes : (P, G) float
        The initial population (evaluated as generation 0).
    settings : GASettings
    sigma0 : float
        Initial step size, gene units (mm).
    seed : int
        pycma's seed (> 0).
    """

    kind = "cmaes"

    def __init__(self, genes: np.ndarray, settings, sigma0: float, seed: int):
        self.initial = np.array(genes, dtype=np.float64)
        self.settings = settings
        self.sigma0 = float(sigma0)
        self.seed = int(seed)
        self.generation = -1
        self.evaluations = 0
        self.best_genes = self.initial[0].copy()
        self.best_fitness = float("nan")
        self.es = None
        self._asked = None
        self._initial_samples = None
        self._told: list[np.ndarray] = []
        self._reevals: list[np.ndarray] = []   # noise re-evaluations, per generation
        self.noise = None

    def _start(self, x0: np.ndarray) -> None:
        import cma

        opts = {"popsize": self.initial.shape[0], "seed": self.seed, "verbose": -9,
                "maxiter": np.inf, "tolfun": 0, "tolfunhist": 0, "tolx": 0, "tolstagnation": np.inf}
        self.es = cma.CMAEvolutionStrategy(x0, self.sigma0, opts)
        if getattr(self.settings, "cma_noise", False):
            self.noise = cma.NoiseHandler(self.es.N, maxevals=[1, 1, 1], epsilon=0, parallel=True)

    def _treat_noise(self, asked: np.ndarray, fit: np.ndarray, reevaluate) -> np.ndarray:
        """One NoiseHandler step (its ``__call__`` with the re-evaluations batched).

        Returns the re-evaluated fitness (to store for replay); scales sigma.
        """
        nh = self.noise
        nh.evaluations_just_done = 0
        idx = np.asarray(nh.indices(list(fit)), dtype=np.intp)
        values = np.asarray(reevaluate(asked[idx]), dtype=np.float64) if idx.size else np.zeros(0)
        nh.fit, nh.fitre, nh.idx = list(fit), list(fit), idx
        for i, v in zip(idx, values):
            nh.fitre[i] = -float(v)
        nh.evaluations_just_done = int(idx.size)
        if idx.size:
            nh.update_measure()
            self.es.sigma *= nh.treat()
        return values

    def ask(self) -> np.ndarray:
        if self.es is None:
            self._asked = self.initial.copy()
        else:
            self._asked = np.array(self.es.ask(), dtype=np.float64)
        return self._asked.copy()

    def tell(self, samples: np.ndarray, reevaluate=None) -> GenerationRecord:
        """Tell the asked population's samples ``(P, M)``.

        ``reevaluate(genes (n, G)) -> (n,)`` fitness on fresh photons is needed
        with ``cma_noise`` (from generation 1 on).
        """
        samples = np.asarray(samples, dtype=np.float64)
        if self._asked is None or samples.ndim != 2 or samples.shape[0] != self._asked.shape[0]:
            raise ValueError(f"expected samples of shape (P, M) for the asked population, got {samples.shape}")
        fitness = samples.mean(axis=1)
        order = sign_test.rank(samples)
        self.generation += 1
        self.evaluations += samples.shape[0]
        self.best_genes = self._asked[order[0]].copy()
        self.best_fitness = float(fitness[order[0]])
        if self.es is None:
            self._initial_samples = samples.copy()
            self._start(self.best_genes)
        else:
            self.es.tell(list(self._asked), list(-fitness))
            self._told.append(fitness.copy())
            if self.noise is not None:
                if reevaluate is None:
                    raise ValueError("cma_noise needs a reevaluate function")
                values = self._treat_noise(self._asked, -fitness, reevaluate)
                self._reevals.append(values)
                self.evaluations += values.size
        self._asked = None
        return GenerationRecord(self.generation, self.best_fitness, float(fitness.mean()),
                                float(fitness.std()), self.evaluations)

    def stop(self) -> bool:
        return self.generation >= self.settings.generations_to_run()

    def result(self) -> tuple[np.ndarray, float | None]:
        """The search distribution's mean (pycma's ``xfavorite``) and None (it was not traced).

        Not the best of the last population: that is the luckiest draw of P
        noisy evaluations, while the mean is the estimate CMA-ES converges
        to.  Before the first CMA-ES generation: the best initial individual.
        """
        if self.es is None or not self._told:
            return self.best_genes.copy(), self.best_fitness
        return np.array(self.es.result.xfavorite, dtype=np.float64), None

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        P = self.initial.shape[0]
        arrays = {"initial": self.initial, "best_genes": self.best_genes,
                  "initial_samples": (self._initial_samples if self._initial_samples is not None
                                      else np.zeros((0, 0))),
                  "told": np.array(self._told).reshape(len(self._told), P),
                  "reevals": (np.concatenate(self._reevals) if self._reevals else np.zeros(0)),
                  "reeval_counts": np.array([v.size for v in self._reevals], dtype=np.int64)}
        meta = {"generation": self.generation, "evaluations": self.evaluations,
                "best_fitness": self.best_fitness, "sigma0": self.sigma0, "seed": self.seed}
        return arrays, meta

    @classmethod
    def restore(cls, arrays: dict, meta: dict, settings) -> "CMAES":
        opt = cls(arrays["initial"], settings, meta["sigma0"], meta["seed"])
        if arrays["initial_samples"].size:
            opt.ask()
            opt.tell(arrays["initial_samples"])
            counts = arrays.get("reeval_counts", np.zeros(0, dtype=np.int64))
            ends = np.cumsum(counts)
            for g, fitness in enumerate(arrays["told"]):
                opt._asked = np.array(opt.es.ask(), dtype=np.float64)
                opt.es.tell(list(opt._asked), list(-fitness))
                opt._told.append(np.array(fitness, dtype=np.float64))
                if opt.noise is not None:
                    stored = np.array(arrays["reevals"][ends[g] - counts[g]:ends[g]], dtype=np.float64)
                    opt._reevals.append(opt._treat_noise(opt._asked, -np.asarray(fitness),
                                                         lambda genes, v=stored: v))
                opt._asked = None
        opt.generation = int(meta["generation"])
        opt.evaluations = int(meta["evaluations"])
        opt.best_genes = np.array(arrays["best_genes"], dtype=np.float64)
        opt.best_fitness = float(meta["best_fitness"])
        return opt
