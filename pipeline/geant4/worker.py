"""A Geant4 worker process: `python -m pipeline.geant4.worker REQUEST.json`.

The request names the GDML, the photons (an npz of origins, directions and
polarisations), the seed, the first photon's id and the reflection cap, and
where to write the per-photon outcomes (an npz).  One process per run:
Geant4 allows one run manager per process, keeps global stores, and prints
to stdout; a worker keeps all of that away from the caller.  Geant4's
output goes to this process's stdout, which the caller keeps as a log.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    with open(argv[0], encoding="utf-8") as fh:
        req = json.load(fh)
    t0 = time.perf_counter()
    from pipeline.geant4 import app      # imports Geant4 (the environment is set by the caller)

    import_s = time.perf_counter() - t0
    with np.load(req["photons"]) as f:
        photons = {k: f[k] for k in ("origins", "dirs", "polarisations")}
    out = app.run(req["gdml"], photons, int(req["seed"]), int(req["first_photon"]),
                  int(req["max_reflections"]))
    out["import_s"] = np.float64(import_s)
    np.savez(req["out"], **out)
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
