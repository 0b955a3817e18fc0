"""Is Geant4 here, and the offline environment its worker processes run in.

geant4-pybind asks (or, with CI=true, tries) to download Geant4's datasets on
import unless `GEANT4_DATA_DIR` is set.  Optical physics needs none of them;
only G4NuclideTable insists that `$G4ENSDFSTATEDATA/ENSDFSTATE.dat` exists,
and an empty file satisfies it.  So a worker gets a data folder of our own
(in the user's cache) holding that one empty file, unless the user already
points Geant4 at real datasets.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

from pipeline.errors import InputError

#: The distribution that provides Geant4, and what to tell a user who lacks it.
DISTRIBUTION = "geant4-pybind"
INSTALL_HINT = "pip install 'reflector-pipeline[geant4]' (geant4-pybind)"


def missing() -> str | None:
    """None when geant4-pybind can be imported; else why not (without importing it)."""
    if importlib.util.find_spec("geant4_pybind") is None:
        return f"{DISTRIBUTION} is not installed"
    return None


def require(source: str = "command line", key: str | None = "--engine") -> None:
    """Raise the one-line InputError (exit 2) that says what to install, when Geant4 is missing."""
    why = missing()
    if why:
        raise InputError(source, key, f"geant4: {why}; install it with {INSTALL_HINT}")


def data_dir() -> Path:
    """Our minimal Geant4 data folder (created on first use): an empty ENSDFSTATE.dat.

    In the user's cache (XDG_CACHE_HOME, else ~/.cache); in the temporary
    folder when that cannot be written.
    """
    import tempfile

    bases = [Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"), Path(tempfile.gettempdir())]
    for base in bases:
        root = base / "reflector-pipeline" / "geant4-data"
        try:
            (root / "ENSDFSTATE").mkdir(parents=True, exist_ok=True)
            (root / "ENSDFSTATE" / "ENSDFSTATE.dat").touch(exist_ok=True)
            return root
        except OSError:
            continue
    raise OSError(f"cannot create a Geant4 data folder under {' or '.join(map(str, bases))}")


def worker_environment(gdml: str | Path | None = None) -> dict:
    """The environment of a worker process: ours, plus the data folders Geant4 needs offline.

    With `gdml`: G4DICHROICDATA names the dichroic table written beside it
    (trap.dichroic next to trap.gdml), which Geant4 reads when it builds a
    dichroic surface.
    """
    env = dict(os.environ)
    if gdml is not None:
        from pipeline.geometry.gdml import DICHROIC_SUFFIX

        table = Path(gdml).with_suffix(DICHROIC_SUFFIX)
        if table.is_file():
            env["G4DICHROICDATA"] = str(table)
    if "GEANT4_DATA_DIR" not in env:
        root = data_dir()
        env["GEANT4_DATA_DIR"] = str(root)
        env.setdefault("G4ENSDFSTATEDATA", str(root / "ENSDFSTATE"))
    return env
