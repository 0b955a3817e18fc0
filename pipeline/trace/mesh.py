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

from pipeline.trace.result import TraceResult, outcome_counts
from pipeline.trace.scene import REFLECTOR, WINDOW, X0, X1, Y0, Y1, Scene
from pipeline.trace.sources import (
    DRAW_SENSOR, DRAW_SURVIVAL, sample_photons, stream_key, uniforms, uniforms_per_draw,
)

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


def _nearest_plane(scene: Scene, o: np.ndarray, d: np.ndarray):
    """Nearest analytic plane (window, walls) per ray: (t (n,), surface id (n,), -1 if none)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        tz = np.where(d[:, 2] < 0, -o[:, 2] / d[:, 2], np.inf)
        tx = np.where(d[:, 0] > 0, (scene.width - o[:, 0]) / d[:, 0],
                      np.where(d[:, 0] < 0, -o[:, 0] / d[:, 0], np.inf))
        ty = np.where(d[:, 1] > 0, (scene.depth - o[:, 1]) / d[:, 1],
                      np.where(d[:, 1] < 0, -o[:, 1] / d[:, 1], np.inf))
    stacked = np.stack([tz, tx, ty], axis=1)
    which = np.argmin(stacked, axis=1)
    t = stacked[np.arange(len(o)), which]
    sx = np.where(d[:, 0] > 0, X1, X0)
    sy = np.where(d[:, 1] > 0, Y1, Y0)
    s = np.choose(which, [np.full(len(o), WINDOW), sx, sy])
    s = np.where(np.isfinite(t), s, -1)
    return t, s


def _on_sensor(scene: Scene, s: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Whether each hit point p on surface s lies on the sensor rectangle."""
    face = {"window": WINDOW, "x0": X0, "x1": X1, "y0": Y0, "y1": Y1}[scene.face]
    if face == WINDOW:
        u, v = p[:, 0], p[:, 1]
    elif face in (X0, X1):
        u, v = p[:, 1], p[:, 2]
    else:
        u, v = p[:, 0], p[:, 2]
    u0, u1, v0, v1 = scene.rect
    return (s == face) & (u >= u0) & (u <= u1) & (v >= v0) & (v <= v1)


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
    max_ref = scene.max_reflections
    origins, dirs = sample_photons(scene.params, key, first_photon, photons)
    ids = np.arange(first_photon, first_photon + photons, dtype=np.int64)
    outcome = np.full(photons, -1, dtype=np.int8)
    nref = np.zeros(photons, dtype=np.int64)
    live = np.arange(photons)
    segments = 0
    refl_of = np.array([scene.r_window, scene.r_walls, scene.r_walls, scene.r_walls,
                        scene.r_walls, scene.r_reflector])
    # inward unit normals of the planes, by surface id (for the relaunch offset)
    plane_normal = np.array([[0, 0, 1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]], float)
    o, d = origins, dirs
    while live.size:
        segments += live.size
        t_plane, s = _nearest_plane(scene, o, d)
        t_mesh, prim = mesh_scene.intersect(o, d)
        mesh_hit = t_mesh < t_plane
        t = np.where(mesh_hit, t_mesh, t_plane)
        s = np.where(mesh_hit, REFLECTOR, s)
        p = o + np.where(np.isfinite(t), t, 0.0)[:, None] * d
        # Out of the box: no surface ahead, or a wall hit above the walls.
        escaped = (s < 0) | ((s != REFLECTOR) & (s != WINDOW) & (p[:, 2] > scene.height + WALL_TOP_SLACK))
        on_sensor = ~escaped & _on_sensor(scene, s, p)
        done = escaped.copy()
        outcome[live[escaped]] = OUT_ESCAPED
        if on_sensor.any():
            hit_ids = live[on_sensor]
            if scene.sensor_efficiency < 1.0:
                u = uniforms(key, ids[hit_ids], DRAW_SENSOR)
                outcome[hit_ids] = np.where(u >= scene.sensor_efficiency, OUT_ABSORBED, OUT_DETECTED)
            else:
                outcome[hit_ids] = OUT_DETECTED
            done |= on_sensor
        # Everything else reflects: count it, apply the limit and survival.
        refl = ~done
        idx = live[refl]
        nref[idx] += 1
        over = nref[idx] > max_ref
        outcome[idx[over]] = OUT_LIMIT
        nref[idx[over]] -= 1
        refl_local = np.flatnonzero(refl)[~over]
        idx = idx[~over]
        r = refl_of[s[refl_local]]
        if np.any(r < 1.0):
            u = uniforms_per_draw(key, ids[idx], DRAW_SURVIVAL + nref[idx])
            dead = u >= r
            outcome[idx[dead]] = OUT_ABSORBED
            refl_local = refl_local[~dead]
            idx = idx[~dead]
        # Reflect the survivors.
        sl = s[refl_local]
        dl = d[refl_local]
        pl = p[refl_local]
        normal = np.empty_like(dl)
        on_mesh = sl == REFLECTOR
        fn = mesh_scene.normals[prim[refl_local][on_mesh]]
        # Orient the face normal against the incoming ray: the reflecting side.
        flip = np.einsum("ij,ij->i", fn, dl[on_mesh]) > 0
        fn[flip] *= -1
        normal[on_mesh] = fn
        normal[~on_mesh] = plane_normal[sl[~on_mesh]]
        # Snap plane hits onto their plane before the offset.
        snap = ~on_mesh
        sp = sl[snap]
        pp = pl[snap]
        pp[sp == WINDOW, 2] = 0.0
        pp[sp == X0, 0] = 0.0
        pp[sp == X1, 0] = scene.width
        pp[sp == Y0, 1] = 0.0
        pp[sp == Y1, 1] = scene.depth
        pl[snap] = pp
        dn = np.einsum("ij,ij->i", dl, normal)
        new_d = dl - 2.0 * dn[:, None] * normal
        new_d /= np.linalg.norm(new_d, axis=1)[:, None]
        o = pl + RELAUNCH_MM * normal
        d = new_d
        live = idx
    counts = outcome_counts(outcome, nref, max_ref)
    return TraceResult(engine="mesh", photons=photons, segments=int(segments), seed=seed,
                       seconds=time.perf_counter() - start, **counts)
