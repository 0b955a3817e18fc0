"""Tiny GA problems for the tests (a few seconds each)."""

from __future__ import annotations

from pathlib import Path

TINY = """\
name = "tiny-{kind}"
[box]
width = 100.0
depth = 80.0
height = {height}
[sensor]
face = "{face}"
center = [{cu}, {cv}]
size = [6.0, 6.0]
[source]
kind = "{kind}"
[surface]
nx = 16
ny = 16
modes = 4
[ga]
optimizer = "{optimizer}"
evaluations = {evaluations}
population = {population}
generations = {generations}
photons = {photons}
batches = 5
retrace_photons = 4000
seed = {seed}
"""


def tiny_design(tmp_path: Path, *, kind: str = "parallel", face: str = "window",
                optimizer: str = "portfolio", evaluations: int = 300,
                population: int = 12, generations: int = 3, photons: int = 200,
                seed: int = 1, name: str = "tiny.toml") -> Path:
    """Write a tiny design (16 x 16 grid, M = 5 batches) and return its path.

    The portfolio (the default optimizer) spends `evaluations`; the GA and
    CMA-ES (`optimizer`) run `population` x (`generations` + 1) on 49 FFT genes.
    """
    if face == "window":
        height, cu, cv = 50.0, 50.0, 40.0
    else:
        height, cu, cv = 15.0, 40.0, 7.5
    path = Path(tmp_path) / name
    path.write_text(TINY.format(kind=kind, face=face, height=height, cu=cu, cv=cv,
                                optimizer=optimizer, evaluations=evaluations,
                                population=population, generations=generations,
                                photons=photons, seed=seed), encoding="utf-8")
    return path


def run_files(out: Path) -> dict[str, bytes]:
    """The deterministic outputs of a run folder, as bytes."""
    return {name: (Path(out) / name).read_bytes()
            for name in ("surface.npz", "surface.json", "initial.npz")}


def standin_tell(design, target, scale: float = 100.0, top: float = 0.5):
    """A tracer's stand-in: `tell(opt, request)` scoring closeness to the heights `target` (mm).

    Smooth, best at `target` (a number or a grid), the same on all M batches.
    """
    import numpy as np

    def tell(o, req):
        score = top - np.mean((req.heights - target) ** 2, axis=(1, 2)) / scale
        o.tell(np.repeat(score[:, None], design.ga.batches, axis=1))
    return tell


def assert_restored_portfolio_asks_the_same(design, x, y, inside, rng_seed: int = 3, steps: int = 6,
                                            tell=None, output=None):
    """Run a Portfolio until `inside(opt)`, checkpoint it, and check the restored twin asks the same.

    The tracer's stand-in is `tell` (default: `standin_tell`, best at a 9 mm plane); `output`:
    the portfolio's output grid.
    """
    import numpy as np

    from pipeline.ga.portfolio import Portfolio

    tell = tell or standin_tell(design, 9.0)

    opt = Portfolio(design, x, y, np.random.default_rng(rng_seed), output)
    while not inside(opt):
        assert not opt.stop()
        tell(opt, opt.ask())
    arrays, meta = opt.state()
    twin = Portfolio.restore(design, x, y, arrays, meta, output)
    for _ in range(steps):
        a, b = opt.ask(), twin.ask()
        assert np.array_equal(a.heights, b.heights) and (a.photons, a.seed, a.grid) == (b.photons, b.seed, b.grid)
        tell(opt, a)
        tell(twin, b)
