"""Tracer 2: the general triangle-mesh engine (Embree, through embreex).

Traces the same trap as the kernel, with the reflector given as any triangle
mesh in the box frame: an exported STL, or a heightfield turned into a mesh.
It shares the photon sources and the physics with the kernel -- the very same
functions: `pipeline.trace.sources` for the photons and
`pipeline.trace.interaction` for what happens at every hit -- not the
intersection code: the window, the walls and the guide's faces are analytic
planes, the reflector is Embree's.

The bounce loop is vectorised over the live photons; each bounce's Embree
query (only for the photons above the guide, where the reflector is) is
split across threads (embreex releases the GIL), so both cores work.

Embree works in float32; the photons do not.  Each photon keeps its exact
float64 position (on the surface it last met, as in the kernel); only the
Embree query starts a hair (`RELAUNCH_MM`) off that surface along its normal,
or Embree would report the surface the photon sits on.  Embree's answer is
then refined in float64 (`_refine`): the true ray is intersected with the
reported triangle's plane, and when the point falls outside that triangle
(the query ray ran beside the true one), the triangles around it are tested
exactly.  So the mesh engine follows the photon the kernel
follows to rounding, and a paired comparison of the two sees geometry, not
float32.  Long runs go in batches of `BATCH` photons whose counts are summed,
so memory stays flat.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from numba import njit, prange

from pipeline.trace.batches import batch_ranges
from pipeline.trace.interaction import (
    ALIVE, face_has_sensor, interact, is_dichroic_window, physics, plane_normal, region_planes, sensor_at,
    window_transmission,
)
from pipeline.trace.result import TraceResult, Tally
from pipeline.trace.scene import (
    GUIDE_BOTTOM, GUIDE_TOP, HIGH, LOW, P_DEPTH, P_G_BOTTOM, P_G_TOP, P_GUIDE, P_WIDTH, REFLECTOR,
    WINDOW, X0, X1, Y0, Y1, Scene,
)
from pipeline.trace.sources import sample_photons, stream_key

#: Offset (mm) of each relaunch along the surface normal, above float32's
#: resolution at 100 mm (~8e-6 mm).
RELAUNCH_MM = 1e-4
#: Photons per Embree call on each thread.
CHUNK = 65536
#: A hit closer than this (mm along the unit ray) is the surface the photon
#: starts on (as in the kernel).
T_MIN = 1e-9
#: Photons per batch: the live arrays (~150 bytes a photon with Embree's
#: copies) are dropped before the next batch.
BATCH = 1 << 18


class MeshScene:
    """An Embree scene of one triangle mesh, queried from several threads.

    Parameters
    ----------
    vertices : (v, 3) float, mm
    faces : (f, 3) int
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, threads: int | None = None):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        faces = np.ascontiguousarray(faces, dtype=np.int64)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
            raise ValueError(f"expected vertices (v, 3) and faces (f, 3), got "
                             f"{vertices.shape} and {faces.shape}")
        if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise ValueError("faces index vertices that do not exist")
        #: the mesh's lowest point, mm (it must clear a light guide)
        self.zmin = float(vertices[:, 2].min()) if len(vertices) else np.inf
        self.scene = rtcore_scene.EmbreeScene()
        TriangleMesh(scene=self.scene, vertices=vertices.astype(np.float32),
                     indices=faces.astype(np.int32))
        tri = vertices[faces]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(normals, axis=1)
        # Degenerate triangles keep a zero normal; Embree never reports them.
        self.normals = np.divide(normals, length[:, None], out=np.zeros_like(normals),
                                 where=length[:, None] > 0)
        self._faces = faces
        self._corners = np.ascontiguousarray(tri)
        self._around = None
        self.threads = threads or max(1, min(os.cpu_count() or 1, 8))
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None

    @property
    def corners(self) -> np.ndarray:
        """float64 corners (f, 3, 3), mm: for the exact refinement of Embree's hits."""
        return self._corners

    def _neighbours(self):
        if self._around is None:  # built on the first trace (ray queries alone do not need it)
            self._around = _vertex_neighbours(self._faces, int(self._faces.max()) + 1 if self._faces.size else 0)
        return self._around

    @property
    def around_start(self) -> np.ndarray:
        """CSR offsets of `around`, (f + 1,) int64."""
        return self._neighbours()[0]

    @property
    def around(self) -> np.ndarray:
        """The triangles sharing a vertex with each triangle, CSR (int32)."""
        return self._neighbours()[1]

    @classmethod
    def from_trimesh(cls, mesh, threads: int | None = None) -> "MeshScene":
        return cls(mesh.vertices, mesh.faces, threads)

    def intersect(self, origins: np.ndarray, dirs: np.ndarray):
        """Nearest hit of each ray: (t (n,) float64 with inf for a miss, face (n,) int)."""
        n = len(origins)
        o32 = np.ascontiguousarray(origins, dtype=np.float32)
        d32 = np.ascontiguousarray(dirs, dtype=np.float32)
        t = np.empty(n, dtype=np.float64)
        prim = np.empty(n, dtype=np.int64)

        def run(lo_hi):
            lo, hi = lo_hi
            res = self.scene.run(o32[lo:hi], d32[lo:hi], output=1)
            p = res["primID"]
            t[lo:hi] = np.where(p >= 0, res["tfar"], np.inf)
            prim[lo:hi] = p

        step = max(1, min(CHUNK, -(-n // self.threads)))
        ranges = [(lo, min(n, lo + step)) for lo in range(0, n, step)]
        if self._pool is None or len(ranges) == 1:
            for r in ranges:
                run(r)
        else:
            list(self._pool.map(run, ranges))
        return t, prim

    def nearest_faces(self, origins32: np.ndarray, dirs32: np.ndarray) -> np.ndarray:
        """Embree's nearest triangle of each ray (n,) int32, -1 for a miss.

        origins32, dirs32 : (n, 3) float32, C-contiguous (no copies made).
        """
        n = len(origins32)
        prim = np.empty(n, dtype=np.int32)
        o32 = np.ascontiguousarray(origins32, dtype=np.float32)
        d32 = np.ascontiguousarray(dirs32, dtype=np.float32)

        def run(lo_hi):
            lo, hi = lo_hi
            prim[lo:hi] = self.scene.run(o32[lo:hi], d32[lo:hi])

        step = max(1, min(CHUNK, -(-n // self.threads)))
        ranges = [(lo, min(n, lo + step)) for lo in range(0, n, step)]
        if self._pool is None or len(ranges) == 1:
            for r in ranges:
                run(r)
        else:
            list(self._pool.map(run, ranges))
        return prim

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def _vertex_neighbours(faces: np.ndarray, n_vertices: int):
    """For each triangle, the triangles sharing a vertex with it (itself included), as CSR.

    Returns (start (f + 1,) int64, around (m,) int32): triangle k's
    neighbours are around[start[k]:start[k + 1]].
    """
    f = len(faces)
    if f == 0:
        return np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.int32)
    tri_of = faces.ravel()
    order = np.argsort(tri_of, kind="stable")
    by_vertex = (order // 3).astype(np.int32)          # triangles, grouped by vertex
    v_start = np.searchsorted(tri_of[order], np.arange(n_vertices + 1))
    return _gather_neighbours(np.ascontiguousarray(faces, dtype=np.int64), v_start.astype(np.int64),
                              by_vertex)


@njit(cache=True)
def _gather_neighbours(faces, v_start, by_vertex):
    f = faces.shape[0]
    start = np.zeros(f + 1, dtype=np.int64)
    for k in range(f):
        n = 0
        for c in range(3):
            v = faces[k, c]
            n += v_start[v + 1] - v_start[v]
        start[k + 1] = start[k] + n
    around = np.empty(start[f], dtype=np.int32)
    for k in range(f):
        m = start[k]
        for c in range(3):
            v = faces[k, c]
            for i in range(v_start[v], v_start[v + 1]):
                around[m] = by_vertex[i]
                m += 1
    return start, around


@njit(cache=True, inline="always")
def _hit_triangle(corners, normals, f, ox, oy, oz, dx, dy, dz):
    """Exact (float64) distance along the ray to triangle f, or inf when it misses it."""
    nx, ny, nz = normals[f, 0], normals[f, 1], normals[f, 2]
    denom = dx * nx + dy * ny + dz * nz
    if denom == 0.0:
        return np.inf
    ax, ay, az = corners[f, 0, 0], corners[f, 0, 1], corners[f, 0, 2]
    t = ((ax - ox) * nx + (ay - oy) * ny + (az - oz) * nz) / denom
    if not t > T_MIN:
        return np.inf
    px, py, pz = ox + t * dx, oy + t * dy, oz + t * dz
    # inside: the point is on the inner side of each edge (a relative tolerance of 1e-9)
    for e in range(3):
        bx, by, bz = corners[f, e, 0], corners[f, e, 1], corners[f, e, 2]
        cx, cy, cz = corners[f, (e + 1) % 3, 0], corners[f, (e + 1) % 3, 1], corners[f, (e + 1) % 3, 2]
        ex, ey, ez = cx - bx, cy - by, cz - bz
        qx, qy, qz = px - bx, py - by, pz - bz
        side = (ey * qz - ez * qy) * nx + (ez * qx - ex * qz) * ny + (ex * qy - ey * qx) * nz
        if side < -1e-9 * (ex * ex + ey * ey + ez * ez):
            return np.inf
    return t


@njit(cache=True, inline="always")
def _refine(corners, normals, around_start, around, ox, oy, oz, dx, dy, dz, prim, from_prim):
    """The exact nearest reflector hit of the true ray, from Embree's hit of the query ray.

    prim : Embree's triangle (or -1); from_prim : the triangle the photon just
    left (or -1), never hit again (a plane meets a ray leaving it only at its
    start).  Returns (t, triangle) with t = inf, -1 when nothing is hit.

    A hit the query ray cannot see -- nearer than its 1e-4 mm offset, in a
    crease next to the triangle just left, or a graze of a ridge the offset
    ray passes beside -- is missed, as in Embree alone.  Testing the triangles
    around the one just left on every bounce cost more than the rest of the
    bounce and bought little: over 5 x 10^5 photons of five features, 3
    ended differently from the kernel with it, 4 without.
    """
    best_t = np.inf
    best = -1
    if prim >= 0:
        t = _hit_triangle(corners, normals, prim, ox, oy, oz, dx, dy, dz) if prim != from_prim else np.inf
        if t < np.inf:
            best_t, best = t, prim
        else:
            # the query ray ran beside the true one: the true hit is on a triangle around prim
            for i in range(around_start[prim], around_start[prim + 1]):
                c = around[i]
                if c == prim or c == from_prim:
                    continue
                t = _hit_triangle(corners, normals, c, ox, oy, oz, dx, dy, dz)
                if t < best_t:
                    best_t, best = t, c
    return best_t, best


# Per-photon state of the bounce loop, packed so that dropping the finished
# photons is three fancy-indexings, not ten.
#: float64 columns: position (exact), direction
F_O, F_D = 0, 3
#: int32 columns: output slot (photon id = first + slot), reflections, segments, sensor hits,
#: region, the reflector triangle just left (-1: none)
I_SLOT, I_NREF, I_NSEG, I_NSENS, I_REGION, I_FROM = 0, 1, 2, 3, 4, 5


@njit(cache=True, error_model="numpy")
def _advance_block(params, key, first, fs, ist, qo32, qd32, prim, corners, normals, around_start, around,
                   outcome, nref_out, nseg_out, keep, lo, hi):
    """One bounce of live photons lo .. hi-1, given Embree's nearest triangle for each query ray.

    A serial loop, called once per block of photons from the parallel
    `_advance`: inside a prange body numba reference-counts (atomically, from
    both threads) every array passed to the physics on every photon, which
    made a bounce ten times slower; per block it costs nothing.

    Refines Embree's hit exactly (`_refine`), finds the nearest analytic
    plane (walls, and the window or guide faces bounding the photon's
    region), picks the nearer of it and the mesh (which only the top region
    reaches), and hands the hit to the shared `interaction.interact`.
    Updates the state `fs` (F_*), `ist` (I_*) and the next float32 query ray
    (`qo32` its origin, off the surface; `qd32` its direction) in place; marks in `keep` the
    photons still alive and writes the others' fate, reflections and
    segments at their slot.
    """
    params = params.copy()  # private: reference counts on it stay on this thread
    phys = physics(params)
    width, depth = params[P_WIDTH], params[P_DEPTH]
    has_guide = params[P_GUIDE] > 0.0
    g_bottom, g_top = params[P_G_BOTTOM], params[P_G_TOP]
    top_region = HIGH if has_guide else LOW
    for q in range(lo, hi):
        ox, oy, oz = fs[q, F_O], fs[q, F_O + 1], fs[q, F_O + 2]
        dx, dy, dz = fs[q, F_D], fs[q, F_D + 1], fs[q, F_D + 2]
        reg = ist[q, I_REGION]
        z_below, s_below, z_above, s_above = region_planes(has_guide, g_bottom, g_top, reg)
        # analytic planes: the walls and the region's horizontal planes
        t = np.inf
        s = -1
        if dz < 0.0:
            t, s = (z_below - oz) / dz, s_below
        elif dz > 0.0 and s_above >= 0:
            t, s = (z_above - oz) / dz, s_above
        if dx != 0.0:
            tt = ((width if dx > 0.0 else 0.0) - ox) / dx
            if tt < t:
                t, s = tt, (X1 if dx > 0.0 else X0)
        if dy != 0.0:
            tt = ((depth if dy > 0.0 else 0.0) - oy) / dy
            if tt < t:
                t, s = tt, (Y1 if dy > 0.0 else Y0)
        f = -1
        if reg == top_region:
            tm, f = _refine(corners, normals, around_start, around, ox, oy, oz, dx, dy, dz,
                            prim[q], ist[q, I_FROM])
            if tm < t:
                t, s = tm, REFLECTOR
        k = ist[q, I_SLOT]
        photon = first + k
        n_seg = ist[q, I_NSEG] + 1
        px, py, pz = ox + t * dx, oy + t * dy, oz + t * dz
        if s == WINDOW:
            pz = 0.0
        elif s == X0:
            px = 0.0
        elif s == X1:
            px = width
        elif s == Y0:
            py = 0.0
        elif s == Y1:
            py = depth
        elif s == GUIDE_BOTTOM:
            pz = g_bottom
        elif s == GUIDE_TOP:
            pz = g_top
        if s == REFLECTOR:
            nx_, ny_, nz_ = normals[f, 0], normals[f, 1], normals[f, 2]
            if nx_ * dx + ny_ * dy + nz_ * dz > 0.0:  # face the incoming ray
                nx_, ny_, nz_ = -nx_, -ny_, -nz_
        else:
            nx_, ny_, nz_ = plane_normal(s, dz)
        sensor, eff, refl = -1, 0.0, 0.0
        if face_has_sensor(phys, s):
            sensor, eff, refl = sensor_at(params, s, px, py, pz)
        t_window = 0.0
        if is_dichroic_window(phys, s):
            t_window = window_transmission(params, dx, dy, dz, nx_, ny_, nz_)
        fate, dx, dy, dz, reg, n_ref, n_sens = interact(
            phys, key, photon, s, sensor, eff, refl, t_window, reg, pz, t, dx, dy, dz, nx_, ny_, nz_,
            ist[q, I_NREF], n_seg, ist[q, I_NSENS])
        if fate != ALIVE:
            keep[q] = False
            outcome[k] = fate
            nref_out[k] = n_ref
            nseg_out[k] = n_seg
            continue
        if s == GUIDE_BOTTOM or s == GUIDE_TOP:
            # analytic and far from the mesh: the region decides what comes next
            ex, ey, ez = 0.0, 0.0, 0.0
        elif dx * nx_ + dy * ny_ + dz * nz_ >= 0.0:
            ex, ey, ez = nx_, ny_, nz_
        else:
            ex, ey, ez = -nx_, -ny_, -nz_
        fs[q, F_O], fs[q, F_O + 1], fs[q, F_O + 2] = px, py, pz
        fs[q, F_D], fs[q, F_D + 1], fs[q, F_D + 2] = dx, dy, dz
        qo32[q, 0] = px + RELAUNCH_MM * ex
        qo32[q, 1] = py + RELAUNCH_MM * ey
        qo32[q, 2] = pz + RELAUNCH_MM * ez
        qd32[q, 0], qd32[q, 1], qd32[q, 2] = dx, dy, dz
        ist[q, I_FROM] = f if s == REFLECTOR else -1
        ist[q, I_NREF] = n_ref
        ist[q, I_NSEG] = n_seg
        ist[q, I_NSENS] = n_sens
        ist[q, I_REGION] = reg
        keep[q] = True


#: Photons per block of the parallel bounce.
PHOTONS_PER_TASK = 256


@njit(cache=True, parallel=True)
def _advance(params, key, first, fs, ist, qo32, qd32, prim, corners, normals, around_start, around,
             outcome, nref_out, nseg_out, keep):
    """One bounce of every live photon (`_advance_block` over blocks, on every core)."""
    n = fs.shape[0]
    for blk in prange((n + PHOTONS_PER_TASK - 1) // PHOTONS_PER_TASK):
        lo = blk * PHOTONS_PER_TASK
        _advance_block(params, key, first, fs, ist, qo32, qd32, prim, corners, normals, around_start, around,
                       outcome, nref_out, nseg_out, keep, lo, min(n, lo + PHOTONS_PER_TASK))


#: Below this many live photons a bounce runs on one thread: a parallel
#: launch costs more than their work (the long tail of photons trapped in a
#: guide makes thousands of such bounces).
SERIAL_BELOW = 2048


def _trace_batch(params, mesh_scene: MeshScene, key, top_region: int, first: int, photons: int):
    """Per-photon fates, reflections and segments of photons first .. first+photons-1."""
    o, d, region = sample_photons(params, key, first, photons)
    fs = np.empty((photons, 6))
    fs[:, F_O:F_O + 3] = o
    fs[:, F_D:F_D + 3] = d
    ist = np.zeros((photons, 6), dtype=np.int32)
    ist[:, I_SLOT] = np.arange(photons)
    ist[:, I_REGION] = region
    ist[:, I_FROM] = -1
    qo32 = o.astype(np.float32)   # the next query ray, as Embree takes it
    qd32 = d.astype(np.float32)
    outcome = np.full(photons, -1, dtype=np.int16)
    nref_out = np.zeros(photons, dtype=np.int32)
    nseg_out = np.zeros(photons, dtype=np.int32)
    ms = mesh_scene
    while len(fs):
        up = ist[:, I_REGION] == top_region
        if up.all():
            prim = ms.nearest_faces(qo32, qd32)
        else:
            prim = np.full(len(fs), -1, dtype=np.int32)
            if up.any():
                prim[up] = ms.nearest_faces(qo32[up], qd32[up])
        keep = np.empty(len(fs), dtype=np.bool_)
        args = (params, key, first, fs, ist, qo32, qd32, prim, ms.corners, ms.normals, ms.around_start,
                ms.around, outcome, nref_out, nseg_out, keep)
        if len(fs) >= SERIAL_BELOW:
            _advance(*args)
        else:
            _advance_block(*args, 0, len(fs))
        if not keep.all():
            fs, ist, qo32, qd32 = fs[keep], ist[keep], qo32[keep], qd32[keep]
    return outcome, nref_out, nseg_out


def photon_fates(scene: Scene, mesh_scene: MeshScene, photons: int, seed: int, first_photon: int = 0):
    """Each photon's fate, reflections and segments (for paired comparisons of engines).

    Same arrays as `pipeline.trace.kernel.photon_fates`.
    """
    top = HIGH if scene.guide is not None else LOW
    return _trace_batch(scene.params, mesh_scene, np.uint64(stream_key(seed)), top, first_photon, photons)


def trace_mesh(scene: Scene, mesh_scene: MeshScene, photons: int, seed: int,
               first_photon: int = 0, progress=None) -> TraceResult:
    """Trace `photons` photons through the trap whose reflector is a triangle mesh.

    Parameters
    ----------
    scene : Scene
    mesh_scene : MeshScene
        The reflector (any triangles, box frame, mm).  Build it once with
        `MeshScene.from_trimesh(mesh)` and reuse it across calls.
    photons : int
        Traced in batches of `BATCH` whose counts are summed.
    seed : int
        Same stream as the kernel's: the same seed starts the same photons.
    progress : callable, optional
        Called after each batch with the photons traced so far.
    """
    if photons < 1:
        raise ValueError(f"expected photons >= 1, got {photons}")
    if scene.guide is not None and not mesh_scene.zmin > scene.guide.top:
        raise ValueError(f"the reflector mesh (lowest point {mesh_scene.zmin:g} mm) dips into the guide "
                         f"(top face at {scene.guide.top:g} mm)")
    start = time.perf_counter()
    key = np.uint64(stream_key(seed))
    params = scene.params
    top = HIGH if scene.guide is not None else LOW
    tally = Tally(scene.n_sensors, scene.max_reflections)
    for lo, n in batch_ranges(first_photon, photons, BATCH):
        tally.add(*_trace_batch(params, mesh_scene, key, top, lo, n))
        if progress is not None:
            progress(lo + n - first_photon)
    return tally.result("mesh", seed, time.perf_counter() - start)
