"""One BLAS thread in every pipeline process, unless the user asked for more.

Each case runs in a fresh interpreter: the limit is set when `pipeline` is
imported, and a BLAS library reads its variables when it loads.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from pipeline.blas_threads import BLAS_THREAD_VARIABLES

#: Prints the thread count of every BLAS library loaded, after `imports`.
PROBE = """
{imports}
from threadpoolctl import threadpool_info
print(json.dumps([lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]))
"""


#: What else sets OpenBLAS's threads when nothing of ours does (a CI may set OMP_NUM_THREADS).
OTHER_THREAD_VARIABLES = ("GOTO_NUM_THREADS", "OMP_NUM_THREADS")


def blas_threads(imports: str, **env: str) -> list[int]:
    dropped = BLAS_THREAD_VARIABLES + OTHER_THREAD_VARIABLES
    clean = {k: v for k, v in os.environ.items() if k not in dropped}
    code = PROBE.format(imports="import json\n" + imports)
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
