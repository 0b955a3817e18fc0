"""Powers, logarithms and geometric ranges with the same bits on every x86-64 CPU: the C library's.

NumPy chooses its loops for exp, log, tan, power and the like (and so for
`geomspace`) when it loads, by the CPU: with AVX-512 it runs its own SIMD
versions, without it the C library's.  The two differ in the last bit, and
the optimiser amplifies one bit into another path: of the 32 designs of zoo
seed 15, 12 ended on other surfaces on an AVX-512 machine than on an AVX2
one (docs/optimizer.md, "Seeds and reproducibility").  These loops are numba
without fastmath, so they call the C library's `pow` and `log`, as `math`
does and as NumPy does on a CPU without AVX-512: the optimiser's arithmetic,
and so its result, is then the same on either.  Scalars go through `math`
directly.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


def power(base, exponent) -> np.ndarray:
    """``base ** exponent`` elementwise, as NumPy computes it without AVX-512.

    A number as `exponent` takes NumPy's exact shortcuts for -1, 0, 0.5, 1
    and 2 (reciprocal, one, sqrt, copy, square); anything else is the C
    library's `pow`, element by element.
    """
    if np.ndim(exponent) == 0:
        e = float(exponent)
        a = np.asarray(base, dtype=np.float64)
        if e in _SHORTCUTS:
            return _SHORTCUTS[e](a)
        return _pow_scalar(np.ascontiguousarray(a).ravel(), e).reshape(a.shape)
    a, b = np.broadcast_arrays(np.asarray(base, dtype=np.float64), np.asarray(exponent, dtype=np.float64))
    return _pow_array(np.ascontiguousarray(a).ravel(), np.ascontiguousarray(b).ravel()).reshape(a.shape)


def log(values) -> np.ndarray:
    """The natural logarithm elementwise, the C library's `log`."""
    a = np.asarray(values, dtype=np.float64)
    return _log(np.ascontiguousarray(a).ravel()).reshape(a.shape)


def geomspace(start: float, stop: float, num: int) -> np.ndarray:
    """`numpy.geomspace` of two positive numbers, its logarithms and powers the C library's."""
    start, stop = float(start), float(stop)
    if not (start > 0.0 and stop > 0.0):
        raise ValueError(f"expected positive start and stop, got {start} and {stop}")
    out = power(10.0, np.linspace(math.log10(start), math.log10(stop), int(num)))
    if out.size:             # NumPy's endpoints are the arguments themselves
        out[0] = start
    if out.size > 1:
        out[-1] = stop
    return out


_SHORTCUTS = {
    -1.0: lambda a: 1.0 / a,
    0.0: lambda a: np.ones_like(a),
    0.5: np.sqrt,
    1.0: lambda a: a.copy(),
    2.0: np.square,
}


@njit(cache=True)
def _pow_scalar(a, e):
    out = np.empty_like(a)
    for i in range(a.size):
        out[i] = math.pow(a[i], e)
    return out


@njit(cache=True)
def _pow_array(a, b):
    out = np.empty_like(a)
    for i in range(a.size):
        out[i] = math.pow(a[i], b[i])
    return out


@njit(cache=True)
def _log(a):
    out = np.empty_like(a)
    for i in range(a.size):
        out[i] = math.log(a[i])
    return out
