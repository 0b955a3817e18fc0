"""Where the kernel's time per segment goes, on one core.

Runs the kernel's bounce loop (`trace_block`, single-threaded) on the
isotropic ARAPUCA cell three ways: with the heightfield search replaced by
one analytic plane z = 10 (the loop's own floor: sources, walls, window,
sensor, reflection), with a flat 64 x 64 heightfield at z = 10, and with a
64 x 64 random smooth surface; prints ns per segment and the search's
average cells and blocks visited per segment.

    NUMBA_NUM_THREADS=1 python benchmarks/kernel_floor.py
"""

from __future__ import annotations

import inspect
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from helpers import arapuca_scene, random_smooth  # noqa: E402

import pipeline.trace.kernel as K  # noqa: E402
from pipeline.surface_io import Heightfield  # noqa: E402

FLAGS = dict(error_model="numpy", fastmath={"nsz", "arcp", "contract", "afn"})


def variant(edit) -> object:
    """trace_block compiled from its own source with `edit` applied."""
    src = inspect.getsource(K.trace_block.py_func)
    src = edit(src[src.index("def trace_block"):])
    ns = dict(K.__dict__)
    exec(src, ns)
    return njit(**FLAGS)(ns["trace_block"])


def analytic_plane(src: str) -> str:
    return src.replace("            if slab and t0 <= t1:\n",
                       "            if dz > 0.0 and (10.0 - oz) / dz < t_plane:\n"
                       "                t_hit = (10.0 - oz) / dz\n"
                       "                tri = 0\n"
                       "            if False:\n")


def counting(src: str) -> str:
    src = src.replace("outcome, reflections, segments, path):", "outcome, reflections, segments, path, cnt):")
    src = src.replace("                    tn = min(tbx, tby, t1)\n",
                      "                    tn = min(tbx, tby, t1)\n                    cnt[0] += 1\n")
    return src.replace("                            fn = min(tx, ty, tn)\n",
                       "                            fn = min(tx, ty, tn)\n                            cnt[1] += 1\n")


def _arrays(n):
    return np.empty(n, np.int16), np.empty(n, np.int32), np.empty(n, np.int32)


def ns_per_segment(fn, scene, hf, n: int) -> float:
    """Best of 3 single-threaded runs of n photons, after a warm-up."""
    prep = K.prepare(hf)
    key = np.uint64(K.stream_key(1))
    out, ref, seg = _arrays(n)
    fn(scene.params, *prep, key, 0, 100, out[:100], ref[:100], seg[:100], np.empty((0, 3)))
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        fn(scene.params, *prep, key, 0, n, out, ref, seg, np.empty((0, 3)))
        best = min(best, time.perf_counter() - t0)
    return best / seg.sum() * 1e9


def visits_per_segment(fn, scene, hf, n: int) -> np.ndarray:
    """(blocks, cells) the search visits per segment."""
    out, ref, seg = _arrays(n)
    cnt = np.zeros(2, np.int64)
    fn(scene.params, *K.prepare(hf), np.uint64(K.stream_key(1)), 0, n, out, ref, seg,
       np.empty((0, 3)), cnt)
    return cnt / seg.sum()


def main() -> None:
    scene = arapuca_scene("isotropic")
    flat = Heightfield.flat(100.0, 80.0, 10.0, 64, 64)
    rough = random_smooth(3)
    n = 100_000
    plane, count = variant(analytic_plane), variant(counting)
    print(f"{'reflector':28s} {'ns/segment':>10s} {'blocks/seg':>10s} {'cells/seg':>9s}")
    print(f"{'analytic plane (no search)':28s} {ns_per_segment(plane, scene, flat, n):10.1f}")
    for name, hf in (("flat heightfield 64x64", flat), ("random smooth 64x64", rough)):
        blocks, cells = visits_per_segment(count, scene, hf, 20_000)
        print(f"{name:28s} {ns_per_segment(K.trace_block, scene, hf, n):10.1f} "
              f"{blocks:10.2f} {cells:9.2f}")


if __name__ == "__main__":
    main()
