"""One BLAS thread and one BLAS kernel in every pipeline process, unless the user asked otherwise.

Each case runs in a fresh interpreter: the limit and the kernel are set when
`pipeline` is imported, and a BLAS library reads its variables when it loads.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from pipeline.blas_threads import BLAS_KERNEL_VARIABLES, BLAS_THREAD_VARIABLES, _cpu_has_avx2_fma

#: Prints the thread count of every BLAS library loaded, after `imports`.
PROBE = """
{imports}
from threadpoolctl import threadpool_info
print(json.dumps([lib[{key!r}] for lib in threadpool_info() if lib["user_api"] == "blas"]))
"""


#: What else sets OpenBLAS's threads when nothing of ours does (a CI may set OMP_NUM_THREADS).
OTHER_THREAD_VARIABLES = ("GOTO_NUM_THREADS", "OMP_NUM_THREADS")


def blas_threads(imports: str, key: str = "num_threads", **env: str) -> list:
    dropped = BLAS_THREAD_VARIABLES + OTHER_THREAD_VARIABLES + tuple(BLAS_KERNEL_VARIABLES)
    clean = {k: v for k, v in os.environ.items() if k not in dropped}
    code = PROBE.format(imports="import json\n" + imports, key=key)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**clean, **env})
    return json.loads(out.stdout)


def test_numpy_imported_after_pipeline_has_one_blas_thread():
    threads = blas_threads("import pipeline\nimport numpy")
    assert threads and set(threads) == {1}


def test_numpy_imported_before_pipeline_is_limited_too():
    threads = blas_threads("import numpy\nimport pipeline")
    assert threads and set(threads) == {1}


def test_scipy_s_own_blas_loaded_later_has_one_thread():
    threads = blas_threads("import pipeline\nimport numpy\nimport scipy.linalg")
    assert threads and set(threads) == {1}


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one CPU: BLAS has one thread anyway")
def test_blas_left_as_it_is_without_pipeline():
    # what the limit changes: on this machine numpy's BLAS has more than one thread by itself
    assert max(blas_threads("import numpy")) > 1


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one CPU: BLAS has one thread anyway")
def test_the_user_s_own_setting_wins():
    assert set(blas_threads("import pipeline\nimport numpy", OPENBLAS_NUM_THREADS="2")) == {2}


def blas_kernels(imports: str, **env: str) -> list[str]:
    """The kernel family (threadpoolctl's `architecture`) of every OpenBLAS loaded."""
    return blas_threads(imports, key="architecture", **env)


avx2 = pytest.mark.skipif(not _cpu_has_avx2_fma(), reason="not an x86-64 CPU with AVX2 and FMA: no pin")


@avx2
def test_every_openblas_takes_the_avx2_kernels_numpy_s_and_scipy_s():
    # an AVX-512 CPU would get other kernels, whose products and eigenvectors differ in
    # the last bits (blas_threads.py); the pin gives every AVX2 CPU the same ones
    kernels = blas_kernels("import pipeline\nimport numpy\nimport scipy.linalg")
    assert len(kernels) == 2 and set(kernels) == {"Haswell"}


@avx2
def test_the_user_s_own_kernel_wins():
    kernels = blas_kernels("import pipeline\nimport numpy", OPENBLAS_CORETYPE="Sandybridge")
    assert kernels and set(kernels) == {"Sandybridge"}


@avx2
def test_the_kernels_are_asked_for_by_name_for_every_library_and_child():
    # OpenBLAS takes Haswell's kernels by itself on some AVX2 CPUs: the variables are the pin
    dropped = tuple(BLAS_KERNEL_VARIABLES)
    clean = {k: v for k, v in os.environ.items() if k not in dropped}
    code = "import json, os, pipeline\nprint(json.dumps({k: os.environ.get(k) for k in %r}))" % (dropped,)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=clean)
    assert json.loads(out.stdout) == BLAS_KERNEL_VARIABLES


def import_warnings(imports: str, **env: str) -> str:
    """stderr of a fresh interpreter that runs `imports` with no BLAS variable of ours set."""
    dropped = tuple(BLAS_KERNEL_VARIABLES)
    clean = {k: v for k, v in os.environ.items() if k not in dropped}
    out = subprocess.run([sys.executable, "-c", imports], capture_output=True, text=True, check=True,
                         env={**clean, **env})
    return out.stderr


@avx2
def test_numpy_imported_first_with_other_kernels_says_so():
    taken = set(blas_kernels("import numpy"))
    if taken == {BLAS_KERNEL_VARIABLES["OPENBLAS_CORETYPE"]}:
        pytest.skip(f"OpenBLAS takes {taken} by itself on this CPU: nothing to warn of")
    stderr = import_warnings("import numpy\nimport pipeline")
    assert "RuntimeWarning" in stderr and "OPENBLAS_CORETYPE=Haswell" in stderr
    assert all(kernel in stderr for kernel in taken)


@avx2
def test_no_warning_when_pinned_in_time_or_chosen_by_the_user():
    assert "RuntimeWarning" not in import_warnings("import pipeline\nimport numpy")
    assert "RuntimeWarning" not in import_warnings("import numpy\nimport pipeline", OPENBLAS_CORETYPE="Sandybridge")
