"""The optimiser computes the same bits whichever SIMD loops NumPy chose for this CPU.

NumPy picks its exp, log, tan and power loops by the CPU when it loads: its
own AVX-512 versions on a CPU with AVX-512, the C library's elsewhere, and the
two differ in the last bit (`pipeline/libm.py`).  `NPY_DISABLE_CPU_FEATURES`
makes this machine's NumPy take the loops of a CPU without AVX-512, so one
machine runs both: the optimiser's steps that met those loops, computed in
fresh interpreters once with each, must give the same bits.  Where NumPy has
no AVX-512 loops to turn off (a CPU without AVX-512), there is nothing to
compare and that test skips.  (A short `pipeline check` run is no test of
this: its few generations gave the same bits with NumPy's loops too.)
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline import libm

ROOT = Path(__file__).resolve().parents[1]

#: Prints a hash of each of the optimiser's steps that met NumPy's CPU-chosen loops before
#: `pipeline.libm` (and of its other steps), and the NumPy dispatch targets that were on.
BLOCKS = """
import hashlib, json
import numpy as np
try:
    from numpy._core._multiarray_umath import __cpu_features__
except ImportError:  # NumPy 1.x
    from numpy.core._multiarray_umath import __cpu_features__
from pipeline.design import design_from_dict, load_design
from pipeline.ga.cma_search import CMASearch
from pipeline.ga.fabrication import FabricationLimits
from pipeline.ga.mutation import per_gene_size
from pipeline.ga.portfolio import Portfolio
from pipeline.ga.radial import radial_basis, wall_sensors

def h(a):
    return hashlib.sha256(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes()).hexdigest()

out = {}
# a faint isotropic cell with a window sensor (tests/test_funnel.py's): screen and plane
# scan told alike, then the funnel scan's heights (tan, the soft maximum's cube)
cell = design_from_dict({
    "name": "faint", "box": {"width": 90.0, "depth": 88.0, "height": 20.0},
    "sensor": {"face": "window", "center": [6.0, 45.0], "size": [4.7, 4.7]},
    "source": {"kind": "isotropic"},
    "optics": {"max_reflections": 50, "reflectivity": {"reflector": 0.999, "walls": 0.96, "window": 0.91}}})
x, y = np.linspace(0, 90.0, 64), np.linspace(0, 88.0, 64)
opt = Portfolio(cell, x, y, np.random.default_rng(1))
for phase in ("screen", "planes", "planes"):
    req = opt.ask()
    opt.tell(np.full((len(req.heights), opt.batches), 0.02))
out["funnel scan"] = h(opt.ask().heights)
# CMA-ES on a quadratic: its weights (log) and step sizes (exp) over 30 generations
for n in (6, 16, 36):
    es, rng, sigmas = CMASearch(np.zeros(n), 0.3), np.random.default_rng(n), []
    for g in range(30):
        X = es.ask(rng)
        es.tell(X, -np.sum(X * X, axis=1))
        sigmas.append(es.sigma)
    out[f"cma-es {n} genes"] = h(np.concatenate([es.weights, sigmas, es.mean]))
# a wall sensor: the radial profile's basis (cube) and the skirts (tan)
wall = load_design("designs/arapuca-parallel.toml")
xw, yw = np.linspace(0, wall.box.width, 128), np.linspace(0, wall.box.depth, 103)
out["radial basis"] = h(radial_basis(wall, wall_sensors(wall)[0], xw, yw))
out["fabrication floor"] = h(FabricationLimits.from_design(wall, xw, yw).lower)
# the screen's paraboloids and wedges (geomspace), here and in zoo seed 15's tall
# perfect-mirror parallel-wall-3, whose first screened heights changed bits
tall = design_from_dict({
    "name": "tall", "box": {"width": 81.98446933193634, "depth": 43.91928252598525,
                            "height": 63.8369151360434},
    "sensor": {"face": "y0", "center": [38.442818813009524, 59.10843421950757],
               "size": [9.237706770333297, 9.237706770333297]},
    "source": {"kind": "parallel"},
    "optics": {"max_reflections": 50, "reflectivity": {"reflector": 1.0, "walls": 1.0, "window": 1.0}}})
for name, d, xs, ys in (("screen", wall, xw, yw),
                        ("screen, tall box", tall, np.linspace(0, tall.box.width, 128),
                         np.linspace(0, tall.box.depth, 69))):
    out[name] = h(Portfolio(d, xs, ys, np.random.default_rng(1)).ask().heights)
# the paper's GA: mutation sizes falling with the frequency (power)
out["mutation sizes"] = h(per_gene_size(0.7, np.arange(15), 1.3))
out["cpu_features_on"] = sorted(k for k, v in __cpu_features__.items() if v)
print(json.dumps(out))
"""


def _avx512_targets() -> list[str]:
    """NumPy's AVX-512 dispatch targets that this CPU runs (empty: none)."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:  # NumPy 1.x
        from numpy.core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    return [t for t in __cpu_dispatch__
            if (t.startswith("AVX512") or t == "X86_V4") and __cpu_features__.get(t)]


def _blocks(disable: list[str] | None = None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "NPY_DISABLE_CPU_FEATURES"}
    if disable:
        env["NPY_DISABLE_CPU_FEATURES"] = " ".join(disable)
    out = subprocess.run([sys.executable, "-c", BLOCKS], capture_output=True, text=True, env=env, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.splitlines()[-1])


def test_libm_power_is_the_c_library_s_pow_with_numpy_s_exact_shortcuts():
    x = np.random.default_rng(3).uniform(0.0, 4.0, 5000)
    for e in (3.0, 1.5, 0.7, -2.5):
        assert np.array_equal(libm.power(x, e), [math.pow(v, e) for v in x])
    # NumPy's shortcuts are exact operations, the same on every CPU; libm keeps them
    assert np.array_equal(libm.power(x, 2), x * x)
    assert np.array_equal(libm.power(x, 0.5), np.sqrt(x))
    assert np.array_equal(libm.power(x, 1), x)
    assert np.array_equal(libm.power(x, -1), 1.0 / x)
    assert np.array_equal(libm.power(x, 0), np.ones_like(x))
    e = np.arange(x.size) % 5 - 1.5
    assert np.array_equal(libm.power(x, e), [math.pow(a, b) for a, b in zip(x, e)])
    assert np.array_equal(libm.power(0.5, np.arange(6)), 0.5 ** np.arange(6.0))
    grid = x.reshape(50, 100)
    assert libm.power(grid, 3.0).shape == (50, 100)


def test_libm_log_is_the_c_library_s_log():
    x = np.random.default_rng(4).uniform(1e-6, 50.0, 5000)
    assert np.array_equal(libm.log(x), [math.log(v) for v in x])
    assert np.array_equal(libm.log(np.arange(1, 8)), [math.log(v) for v in range(1, 8)])


def test_the_optimiser_s_steps_are_the_same_with_or_without_numpy_s_avx512_loops():
    # Before pipeline.libm the funnel scan, CMA-ES's steps, the radial basis, the
    # screen's paraboloids (geomspace) and the mutation sizes all changed bits here
    # (an AVX-512 machine) when NumPy's AVX-512 loops were switched off: what sent
    # 12 of 32 zoo designs down other paths.
    targets = _avx512_targets()
    if not targets:
        pytest.skip("NumPy runs no AVX-512 loops on this CPU: nothing to compare against")
    with_avx512, without = _blocks(), _blocks(disable=targets)
    assert set(targets) <= set(with_avx512.pop("cpu_features_on"))
    assert not set(targets) & set(without.pop("cpu_features_on"))     # the switch took
    assert len(with_avx512) == 9
    assert {k for k in with_avx512 if with_avx512[k] != without[k]} == set()
