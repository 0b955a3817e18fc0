"""One BLAS thread per process: the pipeline's matrices are small, and the tracer needs the cores.

OpenBLAS's worker threads busy-wait for a while after every call before they
sleep.  The optimiser's step alternates small BLAS calls (a population's genes
decoded to heights, a matrix product; CMA-ES's eigendecomposition) with numba's
parallel tracing, and on a 2-core machine the spinning BLAS thread took a core
from the tracer: a refine's kernel call, 14 surfaces on 2,000 photons each,
took 0.21 s after a BLAS call and 0.11 s when repeated at once, and a default
`pipeline optimize` of a Lambertian wall-sensor design 70 s against 55 s with
one BLAS thread, timed in turn (docs/benchmarks.md, "The default run").  Nothing here is big
enough for more threads to pay: `pipeline shape`, the heaviest linear algebra
(least-squares operators, sparse solves), took 54-55 s either way.

A user's own `OPENBLAS_NUM_THREADS` or `MKL_NUM_THREADS` wins: then nothing is
changed.
"""

from __future__ import annotations

import os
import sys

#: The environment variables that set a BLAS library's threads when it loads.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def limit_blas_threads() -> bool:
    """Give every BLAS library of this process (and its children) one thread.

    Sets the variables for the libraries that load later (scipy brings its own
    OpenBLAS) and for child processes; a library already loaded (numpy imported
    before `pipeline`) is limited through threadpoolctl.  Returns False, changing
    nothing, when the user set any of `BLAS_THREAD_VARIABLES`.
    """
    if any(name in os.environ for name in BLAS_THREAD_VARIABLES):
        return False
    for name in BLAS_THREAD_VARIABLES:
        os.environ[name] = "1"
    if "numpy" in sys.modules:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1, user_api="blas")
    return True
