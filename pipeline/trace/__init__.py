"""The photon tracers of the trap and what they share.

- `kernel`: the fast numba heightfield tracer the optimiser uses.
- `mesh`: the general Embree triangle-mesh engine the verification stage uses.
- `interaction`: the physics of a hit, written once and called by both.
- `sources`: the photons, from a counter-based stream keyed on (seed, photon).
- `scene`: the box, the sensors and the optics as numbers.

Both engines take a `Scene`, draw their photons with `sources`, and hand
every hit to `interaction.interact`; they share no intersection code.
"""

from __future__ import annotations

import hashlib
from pathlib import Path


def _drop_stale_numba_caches() -> None:
    """Delete this package's numba caches when any of its sources changed.

    numba's ``cache=True`` keys a compiled function on its own file only: a
    kernel in kernel.py that inlines `interaction.interact` (or reads a
    constant of scene.py) would keep its old machine code after an edit to
    interaction.py alone.  So the caches live and die with a digest of every
    source of the package.
    """
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(here.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    cache = here / "__pycache__"
    stamp = cache / "numba-sources.sha256"
    value = digest.hexdigest()
    try:
        if stamp.read_text() == value:
            return
    except OSError:
        pass
    try:
        for stale in cache.glob("*.nb[ic]"):
            stale.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        stamp.write_text(value)
    except OSError:
        pass  # a read-only install: numba caches elsewhere, and its sources do not change


_drop_stale_numba_caches()
