"""Tracer 2: the general triangle-mesh engine (Embree, through embreex).

Traces the same trap as the kernel, with the reflector given as any triangle
mesh in the box frame: an exported STL, or a heightfield turned into a mesh.
It shares the photon sources and the physics definition with the kernel
(`pipeline.trace.sources`, the rules in DESIGN.md), not the intersection code:
the window and walls are analytic planes, everything else is Embree.

The bounce loop is vectorised over the live photons; each bounce's Embree
query is split across threads (embreex releases the GIL), so both cores work.
Embree works in float32, so every relaunch starts a hair (`RELAUNCH_MM`) off
the surface along its normal, or Embree reports the surface the photon sits on.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from numba import njit, prange

from pipeline.trace.result import TraceResult, outcome_counts
from pipeline.trace.scene import (
    P_DEPTH, P_FACE, P_HEIGHT, P_MAXREF, P_R_REFLECTOR, P_R_WALLS, P_R_WINDOW, P_SENSOR_EFF,
    P_U0, P_U1, P_V0, P_V1, P_WIDTH, REFLECTOR, WINDOW, X0, X1, Y0, Y1, Scene,
)
from pipeline.trace.sources import DRAW_SENSOR, DRAW_SURVIVAL, sample_photons, stream_key, uniform

#: Offset (mm) of each relaunch along the surface normal, above float32's
#: resolution at 100 mm (~8e-6 mm).
RELAUNCH_MM = 1e-4
#: A wall hit this far (mm) above the wall height is outside the box.
WALL_TOP_SLACK = 1e-6
#: Photons per Embree call on each thread.
CHUNK = 65536

OUT_DETECTED, OUT_ABSORBED, OUT_LIMIT, OUT_ESCAPED = 0, 1, 2, 3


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
        self.scene = rtcore_scene.EmbreeScene()
        TriangleMesh(scene=self.scene, vertices=vertices.astype(np.float32),
                     indices=faces.astype(np.int32))
        tri = vertices[faces]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(normals, axis=1)
        # Degenerate triangles keep a zero normal; Embree never reports them.
        self.normals = np.divide(normals, length[:, None], out=np.zeros_like(normals),
                                 where=length[:, None] > 0)
        self.threads = threads or max(1, min(os.cpu_count() or 1, 8))
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None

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

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


@njit(cache=True, parallel=True, error_model="numpy")
def _advance(params, key, first, o, d, slot, nref, t_mesh, prim, normals, outcome, nref_out, keep):
    """One bounce of every live photon, given Embree's nearest mesh hit.

    Finds the nearest analytic plane (window, walls), picks the nearer of it
    and the mesh, and applies the physics: escape, detection, the reflection
    limit, survival, and the specular reflection with its relaunch offset.
    Updates o, d, nref in place; marks in `keep` the photons still alive and
    writes the others' outcome and reflection count at their slot (photon
    id = first + slot).
    """
    width, depth, height = params[P_WIDTH], params[P_DEPTH], params[P_HEIGHT]
    face = int(params[P_FACE])
    u0, u1, v0, v1 = params[P_U0], params[P_U1], params[P_V0], params[P_V1]
    max_ref = int(params[P_MAXREF])
    sensor_eff = params[P_SENSOR_EFF]
    for q in prange(o.shape[0]):
        ox, oy, oz = o[q, 0], o[q, 1], o[q, 2]
        dx, dy, dz = d[q, 0], d[q, 1], d[q, 2]
        # analytic planes: window z = 0 and the four walls
        t = np.inf
        s = -1
        if dz < 0.0:
            t, s = -oz / dz, WINDOW
        if dx != 0.0:
            tt = ((width if dx > 0.0 else 0.0) - ox) / dx
            if tt < t:
                t, s = tt, (X1 if dx > 0.0 else X0)
        if dy != 0.0:
            tt = ((depth if dy > 0.0 else 0.0) - oy) / dy
            if tt < t:
                t, s = tt, (Y1 if dy > 0.0 else Y0)
        if t_mesh[q] < t:
            t, s = t_mesh[q], REFLECTOR
        k = slot[q]
        photon = first + k
        keep[q] = False
        if s < 0:
            outcome[k] = OUT_ESCAPED
            nref_out[k] = nref[q]
            continue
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
        if s != REFLECTOR and s != WINDOW and pz > height + WALL_TOP_SLACK:
            outcome[k] = OUT_ESCAPED  # out over the walls
            nref_out[k] = nref[q]
            continue
        if s == face:
            if s == WINDOW:
                fu, fv = px, py
            elif s == X0 or s == X1:
                fu, fv = py, pz
            else:
                fu, fv = px, pz
            if u0 <= fu <= u1 and v0 <= fv <= v1:
                if sensor_eff < 1.0 and uniform(key, photon, DRAW_SENSOR) >= sensor_eff:
                    outcome[k] = OUT_ABSORBED
                else:
                    outcome[k] = OUT_DETECTED
                nref_out[k] = nref[q]
                continue
        n_ref = nref[q] + 1
        if n_ref > max_ref:
            outcome[k] = OUT_LIMIT
            nref_out[k] = nref[q]
            continue
        if s == REFLECTOR:
            r = params[P_R_REFLECTOR]
        elif s == WINDOW:
            r = params[P_R_WINDOW]
        else:
            r = params[P_R_WALLS]
        if r < 1.0 and uniform(key, photon, DRAW_SURVIVAL + n_ref) >= r:
            outcome[k] = OUT_ABSORBED
            nref_out[k] = n_ref
            continue
        if s == REFLECTOR:
            f = prim[q]
            nx_, ny_, nz_ = normals[f, 0], normals[f, 1], normals[f, 2]
            if nx_ * dx + ny_ * dy + nz_ * dz > 0.0:  # face the incoming ray
                nx_, ny_, nz_ = -nx_, -ny_, -nz_
        elif s == WINDOW:
            nx_, ny_, nz_ = 0.0, 0.0, 1.0
        elif s == X0:
            nx_, ny_, nz_ = 1.0, 0.0, 0.0
        elif s == X1:
            nx_, ny_, nz_ = -1.0, 0.0, 0.0
        elif s == Y0:
            nx_, ny_, nz_ = 0.0, 1.0, 0.0
        else:
            nx_, ny_, nz_ = 0.0, -1.0, 0.0
        dn = 2.0 * (dx * nx_ + dy * ny_ + dz * nz_)
        dx, dy, dz = dx - dn * nx_, dy - dn * ny_, dz - dn * nz_
        norm = 1.0 / np.sqrt(dx * dx + dy * dy + dz * dz)
        d[q, 0], d[q, 1], d[q, 2] = dx * norm, dy * norm, dz * norm
        o[q, 0] = px + RELAUNCH_MM * nx_
        o[q, 1] = py + RELAUNCH_MM * ny_
        o[q, 2] = pz + RELAUNCH_MM * nz_
        nref[q] = n_ref
        keep[q] = True


def trace_mesh(scene: Scene, mesh_scene: MeshScene, photons: int, seed: int,
               first_photon: int = 0) -> TraceResult:
    """Trace `photons` photons through the trap whose reflector is a triangle mesh.

    Parameters
    ----------
    scene : Scene
    mesh_scene : MeshScene
        The reflector (any triangles, box frame, mm).  Build it once with
        `MeshScene.from_trimesh(mesh)` and reuse it across calls.
    photons : int
    seed : int
        Same stream as the kernel's: the same seed starts the same photons.
    """
    if photons < 1:
        raise ValueError(f"expected photons >= 1, got {photons}")
    start = time.perf_counter()
    key = np.uint64(stream_key(seed))
    params = scene.params
    o, d = sample_photons(params, key, first_photon, photons)
    # slot: index into the per-photon outputs; the photon id is first_photon + slot
    slot = np.arange(photons, dtype=np.int64)
    nref_live = np.zeros(photons, dtype=np.int64)
    outcome = np.full(photons, -1, dtype=np.int8)
    nref = np.zeros(photons, dtype=np.int64)
    segments = 0
    while slot.size:
        segments += slot.size
        t_mesh, prim = mesh_scene.intersect(o, d)
        keep = np.empty(slot.size, dtype=np.bool_)
        _advance(params, key, first_photon, o, d, slot, nref_live, t_mesh, prim,
                 mesh_scene.normals, outcome, nref, keep)
        if not keep.all():
            o, d, slot, nref_live = o[keep], d[keep], slot[keep], nref_live[keep]
    counts = outcome_counts(outcome, nref, scene.max_reflections)
    return TraceResult(engine="mesh", photons=photons, segments=int(segments), seed=seed,
                       seconds=time.perf_counter() - start, **counts)
