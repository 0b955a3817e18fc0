"""CMA-ES, written out: one (mu/mu_w, lambda) evolution strategy we can checkpoint exactly.

The standard algorithm of Hansen's tutorial ("The CMA Evolution Strategy: A
Tutorial", arXiv:1604.00772, defaults of Table 1): weighted recombination
of the best half, cumulative step-size adaptation, rank-one and rank-mu
covariance updates.  It maximises.  Written here rather than taken from
pycma because the portfolio needs (1) every random number from the run's
one `numpy.random.Generator` (pycma reseeds numpy's global state), and
(2) its whole state as a handful of arrays, so a checkpoint restores it bit
for bit without replaying the run.  pycma stays in the project as the
`cmaes` baseline (`pipeline.ga.cmaes`) and in the zoo's comparison.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline import libm


class CMASearch:
    """One CMA-ES run in gene space.

    Parameters
    ----------
    mean : (n,) float
        Start point.
    sigma : float
        Initial step size (gene units, mm).
    scales : (n,) float, optional
        Initial standard deviation of each gene relative to sigma (a
        diagonal start covariance): finer modes start with smaller steps.
    popsize : int, optional
        lambda; default 4 + floor(3 ln n).
    """

    def __init__(self, mean, sigma: float, scales=None, popsize: int | None = None):
        self.mean = np.array(mean, dtype=np.float64)
        n = self.mean.size
        self.n = n
        self.sigma = float(sigma)
        self.popsize = int(popsize or 4 + int(3 * math.log(n)))
        mu = self.popsize // 2
        # libm: NumPy's own log on an AVX-512 CPU differs in the last bit (pipeline/libm.py)
        w = math.log(mu + 0.5) - libm.log(np.arange(1, mu + 1))
        self.weights = w / w.sum()
        self.mueff = 1.0 / np.sum(self.weights**2)
        self.cs = (self.mueff + 2) / (n + self.mueff + 5)
        self.ds = 1 + 2 * max(0.0, np.sqrt((self.mueff - 1) / (n + 1)) - 1) + self.cs
        self.cc = (4 + self.mueff / n) / (n + 4 + 2 * self.mueff / n)
        self.c1 = 2 / ((n + 1.3) ** 2 + self.mueff)
        self.cmu = min(1 - self.c1, 2 * (self.mueff - 2 + 1 / self.mueff) / ((n + 2) ** 2 + self.mueff))
        self.chin = np.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
        s = np.ones(n) if scales is None else np.asarray(scales, dtype=np.float64)
        self.C = np.diag(s**2)
        self.ps = np.zeros(n)
        self.pc = np.zeros(n)
        self.generation = 0
        self._decompose()

    def _decompose(self) -> None:
        C = np.triu(self.C) + np.triu(self.C, 1).T
        vals, vecs = np.linalg.eigh(C)
        vals = np.maximum(vals, 1e-20 * max(vals.max(), 1e-300))
        self.C = C
        self.B = vecs
        self.D = np.sqrt(vals)

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        """lambda candidates ``(lambda, n)`` drawn from N(mean, sigma^2 C)."""
        z = rng.standard_normal((self.popsize, self.n))
        return self.mean + self.sigma * (z * self.D) @ self.B.T

    def tell(self, X: np.ndarray, fitness: np.ndarray) -> None:
        """Update from candidates ``X (lambda, n)`` and their fitness ``(lambda,)`` (higher is better)."""
        X = np.asarray(X, dtype=np.float64)
        fitness = np.asarray(fitness, dtype=np.float64)
        if X.shape != (self.popsize, self.n) or fitness.shape != (self.popsize,):
            raise ValueError(f"expected X ({self.popsize}, {self.n}) and fitness ({self.popsize},), "
                             f"got {X.shape} and {fitness.shape}")
        order = np.argsort(-fitness, kind="stable")[: self.weights.size]
        old = self.mean
        y = (X[order] - old) / self.sigma
        yw = self.weights @ y
        self.mean = old + self.sigma * yw
        inv_sqrt = self.B @ np.diag(1 / self.D) @ self.B.T
        self.ps = (1 - self.cs) * self.ps + np.sqrt(self.cs * (2 - self.cs) * self.mueff) * (inv_sqrt @ yw)
        self.generation += 1
        hsig = (np.linalg.norm(self.ps) / np.sqrt(1 - (1 - self.cs) ** (2 * self.generation))
                < (1.4 + 2 / (self.n + 1)) * self.chin)
        self.pc = (1 - self.cc) * self.pc + hsig * np.sqrt(self.cc * (2 - self.cc) * self.mueff) * yw
        rank_mu = (y.T * self.weights) @ y
        self.C = ((1 - self.c1 - self.cmu + (1 - hsig) * self.c1 * self.cc * (2 - self.cc)) * self.C
                  + self.c1 * np.outer(self.pc, self.pc) + self.cmu * rank_mu)
        self.sigma *= math.exp(float(min(1.0, (self.cs / self.ds) * (np.linalg.norm(self.ps) / self.chin - 1))))
        self._decompose()

    @property
    def step(self) -> float:
        """The largest standard deviation of the search distribution along a gene, mm."""
        return float(self.sigma * np.sqrt(np.max(np.diag(self.C))))

    def state(self, prefix: str) -> dict[str, np.ndarray]:
        """The whole run as arrays (keys prefixed), for checkpoints."""
        return {f"{prefix}mean": self.mean, f"{prefix}C": self.C, f"{prefix}ps": self.ps,
                f"{prefix}pc": self.pc,
                f"{prefix}scalars": np.array([self.sigma, self.popsize, self.generation], dtype=np.float64)}

    @classmethod
    def from_state(cls, arrays: dict, prefix: str) -> "CMASearch":
        sigma, popsize, generation = arrays[f"{prefix}scalars"]
        es = cls(arrays[f"{prefix}mean"], float(sigma), popsize=int(popsize))
        es.C = np.array(arrays[f"{prefix}C"], dtype=np.float64)
        es.ps = np.array(arrays[f"{prefix}ps"], dtype=np.float64)
        es.pc = np.array(arrays[f"{prefix}pc"], dtype=np.float64)
        es.generation = int(generation)
        es._decompose()
        return es
