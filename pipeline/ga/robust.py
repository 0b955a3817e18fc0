"""The robust objective (`[ga] objective = "robust"`): the expected efficiency of the printed, mounted part.

An evaluator wrapper: it takes the heightfields every optimizer asks for
and returns their fitness on M paired batches, as any `Evaluator` does, so
the portfolio, the GA and pycma use it unchanged.  Batch m of a request is
one random part drawn from the tolerance model (`[tolerance]`,
`pipeline.tolerance.model.random_parts`): the same part for every
individual of the request (common random numbers), each heightfield
perturbed as that part is (z offset, tilts about the mounting plane's
centre, a smooth warp; layers as quantised heights when
`[tolerance] robust_layers` asks) and traced with the reflector's finish as
built (its diffuse fraction and reflectivity) on the part's own photons,
``photons / M`` of them.  The fitness -- the mean over the batches -- is
therefore the mean efficiency over parts drawn from the tolerance bands:
the light a batch of such parts collects, per part.

Why the mean and not a low quantile: the mean is what a detector of many
cells collects; it keeps the optimisers' statistics honest (each batch is
an unbiased sample, so the sign test, the races and the photon doubling
work as they do on the nominal objective), and a quantile of ten parts
would be their worst or second worst, the noisiest estimate there is and
one an optimiser learns to game.  A resonance that loses most of its light
a few tenths of a millimetre away has a low mean, so the mean already
prefers the broad optimum.  New parts are drawn for every request (from
its seed), so no optimiser can tune itself to a fixed set of parts.

Cost: the same photons per evaluation as the nominal objective (M parts x
photons / M), in M tracer calls instead of one.
"""

from __future__ import annotations

import numpy as np

from pipeline.ga.evaluate import Evaluator
from pipeline.tolerance import model as tm

#: Spawn key of a part's photon seed under the request's seed.
KEY_PHOTONS = 7


def _seed(seed: int, *key: int) -> int:
    return int(np.random.SeedSequence(seed, spawn_key=key).generate_state(1, np.uint32)[0])


def tolerance_settings(design):
    """The design's `[tolerance]`, or its defaults."""
    from pipeline.tolerance.analysis import settings_of

    return settings_of(design)


def robust_part(p: tm.Perturbation, settings) -> tm.Perturbation:
    """What the robust objective perturbs of part `p`: its mounting and warp, and its layers
    only when `robust_layers` asks (the finish goes into the scene)."""
    from dataclasses import replace

    return replace(p, layer=p.layer if settings.robust_layers else 0.0, diffuse=None, reflectivity=None)


def as_built_scene(design, scene):
    """`scene` with the reflector's finish of `[tolerance]` (never better than the design's)."""
    s = tolerance_settings(design)
    return tm.as_built(scene, tm.Perturbation(diffuse=s.diffuse, reflectivity=s.reflectivity))


class RobustEvaluator(Evaluator):
    """Fitness = efficiency over random parts of the tolerance model, one part per batch.

    Parameters
    ----------
    design : Design
        Its box, `[tolerance]` (or the defaults) and floor.
    inner : Evaluator
        Traces the perturbed heightfields; it should trace the as-built scene
        (`as_built_scene`; `make_robust_evaluator` builds one so).  Its own
        batches are summed.
    batches : int
        M: parts per request (default: the design's ``ga.batches``).
    """

    def __init__(self, design, inner: Evaluator, batches: int | None = None):
        batches = int(design.ga.batches if batches is None else batches)
        super().__init__(inner.scene, inner.x, inner.y, design.ga.photons, batches)
        self.design, self.inner = design, inner
        self.settings = tolerance_settings(design)

    def on_grid(self, x, y) -> "RobustEvaluator":
        """On another grid, its inner evaluator too (a part's tilts and warp are applied on the grid)."""
        twin = super().on_grid(x, y)
        twin.inner = self.inner.on_grid(x, y)
        return twin

    def parts(self, seed: int) -> list[tm.Perturbation]:
        """The request's M random parts (a pure function of its seed)."""
        return [robust_part(p, self.settings) for p in tm.random_parts(self.settings, self.batches, seed)]

    def heights(self, zs: np.ndarray, part: tm.Perturbation, seed: int, design=None) -> np.ndarray:
        """Heightfields ``(P, ny, nx)`` as part `part` of the request seeded `seed` has them
        (`design`: the evaluator's, or one whose light guide the portfolio moved)."""
        design = self.design if design is None else design
        warp = tm.warp_field(self.settings, design, part.warp_index, seed) if part.warp else None
        return tm.perturb_heights(zs, self.x, self.y, part, design, warp)

    def known_batches(self, first: int, photons: int) -> np.ndarray:
        """Batch m is part m on its own stream: a shorter request's batch m is its first photons."""
        return np.arange(self.batches)

    def detected(self, zs, seed, photons, scene=None, first=0):
        per_part = photons // self.batches
        # `first`: each part's first first // M photons, a shorter request's batch of the part
        skip = first // self.batches
        if per_part < self.inner.batches:
            raise ValueError(f"expected at least {self.inner.batches} photons per part, got {per_part} "
                             f"({photons} photons over {self.batches} parts)")
        design = self.design
        if scene is not None and scene.guide is not None and self.design.guide is not None:
            # [ga] guide: `samples` hands the as-built scene with the guide moved; a perturbed
            # part is kept above that guide, not the design's
            from pipeline.ga.guide import design_with_guide

            design = design_with_guide(self.design, scene.guide.bottom)
        out = np.empty((zs.shape[0], self.batches), dtype=np.int64)
        for m, part in enumerate(self.parts(seed)):
            det = self.inner.detected(self.heights(zs, part, seed, design), _seed(seed, KEY_PHOTONS, m),
                                      per_part, scene, first=skip)
            out[:, m] = np.asarray(det).sum(axis=1)
        return out

    def close(self) -> None:
        self.inner.close()


def make_robust_evaluator(design, x, y, workers: int = 1, scheduler: str | None = None) -> RobustEvaluator:
    """The robust objective of `design` on grid (x, y): an evaluator of the as-built scene, wrapped."""
    from pipeline.ga.evaluate import make_evaluator
    from pipeline.trace.scene import Scene

    scene = as_built_scene(design, Scene.from_design(design))
    ga = design.ga
    inner = make_evaluator(scene, x, y, ga.photons // ga.batches, 1, workers=workers, scheduler=scheduler)
    return RobustEvaluator(design, inner, ga.batches)


def model_fingerprint(design) -> dict:
    """What of the tolerance model the robust objective depends on (for the checkpoint)."""
    import dataclasses

    s = dataclasses.asdict(tolerance_settings(design))
    keys = ("offset", "tilt", "warp", "warp_degree", "diffuse", "reflectivity", "robust_layers")
    return {k: s[k] for k in keys} | ({"layer": s["layer"]} if s["robust_layers"] else {})
