"""The optimiser stage: the paper's genetic algorithm (and CMA-ES) on a Fourier chromosome.

One module per concept: `chromosome` (FFT genes), `population` (spherical
initial sections), `bounds` (heights in the box, sensor uncovered),
`selection`, `mating`, `crossover`, `mutation` (the operators), `sign_test`
(ranking under noise), `algorithm` (the GA's ask/tell loop), `cmaes`
(pycma on the same genes), `evaluate` (local / Dask), `checkpoint`,
`history`, and `run.optimize` which ties them into the stage.
"""

from __future__ import annotations


def optimize(*args, **kwargs):
    """See `pipeline.ga.run.optimize` (imported lazily: it needs the tracer)."""
    from pipeline.ga.run import optimize as _optimize
    return _optimize(*args, **kwargs)
