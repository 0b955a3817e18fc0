"""The GA step's work outside the tracer, on the paper's population: each piece against its first form.

On a 200-individual population of 64 x 64 heightfields (4,096 Fourier
genes, the paper's GA on designs/arapuca-isotropic.toml) it times, in
milliseconds per call (the median of `--repeat` calls):

- ``decode``: `FourierChromosome.decode` against the complex fancy-indexed
  ``+=`` it replaced (tests/test_ga_chromosome.py holds the two equal to the bit);
- ``mutation``: `uniform_mutation` at the GA's default rate and size against
  ``rng.uniform(-size, size)`` over every gene (tests/test_ga_operators.py:
  the same numbers, draw for draw);
- ``planes``: `heightfield_planes` into fresh arrays against a `PlaneScratch`
  reused from the last call, as `trace_population` now does.

One JSON line.  ``PYTHONPATH=<checkout>`` does not apply: the first forms are
written out here.

    python benchmarks/ga_step_overhead.py [--repeat 30]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from pipeline.ga import mutation
from pipeline.ga.chromosome import FourierChromosome
from pipeline.ga.settings import GASettings
from pipeline.trace.grid import PlaneScratch, heightfield_planes

POPULATION, NODES = 200, 64


def complex_add_decode(c: FourierChromosome, genes: np.ndarray) -> np.ndarray:
    """The FFT decoding as first written: fancy-indexed complex `+=`, then the Hermitian partners
    (tests/test_ga_chromosome.py holds `FourierChromosome.decode` to it, bit for bit)."""
    spec = np.zeros(genes.shape[:-1] + (c.ny, c.ncol), dtype=np.complex128)
    re = ~c.imag
    spec[..., c.rows[re], c.cols[re]] += genes[..., re]
    spec[..., c.rows[c.imag], c.cols[c.imag]] += 1j * genes[..., c.imag]
    if c._herm_r.size:
        spec[..., (-c._herm_r) % c.ny, c._herm_c] = np.conj(spec[..., c._herm_r, c._herm_c])
    return np.fft.irfft2(spec, s=(c.ny, c.nx), norm="forward")


def rng_uniform_mutation(genes, rate, size, rng):
    """The mutation as first written: ``rng.uniform(-size, size)`` over every gene
    (tests/test_ga_operators.py holds `uniform_mutation` to it, draw for draw)."""
    genes = np.asarray(genes, dtype=np.float64)
    size = np.broadcast_to(np.asarray(size, dtype=np.float64), genes.shape)
    hit = rng.random(genes.shape) < rate
    return np.where(hit, genes + rng.uniform(-size, size), genes)


def _ms(fn, repeat: int) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return round(1e3 * float(np.median(times)), 2)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=30)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    c = FourierChromosome(NODES, NODES)
    genes = rng.normal(size=(POPULATION, c.size))
    ga = GASettings()
    # the GA's own: per gene, mutation_size x the box's height (15 mm), at mutation_rate
    size = mutation.per_gene_size(ga.mutation_size * 15.0, c.levels, ga.mutation_decay)
    rate = ga.mutation_rate
    x = np.linspace(0.0, 100.0, NODES)
    y = np.linspace(0.0, 80.0, NODES)
    zs = 10.0 + rng.random((POPULATION, NODES, NODES))
    scratch = PlaneScratch()
    out = {
        "population": POPULATION, "nodes": NODES, "genes": c.size,
        "decode_ms": _ms(lambda: c.decode(genes), args.repeat),
        "decode_complex_add_ms": _ms(lambda: complex_add_decode(c, genes), args.repeat),
        "mutation_ms": _ms(lambda: mutation.uniform_mutation(genes, rate, size, np.random.default_rng(1)),
                           args.repeat),
        "mutation_rng_uniform_ms": _ms(lambda: rng_uniform_mutation(genes, rate, size, np.random.default_rng(1)),
                                       args.repeat),
        "planes_scratch_ms": _ms(lambda: heightfield_planes(x, y, zs, scratch), args.repeat),
        "planes_fresh_ms": _ms(lambda: heightfield_planes(x, y, zs), args.repeat),
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
