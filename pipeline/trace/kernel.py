"""Tracer 1: the fast heightfield kernel (numba).

The reflector is a heightfield on an `nx x ny` rectilinear node grid (any
spacing).  Each cell ``[x[i], x[i+1]] x [y[j], y[j+1]]`` is two triangles
split along the diagonal from ``(x[i], y[j])`` to ``(x[i+1], y[j+1])``:

- triangle 0: (i, j), (i+1, j), (i+1, j+1)  -- the half where v <= u
- triangle 1: (i, j), (i+1, j+1), (i, j+1)  -- the half where v >= u

with (u, v) the cell-local coordinates in [0, 1].  Each triangle is stored
as its plane ``z = a x + b y + c``, so a ray/triangle test is one division
and a half-plane test; it is exact for the triangulated surface.

A ray only visits the cells its xy-projection crosses, and only during the
part of the ray inside the heightfield's z-slab ``[min z, max z]``: a 2-D
DDA walks 8 x 8-cell blocks, skipping those whose height range the ray's
z-range misses, and inside a block a second DDA walks the cells, testing
triangles only where the ray's z-range meets the cell's.  The window and the
four walls are analytic planes.  The per-surface arrays come from
`pipeline.trace.grid`.  Photons are independent
(numba ``prange``); each draws from the counter-based stream of
`pipeline.trace.sources`, so results do not depend on the thread count.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit, prange

from pipeline.surface_io import Heightfield
from pipeline.trace.grid import (
    BLOCK_CELLS, PlaneScratch, block_bounds, grid_arrays, heightfield_planes, prepare,
)
from pipeline.trace.batches import batch_ranges
from pipeline.trace.interaction import (
    ALIVE, DETECTED, ESCAPED_GAP, face_has_sensor, interact, is_dichroic_window, physics, plane_normal,
    region_planes, sensor_at, window_transmission,
)
from pipeline.trace.result import TraceResult, Tally
from pipeline.trace.scene import (
    GUIDE_BOTTOM, GUIDE_TOP, HIGH, LOW, P_DEPTH, P_G_BOTTOM, P_G_TOP, P_GUIDE, P_WIDTH,
    REFLECTOR, WINDOW, X0, X1, Y0, Y1, Scene,
)
from pipeline.trace.sources import start_photon, stream_key

#: A hit closer than this (mm along the unit ray) is the surface the photon
#: starts on, not a new hit.
T_MIN = 1e-9
#: Slack (mm) on the cell t-range and on the heightfield's z-slab, so that a
#: ray grazing a cell boundary still finds its triangle.
T_SLACK = 1e-9
INF = np.inf


@njit(cache=True, inline="always")
def _nearest_plane(width, depth, ox, oy, oz, dx, dy, dz, z_below, s_below, z_above, s_above):
    """Nearest analytic plane along the ray: the walls and the horizontal planes
    bounding the photon's region (window, guide faces): (t, surface id).

    Selects rather than branches: the signs of a photon's direction are
    random, and mispredicted branches cost more than the arithmetic.
    """
    # z_above = inf when nothing bounds the region from above (the reflector's region)
    down = dz < 0.0
    tz = ((z_below if down else z_above) - oz) / dz if dz != 0.0 else INF
    sz = s_below if down else s_above
    tx = ((width if dx > 0.0 else 0.0) - ox) / dx if dx != 0.0 else INF
    ty = ((depth if dy > 0.0 else 0.0) - oy) / dy if dy != 0.0 else INF
    sx = X1 if dx > 0.0 else X0
    sy = Y1 if dy > 0.0 else Y0
    t, s = (tz, sz) if tz <= tx else (tx, sx)
    if ty < t:
        t, s = ty, sy
    return t, (s if t < INF else -1)


@njit(cache=True, error_model="numpy", fastmath={"nsz", "arcp", "contract", "afn"})
def trace_block(params, xs, ys, lx, ly, wx, wy, bwx, bwy, planes, cmin, cmax, bmin, bmax,
                zlo, zhi, key, first, count, outcome, reflections, segments, path):
    """Trace photons first .. first+count-1 through one heightfield trap.

    The whole bounce loop, heightfield search included, is written out in
    this one function on purpose: numba reference-counts (atomically) every
    array passed to a call, inlined or not, and per segment that cost more
    than the tracing.  Scalar-only helpers are fine, and so is the shared
    physics, `pipeline.trace.interaction.interact` (inlined; scalars and the
    tuple `physics(params)`).  This loop finds where each segment ends;
    `interact` decides what happens there.

    The heightfield search walks the ray's xy-projection over BLOCK_CELLS-wide
    blocks first and descends into a block's cells only when the ray's
    z-range there overlaps the block's heights.

    Parameters
    ----------
    params : (N_PARAMS,) float
        `Scene.params`.
    xs, ys : (nx,), (ny,) float
        Grid nodes, mm.
    lx, ly : int arrays
        `cell_lookup(xs)`, `cell_lookup(ys)`.
    wx, wy : (nx-1,), (ny-1,) float
        Cell widths.
    bwx, bwy : (nbx,), (nby,) float
        Block widths, `block_widths(xs)`, `block_widths(ys)`.
    planes, cmin, cmax :
        From `heightfield_planes`.
    bmin, bmax : (nby, nbx) float
        From `block_bounds`.
    zlo, zhi : float
        The heightfield's min and max height.
    outcome, reflections, segments : (count,) int arrays
        Filled with each photon's fate code (`pipeline.trace.interaction`:
        DETECTED + k for sensor k), reflections made before its end, and
        straight segments traced.
    path : (m, 3) float
        With m > 0 (and count == 1): filled with the start point and up to
        m - 1 interaction points.  Pass an empty (0, 3) array otherwise.

    Returns
    -------
    int
        Points recorded into `path` for the last photon.
    """
    # a private copy: the lookups that take the vector then count references on
    # it alone, not on one array both threads share
    params = params.copy()
    phys = physics(params)
    width, depth = params[P_WIDTH], params[P_DEPTH]
    has_guide = params[P_GUIDE] > 0.0
    g_bottom, g_top = params[P_G_BOTTOM], params[P_G_TOP]
    top_region = HIGH if has_guide else LOW
    nx1 = xs.size - 1
    ny1 = ys.size - 1
    nbx = bwx.size
    nby = bwy.size
    x_first, y_first = xs[0], ys[0]
    x_scale = lx.size / (xs[nx1] - xs[0])
    y_scale = ly.size / (ys[ny1] - ys[0])
    n_path = path.shape[0]
    rec = 0
    for q in range(count):
        photon = first + q
        ox, oy, oz, dx, dy, dz, region = start_photon(params, key, photon)
        rec = 0
        if n_path > 0:
            path[0, 0], path[0, 1], path[0, 2] = ox, oy, oz
            rec = 1
        nref = 0
        nseg = 0
        nsens = 0
        skip = -1
        fate = ESCAPED_GAP
        while True:
            nseg += 1
            z_below, s_below, z_above, s_above = region_planes(has_guide, g_bottom, g_top, region)
            t_plane, s = _nearest_plane(width, depth, ox, oy, oz, dx, dy, dz,
                                        z_below, s_below, z_above, s_above)
            # Reciprocal direction, once per segment: the walk multiplies
            # (inf on a zero component, error_model numpy; guarded below).
            idx = 1.0 / dx
            idy = 1.0 / dy
            adx = abs(idx)
            ady = abs(idy)
            step_i = 1 if dx > 0.0 else -1
            step_j = 1 if dy > 0.0 else -1

            # ---- heightfield: nearest triangle hit before t_plane ----------
            tri = -1
            t_hit = INF
            # Clip the ray to the heightfield's z-slab (only the top region
            # reaches the reflector: it lies above the guide).
            t0 = T_MIN
            t1 = t_plane
            slab = region == top_region
            if slab and dz != 0.0:
                idz = 1.0 / dz
                ta = (zlo - T_SLACK - oz) * idz
                tb = (zhi + T_SLACK - oz) * idz
                t0 = max(t0, min(ta, tb))
                t1 = min(t1, max(ta, tb))
            elif slab and (oz < zlo - T_SLACK or oz > zhi + T_SLACK):
                slab = False
            if slab and t0 <= t1:
                # The entry block, from the entry cell (bucket-table lookup).
                px = ox + t0 * dx
                py = oy + t0 * dy
                b = int((px - x_first) * x_scale)
                i = 0 if b < 0 else (nx1 - 1 if b >= lx.size else lx[b])
                while i < nx1 - 1 and xs[i + 1] <= px:
                    i += 1
                b = int((py - y_first) * y_scale)
                j = 0 if b < 0 else (ny1 - 1 if b >= ly.size else ly[b])
                while j < ny1 - 1 and ys[j + 1] <= py:
                    j += 1
                bi = i // BLOCK_CELLS
                bj = j // BLOCK_CELLS
                # Coarse 2-D DDA: tbx, tby are where the ray leaves the block
                # column / row.
                if dx > 0.0:
                    tbx = (xs[min((bi + 1) * BLOCK_CELLS, nx1)] - ox) * idx
                elif dx < 0.0:
                    tbx = (xs[bi * BLOCK_CELLS] - ox) * idx
                else:
                    tbx = INF
                if dy > 0.0:
                    tby = (ys[min((bj + 1) * BLOCK_CELLS, ny1)] - oy) * idy
                elif dy < 0.0:
                    tby = (ys[bj * BLOCK_CELLS] - oy) * idy
                else:
                    tby = INF
                tc = t0
                entry_block = True
                while True:
                    tn = min(tbx, tby, t1)
                    za = oz + dz * tc
                    zb = oz + dz * tn
                    if (max(za, zb) + T_SLACK >= bmin[bj, bi]
                            and min(za, zb) - T_SLACK <= bmax[bj, bi]):
                        i_lo = bi * BLOCK_CELLS
                        i_hi = min(i_lo + BLOCK_CELLS, nx1) - 1
                        j_lo = bj * BLOCK_CELLS
                        j_hi = min(j_lo + BLOCK_CELLS, ny1) - 1
                        if not entry_block:
                            # Entry cell of this block: the point at tc, clamped
                            # into the block (it lies on the block's edge).
                            px = ox + tc * dx
                            py = oy + tc * dy
                            b = int((px - x_first) * x_scale)
                            i = 0 if b < 0 else (nx1 - 1 if b >= lx.size else lx[b])
                            while i < nx1 - 1 and xs[i + 1] <= px:
                                i += 1
                            b = int((py - y_first) * y_scale)
                            j = 0 if b < 0 else (ny1 - 1 if b >= ly.size else ly[b])
                            while j < ny1 - 1 and ys[j + 1] <= py:
                                j += 1
                            i = min(max(i, i_lo), i_hi)
                            j = min(max(j, j_lo), j_hi)
                        # Fine DDA over the block's cells during [tc, tn].
                        if dx > 0.0:
                            tx = (xs[i + 1] - ox) * idx
                        elif dx < 0.0:
                            tx = (xs[i] - ox) * idx
                        else:
                            tx = INF
                        if dy > 0.0:
                            ty = (ys[j + 1] - oy) * idy
                        elif dy < 0.0:
                            ty = (ys[j] - oy) * idy
                        else:
                            ty = INF
                        fc = tc
                        while True:
                            fn = min(tx, ty, tn)
                            za = oz + dz * fc
                            zb = oz + dz * fn
                            if (max(za, zb) + T_SLACK >= cmin[j, i]
                                    and min(za, zb) - T_SLACK <= cmax[j, i]):
                                base = 2 * (j * nx1 + i)
                                for k in range(2):
                                    if base + k == skip:
                                        continue  # a plane meets a ray leaving it only at its start
                                    a_ = planes[j, i, k, 0]
                                    b_ = planes[j, i, k, 1]
                                    denom = dz - a_ * dx - b_ * dy
                                    if denom == 0.0:
                                        continue
                                    t = (a_ * ox + b_ * oy + planes[j, i, k, 2] - oz) / denom
                                    if t < T_MIN or t < fc - T_SLACK or t > fn + T_SLACK or t >= t_hit:
                                        continue
                                    # Side of the diagonal (x[i], y[j]) -> (x[i+1], y[j+1]):
                                    # >= 0 is triangle 0 (v <= u), <= 0 triangle 1.
                                    side = ((ox + t * dx - xs[i]) * wy[j]
                                            - (oy + t * dy - ys[j]) * wx[i])
                                    tol = 1e-9 * wx[i] * wy[j]
                                    if (side >= -tol) if k == 0 else (side <= tol):
                                        t_hit = t
                                        tri = base + k
                                if tri >= 0:
                                    break
                            if fn >= tn:
                                break
                            if tx <= ty:
                                i += step_i
                                if i < i_lo or i > i_hi:
                                    break
                                tx += wx[i] * adx
                            else:
                                j += step_j
                                if j < j_lo or j > j_hi:
                                    break
                                ty += wy[j] * ady
                            fc = fn
                        if tri >= 0:
                            break
                    if tn >= t1:
                        break
                    if tbx <= tby:
                        bi += step_i
                        if bi < 0 or bi >= nbx:
                            break
                        tbx += bwx[bi] * adx
                    else:
                        bj += step_j
                        if bj < 0 or bj >= nby:
                            break
                        tby += bwy[bj] * ady
                    tc = tn
                    entry_block = False
            # ---- end of the heightfield search -----------------------------

            if tri >= 0:
                t = t_hit
                s = REFLECTOR
            else:
                t = t_plane
            hx = ox + t * dx
            hy = oy + t * dy
            hz = oz + t * dz
            # Snap onto the analytic plane hit; the normal faces the photon.
            if s == REFLECTOR:
                cell = tri // 2
                k = tri - 2 * cell
                j = cell // nx1
                i = cell - j * nx1
                inv = planes[j, i, k, 3]
                # unit normal (a, b, -1) / |.|, facing down into the box
                nx_, ny_, nz_ = planes[j, i, k, 0] * inv, planes[j, i, k, 1] * inv, -inv
            else:
                if s == WINDOW:
                    hz = 0.0
                elif s == X0:
                    hx = 0.0
                elif s == X1:
                    hx = width
                elif s == Y0:
                    hy = 0.0
                elif s == Y1:
                    hy = depth
                elif s == GUIDE_BOTTOM:
                    hz = g_bottom
                elif s == GUIDE_TOP:
                    hz = g_top
                nx_, ny_, nz_ = plane_normal(s, dz)
            sensor, eff, refl = -1, 0.0, 0.0
            if face_has_sensor(phys, s):
                sensor, eff, refl = sensor_at(params, s, hx, hy, hz)
            t_window = 0.0
            if is_dichroic_window(phys, s):
                t_window = window_transmission(params, dx, dy, dz, nx_, ny_, nz_)
            fate, dx, dy, dz, region, nref, nsens = interact(
                phys, key, photon, s, sensor, eff, refl, t_window, region, hz, t, dx, dy, dz,
                nx_, ny_, nz_, nref, nseg, nsens)
            if rec < n_path and s >= 0 and fate != ESCAPED_GAP:
                path[rec, 0], path[rec, 1], path[rec, 2] = hx, hy, hz
                rec += 1
            if fate != ALIVE:
                break
            ox, oy, oz = hx, hy, hz
            skip = tri  # -1 unless the reflector: a plane meets a ray leaving it only at its start
        outcome[q] = fate
        reflections[q] = nref
        segments[q] = nseg
    return rec


#: Photons per block of the parallel loops: big enough that per-call array
#: reference counts vanish, small enough to balance two cores.
PHOTONS_PER_TASK = 64
#: Photons per call of the compiled loop: their per-photon arrays (10 bytes
#: each) are tallied and dropped before the next batch, so memory stays flat
#: whatever the photon count.
BATCH = 1 << 20


@njit(cache=True, parallel=True)
def _trace_many(params, xs, ys, lx, ly, wx, wy, bwx, bwy, planes, cmin, cmax, bmin, bmax,
                zlo, zhi, key, first, n):
    outcome = np.empty(n, dtype=np.int16)
    nref = np.empty(n, dtype=np.int32)
    nseg = np.empty(n, dtype=np.int32)
    no_path = np.empty((0, 3))
    n_blocks = (n + PHOTONS_PER_TASK - 1) // PHOTONS_PER_TASK
    for blk in prange(n_blocks):
        lo = blk * PHOTONS_PER_TASK
        hi = min(n, lo + PHOTONS_PER_TASK)
        trace_block(params, xs, ys, lx, ly, wx, wy, bwx, bwy, planes, cmin, cmax, bmin, bmax,
                    zlo, zhi, key, first + lo, hi - lo, outcome[lo:hi], nref[lo:hi], nseg[lo:hi], no_path)
    return outcome, nref, nseg


@njit(cache=True, parallel=True)
def _trace_population(params, xs, ys, lx, ly, wx, wy, bwx, bwy, planes, cmin, cmax, bmin, bmax,
                      zlo, zhi, key, first, n, batches, n_codes):
    """Photons ``first .. n-1`` of each heightfield, counted in the `batches` groups of all n."""
    n_ind = planes.shape[0]
    m = n - first
    n_blocks = (m + PHOTONS_PER_TASK - 1) // PHOTONS_PER_TASK
    outcome = np.empty((n_ind, m), dtype=np.int16)
    nref = np.empty((n_ind, m), dtype=np.int32)
    nseg = np.empty((n_ind, m), dtype=np.int32)
    no_path = np.empty((0, 3))
    for job in prange(n_ind * n_blocks):
        ind = job // n_blocks
        lo = (job - ind * n_blocks) * PHOTONS_PER_TASK
        hi = min(m, lo + PHOTONS_PER_TASK)
        trace_block(params, xs, ys, lx, ly, wx, wy, bwx, bwy, planes[ind], cmin[ind], cmax[ind],
                    bmin[ind], bmax[ind], zlo[ind], zhi[ind], key, first + lo, hi - lo,
                    outcome[ind, lo:hi], nref[ind, lo:hi], nseg[ind, lo:hi], no_path)
    det = np.zeros((n_ind, batches), dtype=np.int64)
    fates = np.zeros((n_ind, n_codes), dtype=np.int64)
    for ind in range(n_ind):
        for k in range(m):
            code = outcome[ind, k]
            fates[ind, code] += 1
            if code >= DETECTED:
                det[ind, ((first + k) * batches) // n] += 1
    return det, fates, nseg


def photon_fates(scene: Scene, hf: Heightfield, photons: int, seed: int, first_photon: int = 0):
    """Each photon's fate, reflections and segments (for paired comparisons of engines).

    Returns
    -------
    fate : (photons,) int16
        `pipeline.trace.interaction` codes: DETECTED + k for sensor k.
    reflections : (photons,) int32
    segments : (photons,) int32
    """
    prepared = prepare(hf)
    return _trace_many(scene.params, *prepared, np.uint64(stream_key(seed)), first_photon, photons)


def trace_heightfield(scene: Scene, hf: Heightfield, photons: int, seed: int,
                      first_photon: int = 0, progress=None) -> TraceResult:
    """Trace `photons` photons through the trap whose reflector is `hf`.

    Parameters
    ----------
    scene : Scene
    hf : Heightfield
        Heights in (0, scene.height], mm, on a grid spanning the window (above
        the guide's top face when there is a guide).
    photons : int
        Number of photons generated.  Traced in batches of `BATCH` whose
        counts are summed, so memory does not grow with the count.
    seed : int
        The stream's seed (>= 0).  Photon ids run from `first_photon`, so
        consecutive calls with consecutive ranges continue one stream.
    progress : callable, optional
        Called after each batch with the photons traced so far.
    """
    if photons < 1:
        raise ValueError(f"expected photons >= 1, got {photons}")
    prepared = prepare(hf)
    if scene.guide is not None and not prepared[-2] > scene.guide.top:
        raise ValueError(f"the reflector (lowest point {prepared[-2]:g} mm) dips into the guide "
                         f"(top face at {scene.guide.top:g} mm)")
    params = scene.params
    key = np.uint64(stream_key(seed))
    tally = Tally(scene.n_sensors, scene.max_reflections)
    start = time.perf_counter()
    for lo, n in batch_ranges(first_photon, photons, BATCH):
        tally.add(*_trace_many(params, *prepared, key, lo, n))
        if progress is not None:
            progress(lo + n - first_photon)
    return tally.result("kernel", seed, time.perf_counter() - start)


def trace_paths(scene: Scene, hf: Heightfield, photons: int, seed: int):
    """Polylines of the first `photons` photons of `seed` (for pictures).

    Returns
    -------
    list of ((m, 3) float array of points, fate code of `pipeline.trace.interaction`)
    """
    prepared = prepare(hf)
    key = np.uint64(stream_key(seed))
    params = scene.params
    # the dtypes of _trace_many's outputs, so the compiled trace_block is reused
    outcome = np.empty(1, dtype=np.int16)
    reflections = np.empty(1, dtype=np.int32)
    segments = np.empty(1, dtype=np.int32)
    out = []
    for p in range(photons):
        path = np.empty((scene.max_reflections + 3, 3))
        m = trace_block(params, *prepared, key, p, 1, outcome, reflections, segments, path)
        out.append((path[:m].copy(), int(outcome[0])))
    return out


class PopulationResult:
    """Detections of a population traced on common random numbers.

    Attributes
    ----------
    detected : (P,) int
        Detected by any sensor.
    detected_by_batch : (P, batches) int
        The photons split into `batches` consecutive groups of (nearly) equal size.
    fates : (P, DETECTED + n_sensors) int
        Each individual's photons by fate code (`pipeline.trace.interaction`).
    photons : int
        Photons traced per individual.
    segments : int
        Segments traced, all individuals together.
    """

    def __init__(self, detected_by_batch: np.ndarray, photons: int, segments: int, seconds: float,
                 fates: np.ndarray | None = None):
        self.detected_by_batch = detected_by_batch
        self.detected = detected_by_batch.sum(axis=1)
        self.photons = photons
        self.segments = segments
        self.seconds = seconds
        self.fates = fates

    @property
    def efficiency(self) -> np.ndarray:
        return self.detected / self.photons

    @property
    def stderr(self) -> np.ndarray:
        p = self.efficiency
        return np.sqrt(np.maximum(p * (1 - p), 0.0) / self.photons)


#: The planes `trace_population` fills, per thread (a Dask worker traces chunks in threads).
_PLANE_SCRATCH = PlaneScratch()


def trace_population(scene: Scene, x: np.ndarray, y: np.ndarray, zs: np.ndarray,
                     photons: int, seed: int, batches: int = 1,
                     first_photon: int = 0) -> PopulationResult:
    """Trace P heightfields on one grid with the same photons (common random numbers).

    Parameters
    ----------
    x : (nx,) float, mm
    y : (ny,) float, mm
    zs : (P, ny, nx) float, mm
    photons : int
        Photons per individual; photon ids 0 .. photons-1 of `seed`'s stream.
    batches : int
        Split each individual's photons into this many groups (sign-test samples).
    first_photon : int
        Trace only ids ``first_photon .. photons-1`` (those before were traced
        already), each counted in its batch of all `photons`: added to the
        counts of the ids before, the batches are those of one whole call.
        The result's `photons` is the number traced.
    """
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    zs = np.ascontiguousarray(zs, dtype=np.float64)
    if zs.ndim != 3 or zs.shape[1:] != (y.size, x.size):
        raise ValueError(f"expected zs of shape (P, {y.size}, {x.size}), got {zs.shape}")
    if not 1 <= batches <= photons:
        raise ValueError(f"expected 1 <= batches <= photons, got batches={batches}")
    if not 0 <= first_photon < photons:
        raise ValueError(f"expected 0 <= first_photon < photons, got {first_photon} and {photons}")
    planes, cmin, cmax = heightfield_planes(x, y, zs, _PLANE_SCRATCH)
    zlo = zs.reshape(zs.shape[0], -1).min(axis=1)
    zhi = zs.reshape(zs.shape[0], -1).max(axis=1)
    if scene.guide is not None and zs.shape[0] and not zlo.min() > scene.guide.top:
        raise ValueError(f"a reflector (lowest point {zlo.min():g} mm) dips into the guide "
                         f"(top face at {scene.guide.top:g} mm)")
    start = time.perf_counter()
    bmin, bmax = block_bounds(cmin, cmax)
    det, fates, segs = _trace_population(scene.params, *grid_arrays(x, y), planes, cmin, cmax, bmin, bmax,
                                         zlo, zhi, np.uint64(stream_key(seed)), first_photon, photons,
                                         batches, DETECTED + scene.n_sensors)
    return PopulationResult(det, photons - first_photon, int(segs.sum(dtype=np.int64)),
                            time.perf_counter() - start, fates)
