"""What fits on this machine: sizes that cannot fit are refused before any work starts.

A grid of 200,000 x 200,000 nodes or 10^11 photons held at once do not fit
in any machine's memory; without a check they hang (the chromosome is built
node by node) or die with a MemoryError deep inside numpy.  The commands
call these checks first, so the user gets one line (exit 3) naming the
setting, what it needs and what the machine has.

The estimates are lower bounds measured on the real code (peak resident
memory of the commands, `benchmarks/memory_use.py`): what the job needs at
least, so a job that would fit is never refused.  The tracers trace long runs
in batches, so a trace's photon count costs one batch (`photons_held`).
"""

from __future__ import annotations

import os
import resource
from pathlib import Path

from pipeline.errors import ResourceError

GB = 1e9

#: Peak memory per photon a trace holds at once (bytes), measured as the slope
#: of `pipeline trace`'s peak resident memory within one batch (kernel 15-18 B,
#: mesh engine 170-280 B); beyond a batch the memory stays flat.
BYTES_PER_PHOTON = {"kernel": 14, "mesh": 160, "geant4": 72}
#: (Geant4 is not batched and not measured: its bound is the start photons it
#: writes for its workers, origins, directions and polarisations, 9 float64 each.)
#: Memory per grid node of a heightfield the kernel traces (z, its triangles'
#: planes and bounds): `pipeline trace --surface` on 500^2 and 1500^2 grids, 120 B.
KERNEL_BYTES_PER_NODE = 120
#: The optimiser holds every individual's heights (8 B per node each) and
#: traces the population at once: 99-130 B per node per individual measured
#: (`pipeline optimize --generations 0`, 64^2 and 256^2 grids);
#: the bound below counts only the heights plus one traced individual.
HEIGHT_BYTES = 8
#: A population is traced at once on common photons: each individual's photons
#: hold an outcome code, a reflection count and a segment count (int8, int16,
#: int32: 7 B per photon per individual, `pipeline.trace.kernel.trace_population`).
POPULATION_BYTES_PER_PHOTON = 7
#: The geometry stage (`pipeline shape`): 2.5-3.6 kB per node of the input grid
#: measured (64^2 and 192^2 GA-like surfaces); the bound counts 2 kB.
GEOMETRY_BYTES_PER_NODE = 2_000


def _meminfo_available() -> int | None:
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _address_space_left() -> int | None:
    """RLIMIT_AS less the address space this process already uses (None: no limit)."""
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY:
        return None
    used = 0
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    used = int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return max(soft - used, 0)


def available_memory() -> int:
    """Bytes this process can still get: the machine's available memory, and its RLIMIT_AS."""
    found = [v for v in (_meminfo_available(), _address_space_left()) if v is not None]
    if not found:
        try:
            found.append(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (OSError, ValueError):
            return 1 << 62  # nothing to go by: do not refuse
    return min(found)


def _gb(nbytes: float) -> str:
    gb = nbytes / GB
    return f"{gb:,.0f} GB" if gb >= 10 else f"{gb:.2g} GB"


def require(nbytes: float, what: str, source: str, hint: str) -> None:
    """Refuse (`ResourceError`, exit 3) when `nbytes` exceeds the memory available."""
    have = available_memory()
    if nbytes > have:
        raise ResourceError(source, f"{what} needs at least {_gb(nbytes)} of memory; "
                            f"this machine has {_gb(have)} available", hint)


def photons_held(engine: str, photons: int) -> int:
    """How many photons an engine holds in memory at once: all of them, or one batch
    when the engine traces long runs in batches (a module-level ``BATCH``)."""
    import importlib

    if engine not in ("kernel", "mesh"):   # Geant4's workers get all their photons at once
        return int(photons)
    try:
        module = importlib.import_module(f"pipeline.trace.{engine}")
    except ImportError:
        return int(photons)
    batch = getattr(module, "BATCH", None)
    return int(min(photons, batch)) if isinstance(batch, int) and batch > 0 else int(photons)


def trace_bytes(engine: str, photons: int, nodes: int = 0) -> float:
    """Memory a trace needs at least: its photons held at once, and (kernel) the heightfield's nodes."""
    need = BYTES_PER_PHOTON.get(engine, BYTES_PER_PHOTON["mesh"]) * float(photons_held(engine, photons))
    if engine == "kernel":
        need += KERNEL_BYTES_PER_NODE * float(nodes)
    return need


def check_trace(engine: str, photons: int, nodes: int = 0, source: str = "command line",
                key: str = "--photons") -> None:
    """A trace of `photons` photons (and a heightfield of `nodes` grid nodes, kernel) fits."""
    require(trace_bytes(engine, photons, nodes), f"tracing {photons:,} photons at once ({engine} engine)",
            f"{source}: {key}" if key else source, f"use fewer photons ({key})")


def check_optimizer(design, source: str | None = None) -> None:
    """The optimiser's grid, population and photons fit (`[surface] nx, ny`, `[ga] population, photons`)."""
    from pipeline.ga.settings import grid_nodes

    ga = design.ga
    nx, ny = grid_nodes(design)
    source = source or design.path
    nodes = float(nx) * float(ny)
    need = nodes * (HEIGHT_BYTES * ga.population + KERNEL_BYTES_PER_NODE)
    require(need, f"a {nx} x {ny} grid for {ga.population} individuals", f"{source}: surface.nx, surface.ny",
            "use a coarser [surface] grid (64 x 64 is 1.6 mm on a 100 mm window)")
    check_trace("kernel", ga.retrace_photons, nodes, source, "ga.retrace_photons")
    need = POPULATION_BYTES_PER_PHOTON * float(ga.photons) * ga.population
    require(need, f"{ga.photons:,} photons for each of {ga.population} individuals", f"{source}: ga.photons",
            "evaluate on fewer photons (ga.photons); the final re-trace (ga.retrace_photons) takes the many")


def check_geometry(nodes: int, source: str) -> None:
    """The geometry stage can shape a surface of `nodes` grid nodes."""
    require(GEOMETRY_BYTES_PER_NODE * float(nodes), f"shaping a surface of {nodes:,} grid nodes",
            source, "resample the surface on a coarser grid")


def npz_array_shape(path: str | Path, name: str) -> tuple[int, ...] | None:
    """The shape of array `name` in an .npz file, read from its header only; None when unreadable.

    Lets a command refuse a surface too large to load before loading it.
    """
    import zipfile

    import numpy as np

    try:
        with zipfile.ZipFile(path) as zf, zf.open(f"{name}.npy") as fh:
            major, _ = np.lib.format.read_magic(fh)
            read = (np.lib.format.read_array_header_1_0 if major == 1
                    else np.lib.format.read_array_header_2_0)
            shape, _, _ = read(fh)
            return tuple(int(n) for n in shape)
    except Exception:  # noqa: BLE001 - the loader reports unreadable files properly
        return None


def surface_nodes(path: str | Path) -> int:
    """Grid nodes of a surface.npz (0 when its header cannot be read: the loader says why)."""
    shape = npz_array_shape(path, "z")
    if not shape:
        return 0
    n = 1
    for k in shape:
        n *= k
    return n
