"""The `surface.npz` artifact: a heightfield on a rectilinear grid (DESIGN.md).

`x (nx,)` runs from 0 to width and `y (ny,)` from 0 to depth, strictly
increasing, first and last nodes on the walls; `z (ny, nx)` heights with
0 < z <= height, float64, mm.  Any grid size is accepted.
"""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.atomic import write_with
from pipeline.errors import InputError

#: How far (mm) the first/last grid nodes may sit from the walls.
WALL_TOLERANCE_MM = 1e-6


@dataclass(frozen=True)
class Heightfield:
    """A reflector heightfield in the box frame.

    Attributes
    ----------
    x : (nx,) float64, mm
    y : (ny,) float64, mm
    z : (ny, nx) float64, mm; ``z[j, i]`` is the height at ``(x[i], y[j])``.
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray

    @classmethod
    def flat(cls, width: float, depth: float, height: float, nx: int = 2, ny: int = 2):
        x = np.linspace(0.0, width, nx)
        y = np.linspace(0.0, depth, ny)
        return cls(x, y, np.full((ny, nx), float(height)))

    @classmethod
    def from_function(cls, width: float, depth: float, nx: int, ny: int, f):
        """Sample z = f(X, Y) on a uniform nx x ny grid."""
        x = np.linspace(0.0, width, nx)
        y = np.linspace(0.0, depth, ny)
        X, Y = np.meshgrid(x, y)
        return cls(x, y, np.asarray(f(X, Y), dtype=np.float64))


def validate_heightfield(hf: Heightfield, width: float, depth: float, height: float,
                         source: str = "<surface>") -> Heightfield:
    """Check a heightfield against the box; return it as contiguous float64 arrays.

    Raises
    ------
    InputError
        Naming the array (``x``, ``y`` or ``z``) and what is wrong.
    """
    x = np.ascontiguousarray(hf.x, dtype=np.float64)
    y = np.ascontiguousarray(hf.y, dtype=np.float64)
    z = np.ascontiguousarray(hf.z, dtype=np.float64)
    for name, arr, extent in (("x", x, width), ("y", y, depth)):
        if arr.ndim != 1 or arr.size < 2:
            raise InputError(source, name, f"expected a 1-D array of at least 2 nodes, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise InputError(source, name, "contains NaN or infinite values")
        if not np.all(np.diff(arr) > 0):
            raise InputError(source, name, "must be strictly increasing")
        if abs(arr[0]) > WALL_TOLERANCE_MM or abs(arr[-1] - extent) > WALL_TOLERANCE_MM:
            raise InputError(source, name,
                             f"must run from 0 to {extent:g} mm (the walls), got {arr[0]:g} .. {arr[-1]:g}")
    x[0], x[-1], y[0], y[-1] = 0.0, width, 0.0, depth
    if z.shape != (y.size, x.size):
        raise InputError(source, "z", f"expected shape (ny, nx) = ({y.size}, {x.size}), got {z.shape}")
    if not np.all(np.isfinite(z)):
        raise InputError(source, "z", "contains NaN or infinite values")
    if z.min() <= 0.0 or z.max() > height + WALL_TOLERANCE_MM:
        raise InputError(source, "z",
                         f"heights must lie in (0, {height:g}] mm, got {z.min():g} .. {z.max():g}")
    return Heightfield(x, y, np.minimum(z, height))


def load_surface(path: str | Path, width: float, depth: float, height: float) -> Heightfield:
    """Read `surface.npz` and validate it against the box."""
    source = str(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("x", "y", "z") if k not in data.files]
            if missing:
                raise InputError(source, missing[0], "missing array (surface.npz needs x, y, z)")
            hf = Heightfield(data["x"], data["y"], data["z"])
    except FileNotFoundError:
        raise InputError(source, None, "no such surface file") from None
    except InputError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise InputError(source, None, f"not a readable .npz file ({exc})") from None
    return validate_heightfield(hf, width, depth, height, source)


def save_surface(path: str | Path, hf: Heightfield) -> None:
    """Write `surface.npz` atomically (x, y, z as float64)."""
    def writer(tmp: Path) -> None:
        buf = io.BytesIO()
        np.savez(buf, x=np.asarray(hf.x, np.float64), y=np.asarray(hf.y, np.float64),
                 z=np.asarray(hf.z, np.float64))
        tmp.write_bytes(buf.getvalue())
    write_with(path, writer)
