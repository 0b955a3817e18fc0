"""Tracer 3: Geant4, on the trap's GDML, with the photons of our own stream.

    result = trace_gdml(design, "out/trap.gdml", photons, seed)       # a TraceResult
    result = trace_geant4(design, heightfield_or_mesh, photons, seed)  # writes the trap.gdml first

The photons' start points and directions are those of every engine
(`pipeline.trace.sources.sample_photons`: the same seed starts the same
photons), so Geant4 and the kernel or the mesh engine can be compared photon
by photon.  Geant4 then applies its own physics: G4OpBoundaryProcess at each
surface of the GDML, with the REFLECTIVITY and EFFICIENCY written there.

Geant4 runs in worker processes (`pipeline.geant4.worker`), never in this
one: it allows one run manager per process, keeps global state and prints
to stdout.  The photons are split into contiguous ranges, one per worker;
each photon's Geant4 random numbers are seeded from (seed, photon id), so
the result does not depend on the number of workers.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from numba import njit

from pipeline.errors import PipelineError
from pipeline.geant4 import runtime
from pipeline.trace import result as trace_result
from pipeline.trace.result import TraceResult
from pipeline.trace.scene import Scene
from pipeline.trace.sources import sample_photons, stream_key, uniform

log = logging.getLogger(__name__)

#: Draw index of a photon's polarisation angle (Geant4 needs a polarisation;
#: our engines do not draw one).  Far above every draw of pipeline.trace.sources.
DRAW_POLARIZATION = 1 << 62
#: Most worker processes by default (each holds a Geant4 with the whole GDML).
MAX_WORKERS = 8
#: Fewest photons worth a worker of its own (a worker costs ~1 s to start).
PHOTONS_PER_WORKER = 5000


class Geant4Failed(PipelineError):
    """A Geant4 worker failed (exit 1): the message names its log."""

    exit_code = 1


@njit(cache=True)
def _polarisations(key, first, dirs):
    """A unit vector perpendicular to each direction, at an angle drawn from the stream."""
    n = dirs.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        dx, dy, dz = dirs[i, 0], dirs[i, 1], dirs[i, 2]
        # a unit vector e1 perpendicular to d, then e2 = d x e1
        if abs(dz) < 0.9:
            ax, ay, az = -dy, dx, 0.0
        else:
            ax, ay, az = 0.0, -dz, dy
        s = 1.0 / np.sqrt(ax * ax + ay * ay + az * az)
        ax, ay, az = ax * s, ay * s, az * s
        bx, by, bz = dy * az - dz * ay, dz * ax - dx * az, dx * ay - dy * ax
        phi = 2.0 * np.pi * uniform(key, first + i, DRAW_POLARIZATION)
        c, sn = np.cos(phi), np.sin(phi)
        out[i, 0], out[i, 1], out[i, 2] = c * ax + sn * bx, c * ay + sn * by, c * az + sn * bz
    return out


def start_photons(scene: Scene, photons: int, seed: int, first_photon: int = 0) -> dict:
    """Origins (n, 3) mm, directions (n, 3) and polarisations (n, 3) of photons first .. first+n-1."""
    key = np.uint64(stream_key(seed))
    sampled = sample_photons(scene.params, key, first_photon, photons)   # origins, dirs (, regions)
    origins, dirs = sampled[0], sampled[1]
    return {"origins": origins, "dirs": dirs, "polarisations": _polarisations(key, first_photon, dirs)}


def require_modelled(design) -> None:
    """Raise InputError (exit 2) when trap.gdml cannot carry some of the design's physics yet."""
    from pipeline.errors import InputError
    from pipeline.geometry.gdml import missing_physics

    missing = missing_physics(design)
    if missing:
        raise InputError(design.path, missing[0].split()[0].strip("[]"),
                         "the geant4 engine does not model " + ", ".join(missing) + " yet (docs/geant4.md)")


def default_workers(photons: int) -> int:
    """Workers for a run: one per core (at most MAX_WORKERS), fewer for few photons."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cores, MAX_WORKERS, photons // PHOTONS_PER_WORKER))


def trace_gdml_photons(design, gdml, photons: int, seed: int, first_photon: int = 0,
                       workers: int | None = None) -> tuple[TraceResult, dict]:
    """Trace `photons` photons through the trap in `gdml`; the result and per-photon arrays.

    Returns
    -------
    (TraceResult, dict)
        The dict holds per-photon ``outcome`` (int8, the OUT_* codes of the
        other engines), ``nref`` (reflections), ``sensor`` (detecting sensor
        or -1), ``end`` (where it ended, `app_codes.END_NAMES`), ``steps``.

    Raises
    ------
    InputError
        Geant4 (geant4-pybind) is not installed: one line saying what to install.
    Geant4Failed
        A worker did not finish (the message names its log).
    """
    runtime.require()
    require_modelled(design)
    if photons < 1:
        raise ValueError(f"expected photons >= 1, got {photons}")
    gdml = Path(gdml).resolve()
    if not gdml.is_file():
        from pipeline.errors import InputError

        raise InputError(str(gdml), None, "no such GDML file")
    scene = Scene.from_design(design)
    start = time.perf_counter()
    workers = default_workers(photons) if workers is None else max(1, min(int(workers), photons))
    edges = np.linspace(0, photons, workers + 1).astype(np.int64)
    env = runtime.worker_environment(gdml)
    with tempfile.TemporaryDirectory(prefix="pipeline-geant4-") as tmp:
        tmp = Path(tmp)
        procs = []
        for w in range(workers):
            lo, hi = int(edges[w]), int(edges[w + 1])
            first = first_photon + lo
            np.savez(tmp / f"photons{w}.npz", **start_photons(scene, hi - lo, seed, first))
            req = {"gdml": str(gdml), "photons": str(tmp / f"photons{w}.npz"), "seed": int(seed),
                   "first_photon": int(first), "max_reflections": int(scene.max_reflections),
                   "out": str(tmp / f"out{w}.npz")}
            (tmp / f"request{w}.json").write_text(json.dumps(req), encoding="utf-8")
            logf = open(tmp / f"worker{w}.log", "wb")
            procs.append((subprocess.Popen([sys.executable, "-m", "pipeline.geant4.worker",
                                            str(tmp / f"request{w}.json")],
                                           stdout=logf, stderr=subprocess.STDOUT, env=env), logf))
        failed = None
        try:
            for w, (proc, logf) in enumerate(procs):
                rc = proc.wait()
                logf.close()
                if rc != 0 and failed is None:
                    failed = (w, rc)
        finally:                         # interrupted: leave no worker running
            for proc, logf in procs:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
                logf.close()
        parts = []
        if failed is None:
            parts = [dict(np.load(tmp / f"out{w}.npz")) for w in range(workers)]
        else:
            w, rc = failed
            text = (tmp / f"worker{w}.log").read_text(encoding="utf-8", errors="replace")
            kept = Path(tempfile.gettempdir()) / f"pipeline-geant4-worker-{os.getpid()}.log"
            kept.write_text(text, encoding="utf-8")
            last = [line for line in text.splitlines() if line.strip()][-1:] or ["(no output)"]
            raise Geant4Failed(f"geant4: worker {w} on {gdml} exited {rc}: {last[0].strip()} "
                               f"(log: {kept})")
    per_photon = {k: np.concatenate([p[k] for p in parts]) for k in ("outcome", "nref", "sensor", "end", "steps")}
    n_sensors = int(parts[0]["sensors"])
    timings = {"init_s": max(float(p["init_s"]) for p in parts),
               "beam_s": max(float(p["beam_s"]) for p in parts),
               "import_s": max(float(p["import_s"]) for p in parts)}
    extra = {"gdml": str(gdml), "workers": int(workers),
             "irregular": int(sum(int(p["irregular"]) for p in parts)), "geant4_timings_s": timings}
    seconds = time.perf_counter() - start
    if hasattr(trace_result, "Tally"):           # results with fates (several sensors, where photons go)
        tally = trace_result.Tally(n_sensors, scene.max_reflections)
        per_photon["fate"] = fate_codes(per_photon)
        tally.add(per_photon["fate"], per_photon["nref"], per_photon["steps"])
        result = tally.result("geant4", int(seed), seconds)
        result.extra.update(extra)
    else:
        counts = trace_result.outcome_counts(per_photon["outcome"], per_photon["nref"], scene.max_reflections)
        result = TraceResult(engine="geant4", photons=int(photons), segments=int(per_photon["steps"].sum()),
                             seed=int(seed), seconds=seconds, **counts, extra=extra)
    return result, per_photon


def fate_codes(per_photon: dict) -> np.ndarray:
    """Each photon's fate code in `pipeline.trace.interaction`'s numbering, from the worker's outcome.

    outcome (detected, absorbed, lost at the cap, escaped) and where it ended
    (`app_codes.END_NAMES`): a photon that escaped after entering the window
    left through it; one absorbed is counted on the kind of volume it ended on.
    """
    from pipeline.geant4.app_codes import END_CODES, OUT_ABSORBED, OUT_DETECTED, OUT_ESCAPED, OUT_LIMIT
    from pipeline.trace import interaction as fx

    outcome, end, sensor = per_photon["outcome"], per_photon["end"], per_photon["sensor"]
    fate = np.full(outcome.shape, -1, np.int64)
    fate[outcome == OUT_DETECTED] = fx.DETECTED + sensor[outcome == OUT_DETECTED]
    fate[outcome == OUT_LIMIT] = fx.LOST_AT_CAP
    escaped = outcome == OUT_ESCAPED
    fate[escaped] = np.where(end[escaped] == END_CODES["window"], fx.ESCAPED_WINDOW, fx.ESCAPED_GAP)
    absorbed = outcome == OUT_ABSORBED
    for kind, code in (("reflector", fx.ABSORBED_REFLECTOR), ("walls", fx.ABSORBED_WALLS),
                       ("window", fx.ABSORBED_WINDOW), ("sensor", fx.ABSORBED_SENSORS),
                       ("guide", fx.ABSORBED_GUIDE), ("escaped", fx.ESCAPED_GAP)):
        fate[absorbed & (end == END_CODES[kind])] = code
    if (fate < 0).any():
        raise RuntimeError(f"{int((fate < 0).sum())} photons have no fate")
    return fate


def trace_gdml(design, gdml, photons: int, seed: int, first_photon: int = 0,
               workers: int | None = None) -> TraceResult:
    """Trace `photons` photons through the trap in `gdml` (see `trace_gdml_photons`)."""
    return trace_gdml_photons(design, gdml, photons, seed, first_photon, workers)[0]


def write_trap(design, reflector, path) -> Path:
    """Write the trap.gdml of `design` with `reflector` (a Heightfield or a closed mesh) at `path`."""
    from pipeline.atomic import write_bytes
    from pipeline.geometry.gdml import (DICHROIC_SUFFIX, dichroic_table, heightfield_trap_gdml, is_dichroic,
                                        trap_gdml)

    if hasattr(reflector, "z") and hasattr(reflector, "x"):
        data = heightfield_trap_gdml(design, reflector)
    else:
        data = trap_gdml(design, np.asarray(reflector.vertices), np.asarray(reflector.faces))
    if is_dichroic(design):
        write_bytes(Path(path).with_suffix(DICHROIC_SUFFIX), dichroic_table(design))
    write_bytes(path, data)
    return Path(path)


def trace_geant4(design, reflector, photons: int, seed: int, first_photon: int = 0,
                 workers: int | None = None) -> TraceResult:
    """Trace a heightfield or a closed mesh (box frame, mm) in Geant4, through a trap.gdml of its own.

    The trap.gdml is written to a temporary folder with the same writer
    `pipeline shape` uses, and Geant4 reads it back.
    """
    runtime.require()
    require_modelled(design)
    with tempfile.TemporaryDirectory(prefix="pipeline-trap-") as tmp:
        gdml = write_trap(design, reflector, Path(tmp) / "trap.gdml")
        return trace_gdml(design, gdml, photons, seed, first_photon, workers)
