"""The designs of benchmarks/outside_zoo are valid designs that say how they lie outside the zoo.

`benchmarks/outside_zoo.py` runs each through `pipeline run` and takes the
table's "outside the zoo" column from the file's first line; a design that
does not load would only show up there as a failed run, an hour later.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.design import load_design

DESIGNS = sorted((Path(__file__).resolve().parents[1] / "benchmarks" / "outside_zoo").glob("*.toml"))
PREFIX = "# Outside the zoo: "


def test_there_are_designs_to_run():
    assert len(DESIGNS) >= 26


@pytest.mark.parametrize("path", DESIGNS, ids=[p.stem for p in DESIGNS])
def test_each_design_loads_and_says_how_it_lies_outside_the_zoo(path):
    design = load_design(path)
    first = path.read_text(encoding="utf-8").splitlines()[0]
    assert first.startswith(PREFIX) and len(first) > len(PREFIX) + 10, first
    assert design.name == f"outside-{path.stem}"
