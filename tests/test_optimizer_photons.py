"""The GA sees new photons every generation, the same photons for every individual of one.

Each generation's individuals share one photon seed (common random numbers:
they are compared on the same photons), and every generation draws new
ones, so an elite re-evaluated next generation meets photons it has not
been selected on (a lucky draw does not stay on top).  Recorded from the
real evaluator the optimiser calls.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pipeline.design import load_design
from pipeline.ga.evaluate import LocalEvaluator
from pipeline.ga.run import optimize
from pipeline.trace.scene import Scene

from ga_helpers import tiny_design


class RecordingEvaluator(LocalEvaluator):
    """The real local evaluator, remembering the seed and population size of every call."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.calls = []

    def samples(self, zs, seed, *args, **kwargs):   # (photons, guides: whatever the optimiser passes on)
        self.calls.append((int(seed), int(np.shape(zs)[0])))
        return super().samples(zs, seed, *args, **kwargs)


def test_every_ga_generation_draws_new_photons_for_all_its_individuals(tmp_path):
    design = load_design(tiny_design(tmp_path, generations=5))
    design = design.replace(ga=dataclasses.replace(design.ga, optimizer="ga"))
    s = design.surface
    x, y = np.linspace(0.0, design.box.width, s.nx), np.linspace(0.0, design.box.depth, s.ny)
    evaluator = RecordingEvaluator(Scene.from_design(design), x, y, design.ga.photons, design.ga.batches)
    optimize(design, tmp_path / "out", evaluator=evaluator)
    generations = [call for call in evaluator.calls if call[1] == design.ga.population]
    assert len(generations) == design.ga.generations + 1      # one call per generation, whole population
    seeds = [seed for seed, _ in generations]
    assert len(set(seeds)) == len(seeds), seeds                # a new photon stream every generation
