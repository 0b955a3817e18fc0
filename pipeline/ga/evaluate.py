"""Fitness evaluation of a whole population, locally or on a Dask cluster.

The problem is a batch problem (pymoo style): `Evaluator.samples(zs, seed)`
takes the heightfields ``(P, ny, nx)`` of one generation and returns their
fitness on M paired photon batches ``(P, M)``.  Every individual sees the
same photons (photon ids ``0 .. photons-1`` of `seed`'s counter-based
stream), so splitting the population into chunks -- across processes
(`workers`) or Dask tasks -- cannot change any number.

A request can name counts already known (``known``: the GA's screening,
`pipeline.ga.screen`): the samples on the first photons of the same stream.
Only the photons after those are traced, and the known counts are added to
the batches that hold them, so the samples are the whole request's to the bit.
"""

from __future__ import annotations

import copy
import logging
import os

import numpy as np

log = logging.getLogger(__name__)


def evaluate_chunk(scene, x: np.ndarray, y: np.ndarray, zs: np.ndarray, photons: int,
                   seed: int, batches: int, first: int = 0) -> np.ndarray:
    """Detected photons per batch ``(p, M)`` int64 for heightfields ``zs`` ``(p, ny, nx)``
    (of photon ids ``first .. photons-1`` only, `trace_population`'s ``first_photon``)."""
    from pipeline.trace.kernel import trace_population

    result = trace_population(scene, x, y, zs, photons=photons, seed=seed, batches=batches,
                              first_photon=first)
    return np.asarray(result.detected_by_batch, dtype=np.int64)


def _set_threads(n: int) -> None:  # process-pool initializer
    import numba

    numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))


class Evaluator:
    """Base: fitness samples of a population on a fixed scene and grid.

    Parameters
    ----------
    scene : pipeline.trace.scene.Scene
    x : (nx,) float, mm
    y : (ny,) float, mm
    photons : int
        Photons per individual per generation (a call may ask for another count).
    batches : int
        M, the paired samples per individual (`photons` must split evenly).
    """

    def __init__(self, scene, x, y, photons: int, batches: int):
        if photons % batches:
            raise ValueError(f"expected photons divisible by batches, got {photons} and {batches}")
        self.scene = scene
        self.x = np.ascontiguousarray(x, dtype=np.float64)
        self.y = np.ascontiguousarray(y, dtype=np.float64)
        self.photons, self.batches = int(photons), int(batches)

    def detected(self, zs: np.ndarray, seed: int, photons: int, scene=None,
                 first: int = 0) -> np.ndarray:
        """Detected photons per batch ``(P, M)`` (`scene`: this one instead of the evaluator's).

        ``first``: leave out the photons a request for `first` photons traces
        (`known_batches` says where their counts belong).
        """
        raise NotImplementedError

    def on_grid(self, x, y) -> "Evaluator":
        """This evaluator on another grid: the same scene, photons, batches, workers or cluster.

        A shallow copy that shares the pool or client: close the original,
        not the copy.  The portfolio's final race traces a directed beam's
        candidates on the grid its result is written on (`Request.grid`).
        """
        twin = copy.copy(self)
        twin.x = np.ascontiguousarray(x, dtype=np.float64)
        twin.y = np.ascontiguousarray(y, dtype=np.float64)
        return twin

    def known_batches(self, first: int, photons: int) -> np.ndarray | None:
        """The batch of a `photons` request that holds each batch of a `first` request, ``(M,)``.

        Here a request's photons are ids ``0 .. photons-1``, batch j the j-th
        consecutive group; None when a group of `first` straddles two of
        `photons` (its counts cannot be placed, and the request is traced whole).
        """
        j = np.arange(self.batches)
        per_first, per_batch = first // self.batches, photons // self.batches
        lo, hi = (j * per_first) // per_batch, ((j + 1) * per_first - 1) // per_batch
        return lo if np.array_equal(lo, hi) else None

    def samples(self, zs: np.ndarray, seed: int, photons: int | None = None,
                guides: np.ndarray | None = None, known=None) -> np.ndarray:
        """Fitness per batch ``(P, M)``: detected / photons-per-batch.

        ``photons`` (default: the evaluator's) must split into the M batches.
        ``guides`` ``(P,)`` mm: each heightfield's light-guide bottom (`[ga] guide`);
        the heightfields with the same guide are traced together.
        ``known`` ``(first, samples)``: these heightfields' samples ``(P, M)`` of
        a request for the first `first` photons of `seed`; those photons are
        not traced again (the samples are the same to the bit).
        """
        zs = np.ascontiguousarray(zs, dtype=np.float64)
        expected = (self.y.size, self.x.size)
        if zs.ndim != 3 or zs.shape[1:] != expected:
            raise ValueError(f"expected zs of shape (P, {expected[0]}, {expected[1]}), got {zs.shape}")
        photons = self.photons if photons is None else int(photons)
        if photons % self.batches:
            raise ValueError(f"expected photons divisible by batches, got {photons} and {self.batches}")
        if zs.shape[0] == 0:
            return np.zeros((0, self.batches))
        if known is not None:
            if guides is not None:
                raise ValueError("expected no guides with known samples")
            det = self._with_known(zs, int(seed), photons, *known)
        elif guides is None:
            det = self.detected(zs, int(seed), photons)
        else:
            from pipeline.ga.guide import scene_with_guide

            guides = np.asarray(guides, dtype=np.float64)
            det = np.zeros((zs.shape[0], self.batches), dtype=np.int64)
            for b in np.unique(guides):
                rows = np.flatnonzero(guides == b)
                det[rows] = self.detected(zs[rows], int(seed), photons, scene_with_guide(self.scene, b))
        return det / (photons // self.batches)

    def _with_known(self, zs, seed: int, photons: int, first: int, samples) -> np.ndarray:
        """Detected ``(P, M)`` on `photons`, the counts of a `first` request given as its samples."""
        first = int(first)
        whole_batches = 0 < first < photons and first % self.batches == 0
        where = self.known_batches(first, photons) if whole_batches else None
        if where is None:
            return self.detected(zs, seed, photons)
        # samples are counts / (first // M): integers again, exactly, once rounded
        counts = np.rint(np.asarray(samples, dtype=np.float64) * (first // self.batches)).astype(np.int64)
        det = np.asarray(self.detected(zs, seed, photons, first=first), dtype=np.int64)
        np.add.at(det, (slice(None), where), counts)
        return det

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class LocalEvaluator(Evaluator):
    """In this process (``workers = 1``, numba uses every core) or a pool of processes."""

    def __init__(self, scene, x, y, photons: int, batches: int, workers: int = 1):
        super().__init__(scene, x, y, photons, batches)
        self.workers = int(workers)
        self._pool = None
        if self.workers > 1:
            import concurrent.futures
            import multiprocessing

            threads = max(1, (os.cpu_count() or 1) // self.workers)
            self._pool = concurrent.futures.ProcessPoolExecutor(
                self.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=_set_threads, initargs=(threads,))

    def detected(self, zs, seed, photons, scene=None, first=0):
        scene = self.scene if scene is None else scene
        if self._pool is None:
            return evaluate_chunk(scene, self.x, self.y, zs, photons, seed, self.batches, first)
        chunks = np.array_split(np.arange(zs.shape[0]), self.workers)
        futures = [self._pool.submit(evaluate_chunk, scene, self.x, self.y, zs[c],
                                     photons, seed, self.batches, first) for c in chunks if c.size]
        return np.concatenate([f.result() for f in futures])

    def close(self):
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


#: Seconds to wait for a Dask scheduler before giving up (a refused connection
#: is retried until then).
CONNECT_TIMEOUT_S = 10.0


class DaskEvaluator(Evaluator):
    """On an existing dask.distributed cluster at `address` (``tcp://HOST:PORT``).

    The population is cut into one chunk per worker thread; each chunk is a
    task calling `evaluate_chunk`, so the numbers equal a local run's.
    """

    def __init__(self, scene, x, y, photons: int, batches: int, address: str,
                 timeout: float | None = None):
        super().__init__(scene, x, y, photons, batches)
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - the dask extra is missing
            raise RuntimeError("--scheduler needs dask.distributed: pip install 'reflector-pipeline[dask]'") from exc
        self.client = Client(address, timeout=CONNECT_TIMEOUT_S if timeout is None else timeout)
        self._scene = self.client.scatter(scene, broadcast=True)

    def detected(self, zs, seed, photons, scene=None, first=0):
        threads = sum(self.client.nthreads().values()) or 1
        chunks = [c for c in np.array_split(np.arange(zs.shape[0]), threads) if c.size]
        sc = self._scene if scene is None else scene
        futures = [self.client.submit(evaluate_chunk, sc, self.x, self.y, zs[c],
                                      photons, seed, self.batches, first, pure=False)
                   for c in chunks]
        return np.concatenate(self.client.gather(futures))

    def close(self):
        self.client.close()


def make_evaluator(scene, x, y, photons: int, batches: int, workers: int = 1,
                   scheduler: str | None = None) -> Evaluator:
    """A `DaskEvaluator` when `scheduler` is given, else a `LocalEvaluator`."""
    if scheduler:
        return DaskEvaluator(scene, x, y, photons, batches, scheduler)
    return LocalEvaluator(scene, x, y, photons, batches, workers)
