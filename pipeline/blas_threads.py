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

One kernel, too (`pin_blas_kernels`): OpenBLAS picks its kernels by the CPU
when it loads, and a CPU with AVX-512 gets others than one with AVX2 (MKL
chooses its code path by the CPU too).  Their products, norms and
eigenvectors differ in the last bits, and the optimiser's decoded heights
and CMA-ES's samples with them: forced onto the AVX-512 kernels
(`OPENBLAS_CORETYPE=SkylakeX`), NumPy's products, eigenvectors and least
squares of the optimiser's sizes changed bits on an AMD EPYC (Zen 5).  So
on every x86-64 CPU with AVX2 and FMA the pipeline asks for OpenBLAS's
Haswell kernels (its own choice on AVX2 CPUs) and MKL's AVX2 code path; with
`pipeline.libm` for the elementary functions the optimiser then ends on the
same result on either kind of CPU (docs/optimizer.md, "Seeds and
reproducibility").  A user's own `OPENBLAS_CORETYPE` or `MKL_CBWR` wins.

A program that imports numpy before `pipeline` has loaded OpenBLAS already,
and a loaded OpenBLAS keeps its kernels (threadpoolctl can change its
threads, not its kernels): when it took others than Haswell's and the user
did not choose them, `pin_blas_kernels` says so once, as a RuntimeWarning.
"""

from __future__ import annotations

import os
import platform
import sys
import warnings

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


#: What asks OpenBLAS and MKL, when they load, for their kernels of an AVX2 CPU.
BLAS_KERNEL_VARIABLES = {"OPENBLAS_CORETYPE": "Haswell", "MKL_CBWR": "AVX2"}


def pin_blas_kernels() -> bool:
    """Ask every BLAS library loaded from now on for its AVX2 kernels.

    Only on an x86-64 CPU with AVX2 and FMA (read from /proc/cpuinfo; elsewhere
    nothing is changed), and a variable the user set is left as it is.  A
    library already loaded keeps the kernels it chose: True only when numpy's
    BLAS was not loaded yet, so the pin holds for it; else, unless the user set
    `OPENBLAS_CORETYPE`, a RuntimeWarning names the kernels it took if they are
    not the pin's.
    """
    if not _cpu_has_avx2_fma():
        return False
    chosen = "OPENBLAS_CORETYPE" in os.environ
    for name, value in BLAS_KERNEL_VARIABLES.items():
        os.environ.setdefault(name, value)
    if "numpy" not in sys.modules:
        return True
    if not chosen:
        _warn_of_kernels_taken()
    return False


def _warn_of_kernels_taken() -> None:
    """A RuntimeWarning when an OpenBLAS already loaded took other kernels than the pin's."""
    from threadpoolctl import threadpool_info

    pinned = BLAS_KERNEL_VARIABLES["OPENBLAS_CORETYPE"]
    taken = sorted({str(lib.get("architecture")) for lib in threadpool_info()
                    if lib.get("internal_api") == "openblas"} - {pinned})
    if taken:
        warnings.warn(f"numpy was imported before pipeline, and its OpenBLAS took its {', '.join(taken)} "
                      f"kernels: a seed's results may differ in the last bits from another CPU's "
                      f"(import pipeline first, or set OPENBLAS_CORETYPE={pinned})", RuntimeWarning, stacklevel=3)


def _cpu_has_avx2_fma() -> bool:
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return False
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    flags = set(line.split(":", 1)[1].split())
                    return {"avx2", "fma"} <= flags
    except OSError:
        pass
    return False
