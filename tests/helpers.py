"""Small shared fixtures: scenes, surfaces and design files for the tests."""

from __future__ import annotations

import numpy as np

from pipeline.surface_io import Heightfield
from pipeline.trace.scene import Scene, SceneSensor

#: The paraboloid antenna of the foundation issue: a 100 x 100 mm window, a
#: 6 x 6 mm sensor at its centre, z = f - r^2 / (4 f) with f = 40 mm (the
#: smallest round f whose paraboloid stays above the window at the corners,
#: r = 70.7 mm needs f > 35.4 mm), box 40 mm tall.
ANTENNA_F = 40.0


def antenna_scene(source: str = "parallel") -> Scene:
    return Scene(100.0, 100.0, 40.0, (SceneSensor("window", (47.0, 53.0, 47.0, 53.0)),), source)


def paraboloid(n: int = 128, f: float = ANTENNA_F, width: float = 100.0) -> Heightfield:
    c = width / 2
    return Heightfield.from_function(width, width, n, n,
                                     lambda X, Y: f - ((X - c) ** 2 + (Y - c) ** 2) / (4 * f))


def arapuca_scene(source: str = "isotropic", face: str = "x0") -> Scene:
    """protoDUNE-like cell: 100 x 80 mm window, 15 mm walls, 6 x 6 mm SiPM."""
    if face == "window":
        rect = (47.0, 53.0, 37.0, 43.0)
    else:
        rect = (37.0, 43.0, 4.5, 10.5)   # x0: (y, z) centred at (40, 7.5)
    return Scene(100.0, 80.0, 15.0, (SceneSensor(face, rect),), source)


def random_smooth(seed: int, n: int = 64, width: float = 100.0, depth: float = 80.0,
                  mean: float = 10.0, amplitude: float = 3.0, modes: int = 4) -> Heightfield:
    """A GA-like individual: a few random low Fourier modes around `mean` mm."""
    rng = np.random.default_rng(seed)
    x = np.linspace(0, width, n)
    y = np.linspace(0, depth, n)
    X, Y = np.meshgrid(x, y)
    z = np.zeros_like(X)
    for kx in range(modes):
        for ky in range(modes):
            a, phx, phy = rng.normal(), rng.uniform(0, 2 * np.pi), rng.uniform(0, 2 * np.pi)
            z += a * np.cos(np.pi * kx * X / width + phx) * np.cos(np.pi * ky * Y / depth + phy)
    z = mean + amplitude * z / np.abs(z).max()
    return Heightfield(x, y, z)


def ga_like_surface(design, n: int, seed: int) -> Heightfield:
    """A GA output's look-alike: 8 x 8 random Fourier modes, 10 +- 4 mm, clipped into (0.5, H]."""
    from pipeline.ga.chromosome import FourierChromosome

    box = design.box
    chrom = FourierChromosome(n, n, 8)
    rng = np.random.default_rng(seed)
    genes = rng.normal(0.0, 1.0, chrom.size) / (1.0 + chrom.levels) ** 1.5
    z = chrom.decode(genes)
    z = 10.0 + 4.0 * (z - z.mean()) / np.abs(z - z.mean()).max()
    z = np.clip(z, 0.5, box.height)
    return Heightfield(np.linspace(0, box.width, n), np.linspace(0, box.depth, n), z)


MINIMAL_DESIGN = """\
name = "test-cell"

[box]
width = 100.0
depth = 80.0
height = 15.0

[sensor]
face = "x0"
center = [40.0, 7.5]
size = [6.0, 6.0]

[source]
kind = "isotropic"

[optics]
max_reflections = 50
reflectivity = { reflector = 1.0, walls = 1.0, window = 1.0 }
"""


def write_design(tmp_path, text: str = MINIMAL_DESIGN, name: str = "design.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


#: A 30 x 24 x 10 mm cell, a 3 mm SiPM on the wall x = 0, a parallel beam: the small
#: design the CLI, run/check and machine-error tests take end to end. Tests append the
#: sections they need (`small_cell(name) + "[geometry]..."`).
SMALL_CELL = """\
name = "{name}"
[box]
width = 30.0
depth = 24.0
height = 10.0
[sensor]
face = "x0"
center = [12.0, 4.0]
size = [3.0, 3.0]
[source]
kind = "parallel"
"""


def small_cell(name: str) -> str:
    """SMALL_CELL named `name` (a design file's text)."""
    return SMALL_CELL.format(name=name)


def benchmark_module(name: str):
    """A script of benchmarks/ imported as a module (the scripts are not a package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
