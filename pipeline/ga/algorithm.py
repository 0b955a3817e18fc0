"""The genetic algorithm as an ask/tell loop (pycma style).

``ask()`` gives the genes of the population to evaluate; ``tell(samples)``
takes their fitness on M paired photon batches, ranks them with the sign
test, and breeds the next population:

1. rank (sign test, `sign_test.rank`), best first;
2. survival: truncation to the top fraction (`selection.truncation`);
3. elitism: the best `elites` are copied unchanged -- and evaluated again
   with the next generation's photons, so a lucky draw does not stay on top.
   With ``elite_pool`` (ours, the default) an elite keeps its samples: its
   fitness is the mean over every generation it has been evaluated in, so it
   sharpens with age.  The best child of a generation becomes the
   *challenger*: it is carried unchanged into the next generation and takes
   the weakest elite's place only if it beats it there, in the one-sided
   sign test over that generation's M paired batches (p < ``displace_alpha``).
   One test per generation, on photons that did not choose the challenger:
   testing every child on the photons that ranked it (as this GA first did)
   let a child exactly as good as the elites displace one in about 40 % of
   generations.  Without pooling the elites are simply the top of this
   generation's ranking;
4. mating: survivors choose partners with probability proportional to
   fitness (`mating.fitness_proportional_pairs`);
5. recombination: Toledo blend crossover (`crossover.toledo_crossover`);
6. mutation (`mutation.uniform_mutation`).

All randomness comes from the one `numpy.random.Generator` given to the
constructor.  `state()` / `restore()` round-trip the loop through plain
arrays and JSON-able values, for checkpoints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.ga import crossover, mating, mutation, selection, sign_test


@dataclass(frozen=True)
class GenerationRecord:
    """What one `tell` learnt: generation 0 is the initial population."""

    generation: int
    best: float
    mean: float
    std: float
    evaluations: int


class GeneticAlgorithm:
    """The paper's GA over a fixed-size real chromosome.

    Parameters
    ----------
    genes : (P, G) float
        The initial population's chromosomes.
    settings : GASettings
        ``generations, survival, elites, mutation_rate``.
    mutation_size : float or (G,) float
        Largest mutation of each gene, in gene units (mm).
    rng : numpy.random.Generator
    """

    kind = "ga"

    def __init__(self, genes: np.ndarray, settings, mutation_size: float,
                 rng: np.random.Generator):
        self.genes = np.array(genes, dtype=np.float64)
        if self.genes.ndim != 2 or self.genes.shape[0] < 2:
            raise ValueError(f"expected genes of shape (P >= 2, G), got {self.genes.shape}")
        self.settings = settings
        self.mutation_size = np.broadcast_to(np.asarray(mutation_size, dtype=np.float64),
                                             self.genes.shape[1:]).copy()
        self.rng = rng
        self.generation = -1          # last generation told; -1 before the initial one
        self.evaluations = 0
        self.best_genes = self.genes[0].copy()
        self.best_fitness = float("nan")
        # The first `elite_count` rows of `genes` are carried elites: their
        # summed per-generation fitness and how many generations it pools.
        self.elite_count = 0
        self.elite_sum = np.zeros(0)
        self.elite_n = np.zeros(0, dtype=np.int64)
        # Row `elite_count` is the challenger when there is one (elite_pool only).
        self.challenger = False
        self.displacements = 0

    # ---- ask / tell ---------------------------------------------------------

    def ask(self) -> np.ndarray:
        """Genes ``(P, G)`` of the population to evaluate next (a copy)."""
        return self.genes.copy()

    def carried(self) -> int:
        """Rows of the asked population carried from the last generation: elites, then the challenger."""
        return self.elite_count + int(self.challenger)

    def tell(self, samples: np.ndarray, reevaluate=None, full=None) -> GenerationRecord:
        """Rank the asked population by its fitness samples ``(P, M)`` and breed the next.

        ``reevaluate`` is accepted for interface symmetry with `CMAES` and unused.
        ``full`` ``(P,)`` bool, from a screened generation (`pipeline.ga.screen`):
        the rows whose samples are on all the generation's photons, the others'
        on its first share.  The full rows, which hold every carried row and
        the top of the screening, rank ahead of the rest, each group by the
        sign test on its own samples, so no two individuals are compared on
        different photons.
        """
        samples = np.asarray(samples, dtype=np.float64)
        P = self.genes.shape[0]
        if samples.ndim != 2 or samples.shape[0] != P:
            raise ValueError(f"expected samples of shape ({P}, M), got {samples.shape}")
        fitness = samples.mean(axis=1)
        if full is None:
            order = sign_test.rank(samples)
        else:
            full = np.asarray(full, dtype=bool)
            if full.shape != (P,) or not full[:self.carried()].all():
                raise ValueError("expected full of shape (P,) holding every carried row")
            top, rest = np.flatnonzero(full), np.flatnonzero(~full)
            order = np.concatenate([top[sign_test.rank(samples[top])],
                                    rest[sign_test.rank(samples[rest])]]).astype(np.intp)
        self.generation += 1
        self.evaluations += P
        challenger = -1
        if self.settings.elite_pool and self.settings.elites > 0:
            elites, pooled_sum, pooled_n = self._pooled_elites(samples, fitness, order)
            challenger = self._next_challenger(order, elites)
            pooled = pooled_sum / pooled_n
            best = int(np.argmax(pooled))
            self.best_genes = self.genes[elites[best]].copy()
            self.best_fitness = float(pooled[best])
        else:
            elites = order[:self.settings.elites]
            pooled_sum, pooled_n = fitness[elites], np.ones(elites.size, dtype=np.int64)
            self.best_genes = self.genes[order[0]].copy()
            self.best_fitness = float(fitness[order[0]])
        record = GenerationRecord(self.generation, self.best_fitness, float(fitness.mean()),
                                  float(fitness.std()), self.evaluations)
        if challenger >= 0 and elites.size >= self.genes.shape[0] - 1:
            challenger = -1          # no room beside the elites
        self.genes = self._breed(order, fitness, elites, challenger)
        self.challenger = challenger >= 0
        self.elite_count = int(elites.size)
        self.elite_sum = np.asarray(pooled_sum, dtype=np.float64)
        self.elite_n = np.asarray(pooled_n, dtype=np.int64)
        return record

    def _pooled_elites(self, samples, fitness, order):
        """Next elites (population indices) with their pooled fitness sums and counts.

        The carried elites (rows ``0 .. elite_count-1``) add this generation's
        fitness to their pool.  The challenger (row ``elite_count``, when
        there is one) takes a free elite place, or displaces the elite of
        lowest pooled fitness if it beats it significantly on this
        generation's paired batches (`sign_test.sign_p_greater`, p <
        ``displace_alpha``).  Free places left (the first generations) go to
        the best of this generation's ranking.
        """
        E, k = self.settings.elites, self.elite_count
        idx = list(range(k))
        total = list(self.elite_sum + fitness[:k])
        count = list(self.elite_n + 1)
        if self.challenger:
            c = k
            if len(idx) < E:
                idx.append(c), total.append(float(fitness[c])), count.append(1)
            else:
                weakest = int(np.argmin(np.array(total) / np.array(count)))
                if sign_test.sign_p_greater(samples[c], samples[idx[weakest]]) < self.settings.displace_alpha:
                    del idx[weakest], total[weakest], count[weakest]
                    idx.append(c), total.append(float(fitness[c])), count.append(1)
                    self.displacements += 1
        for c in order:
            if len(idx) >= E:
                break
            c = int(c)
            if c not in idx:
                idx.append(c), total.append(float(fitness[c])), count.append(1)
        return np.array(idx, dtype=np.intp), np.array(total), np.array(count, dtype=np.int64)

    def _next_challenger(self, order, elites) -> int:
        """The best-ranked individual of this generation that is not an elite (-1: none)."""
        taken = set(int(e) for e in elites)
        for c in order:
            if int(c) not in taken:
                return int(c)
        return -1

    def stop(self) -> bool:
        return self.generation >= self.settings.generations_to_run()

    def result(self) -> tuple[np.ndarray, float]:
        """(genes, fitness) of the best individual of the last generation told."""
        return self.best_genes.copy(), self.best_fitness

    def _breed(self, order: np.ndarray, fitness: np.ndarray, elite_idx: np.ndarray,
               challenger: int = -1) -> np.ndarray:
        s = self.settings
        P = self.genes.shape[0]
        survivors = selection.truncation(order, s.survival)
        elites = self.genes[elite_idx[:s.elites]]
        if challenger >= 0:
            elites = np.concatenate([elites, self.genes[challenger][None]])
        n_children = P - elites.shape[0]
        pairs = mating.fitness_proportional_pairs(fitness[survivors], (n_children + 1) // 2, self.rng)
        parents = self.genes[survivors]
        children = crossover.toledo_crossover(parents[pairs[:, 0]], parents[pairs[:, 1]], self.rng)
        children = mutation.uniform_mutation(children[:n_children], s.mutation_rate,
                                             self.mutation_size, self.rng)
        return np.concatenate([elites, children])

    # ---- checkpoint -----------------------------------------------------------

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        """(arrays, JSON-able meta) from which `restore` rebuilds this exact loop."""
        arrays = {"genes": self.genes, "best_genes": self.best_genes,
                  "mutation_size": self.mutation_size, "elite_sum": self.elite_sum,
                  "elite_n": self.elite_n}
        meta = {"generation": self.generation, "evaluations": self.evaluations,
                "best_fitness": self.best_fitness, "rng": self.rng.bit_generator.state,
                "challenger": self.challenger, "displacements": self.displacements}
        return arrays, meta

    @classmethod
    def restore(cls, arrays: dict, meta: dict, settings) -> "GeneticAlgorithm":
        bitgen = getattr(np.random, meta["rng"]["bit_generator"])()
        bitgen.state = meta["rng"]
        ga = cls(arrays["genes"], settings, arrays["mutation_size"], np.random.Generator(bitgen))
        ga.generation = int(meta["generation"])
        ga.evaluations = int(meta["evaluations"])
        ga.best_genes = np.array(arrays["best_genes"], dtype=np.float64)
        ga.best_fitness = float(meta["best_fitness"])
        ga.elite_sum = np.array(arrays["elite_sum"], dtype=np.float64)
        ga.elite_n = np.array(arrays["elite_n"], dtype=np.int64)
        ga.elite_count = int(ga.elite_sum.size)
        ga.challenger = bool(meta["challenger"])
        ga.displacements = int(meta["displacements"])
        return ga
