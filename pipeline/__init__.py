"""pipeline: design, fabricate and verify photon-trap reflectors.

Stages are plain functions over plain data (see DESIGN.md): the design file
(`pipeline.design`), the two tracers (`pipeline.trace`), the optimiser
(`pipeline.ga`), the geometry stage (`pipeline.geometry`) and verification
(`pipeline.verify`). The CLI (`pipeline.cli`) only wires them to files.
"""

__version__ = "0.1.0"

# Before anything imports numpy: one BLAS thread, so that OpenBLAS's spinning
# workers leave the cores to the tracer, and one BLAS kernel on every x86-64 CPU
# with AVX2, so that a seed gives the same surface on any of them
# (pipeline/blas_threads.py says what each cost).
from pipeline.blas_threads import limit_blas_threads, pin_blas_kernels  # noqa: E402

limit_blas_threads()
pin_blas_kernels()
