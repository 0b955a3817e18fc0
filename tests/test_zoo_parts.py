"""The zoo compares parts with parts (benchmarks/design_zoo.py, `summarize_parts`).

A baseline's surface is only clipped into the box, not held to the slope and
curvature limits ours searches within, so its surface efficiency can belong
to a shape the geometry stage refuses.  The part comparison must count a
refused baseline as no part, and a baseline never shaped by its surface.
"""

from __future__ import annotations

import numpy as np
import pytest

from helpers import benchmark_module


@pytest.fixture(scope="module")
def zoo():
    return benchmark_module("design_zoo")


def _doc(ours_surface, ours_part, baselines, shaped):
    methods = {"ours": {"efficiency": ours_surface}}
    methods |= {m: {"efficiency": e, "violation": 1.0} for m, e in baselines.items()}
    return {"family": "isotropic-window", "table": {"name": "zoo-isotropic-window-9"}, "methods": methods,
            "part": {"shape_exit": 0, "verify_exit": 0, "part_efficiency": ours_part},
            "baseline_parts": shaped}


def test_a_refused_baseline_is_no_part_and_an_unshaped_one_counts_by_its_surface(zoo):
    refused = {"shape_exit": 1, "verify_exit": None}
    doc = _doc(0.058, 0.057, {"cma": 0.064, "ngopt": 0.052}, {"cma": refused})
    lines = zoo.summarize_parts([doc])
    row = next(line for line in lines if line.startswith("| zoo-isotropic-window-9"))
    # cma's surface (0.064) is above ours, but it has no part: the best part is ngopt's surface
    assert "0.0520 (ngopt)" in row and "cma refused" in row
    assert f"| {0.057 / 0.052:.3f} |" in row


def test_a_shaped_baseline_counts_by_its_part_not_its_surface(zoo):
    shaped = {"cma": {"shape_exit": 0, "verify_exit": 0, "part_efficiency": 0.0601}}
    doc = _doc(0.058, 0.057, {"cma": 0.064, "ngopt": 0.052}, shaped)
    family = zoo.summarize_parts([doc])[-1]
    assert family.startswith("| isotropic-window | 1 |")
    assert f"| {0.057 / 0.0601:.3f} |" in family


def test_held_to_the_limits_a_steeper_baseline_part_is_no_part_and_an_unshaped_one_counts_by_its_surface(zoo):
    within = {"max_slope_deg": 48.0, "min_radius_mm": 3.0, "violation": 0.0}
    steep = {"max_slope_deg": 64.0, "min_radius_mm": 2.5, "violation": 0.8}
    shaped = {"cma": {"shape_exit": 0, "verify_exit": 0, "part_efficiency": 0.0721, "face": steep}}
    doc = _doc(0.071, 0.0702, {"cma": 0.0761, "ngopt": 0.069}, shaped)
    doc["part"]["face"] = within
    # as shaped, cma's steeper part (0.0721) is the best; held to the limits it is no part, and
    # ngopt's surface (not shaped: below ours) is the best
    as_shaped = next(line for line in zoo.summarize_parts([doc]) if line.startswith("| isotropic-window | 1 |"))
    assert f"| {0.0702 / 0.0721:.3f} |" in as_shaped
    lines = zoo.summarize_within_limits([doc])
    row = next(line for line in lines if line.startswith("| zoo-isotropic-window-9"))
    assert "0.0690 (ngopt)" in row and f"| {0.0702 / 0.069:.3f} |" in row and "cma 0.0721 (64, 2.5)" in row
    assert lines[-1].startswith("| isotropic-window | 1 |")
    assert zoo.within_limits(shaped["cma"]) == 0.0
    assert zoo.within_limits(doc["part"]) == 0.0702


def test_a_part_failing_verify_is_no_part(zoo):
    assert zoo.part_value({"shape_exit": 0, "verify_exit": 1, "part_efficiency": 0.9}) == 0.0
    assert zoo.part_value({"shape_exit": 0, "verify_exit": 0, "part_efficiency": 0.9}) == 0.9
    assert zoo.part_value(None) is None


def test_violations_is_zero_on_a_plane_and_positive_on_a_spike(zoo):
    from pipeline.design import design_from_dict

    table = {"name": "spike", "box": {"width": 60.0, "depth": 40.0, "height": 20.0},
             "sensor": {"face": "window", "center": [30.0, 20.0], "size": [6.0, 6.0]},
             "source": {"kind": "isotropic"}}
    design = design_from_dict(table, "spike")
    plane = np.full((1, 32, 32), 10.0)
    spike = plane.copy()
    spike[0, 0, 0] = 20.0
    v = zoo.violations(design, np.concatenate([plane, spike]))
    assert v[0] == 0.0 and v[1] > 0.0


def test_force_reruns_only_the_methods_asked_for(zoo, tmp_path, monkeypatch):
    # `--force --methods ours` re-runs ours (and re-shapes it) and keeps every baseline's
    # result: it once dropped them all, so the tables lost their baselines
    table = zoo.generate_zoo(2)[4][1]                 # a parallel-wall design
    calls = []

    def plane_at(height):
        def run(design, out):
            calls.append(height)
            s = design.surface
            return np.full((s.ny, s.nx), height), 7
        return run

    monkeypatch.setattr(zoo, "RUNNERS", {"ours": plane_at(5.0), "plane": plane_at(3.0)})
    zoo.run_design("parallel-wall", table, ["ours", "plane"], tmp_path, force=False, shape=False)
    monkeypatch.setattr(zoo, "RUNNERS", {"ours": plane_at(4.0), "plane": plane_at(3.0)})
    doc = zoo.run_design("parallel-wall", table, ["ours"], tmp_path, force=True, shape=False)
    assert calls == [5.0, 3.0, 4.0]                  # the plane was not run again
    assert set(doc["methods"]) == {"ours", "plane"}
    assert np.load(tmp_path / table["name"] / "ours.npy").max() == 4.0


def test_a_design_whose_baselines_have_not_run_yet_is_left_out_of_the_part_tables(zoo):
    # `--methods ours` on a fresh folder: ours' part and no baseline (was a ValueError traceback)
    lonely = _doc(0.058, 0.057, {}, {})
    lonely["part"]["face"] = {"max_slope_deg": 30.0, "min_radius_mm": 9.0, "violation": 0.0}
    other = _doc(0.058, 0.057, {"ngopt": 0.052}, {})
    other["table"] = {"name": "zoo-isotropic-window-8"}
    other["part"]["face"] = lonely["part"]["face"]
    lines = zoo.summarize_parts([lonely, other])
    assert not any(line.startswith("| zoo-isotropic-window-9") for line in lines)
    assert any(line.startswith("| zoo-isotropic-window-8") for line in lines)
    assert any(line.startswith("| isotropic-window | 1 |") for line in lines)
    within = zoo.summarize_within_limits([lonely, other])
    assert not any(line.startswith("| zoo-isotropic-window-9") for line in within)


def test_the_run_seed_reaches_every_method_and_only_the_search_photons(zoo, tmp_path, monkeypatch):
    # `--run-seed R`: every method sees R as the design's ga.seed (ours' --seed), the
    # baselines draw their search photons from it, the final photons stay the same, and
    # seed 1 is the zoo's first run
    table = zoo.generate_zoo(2)[8][1]                 # an isotropic-window design: a plane catches light
    seen = []

    def record(design, out):
        seen.append(design.ga.seed)
        s = design.surface
        return np.full((s.ny, s.nx), 0.6 * design.box.height), 1

    monkeypatch.setattr(zoo, "RUNNERS", {"ours": record, "plane": record})
    third = zoo.run_design("isotropic-window", table, ["ours", "plane"], tmp_path / "r3", False, False, run_seed=3)
    first = zoo.run_design("isotropic-window", table, ["ours", "plane"], tmp_path / "r1", False, False)
    assert seen == [3, 3, 1, 1]
    final = third["methods"]["ours"]["efficiency"]
    assert final > 0 and first["methods"]["ours"]["efficiency"] == final
    monkeypatch.undo()

    from pipeline.trace.kernel import trace_population

    design = zoo.on_ours_grid(zoo.design_from_dict(table, table["name"]))
    first = zoo.Generic(design)
    zs = np.full((2, first.y.size, first.x.size), 0.6 * first.H)
    want = trace_population(first.scene, first.x, first.y, zs, zoo.PHOTONS, 1001).efficiency
    assert want.min() > 0
    assert np.array_equal(first.fitness_of_heights(zs), want)
    again = zoo.Generic(design.replace(ga=zoo.dataclasses.replace(design.ga, seed=2)))
    assert not np.array_equal(again.fitness_of_heights(zs), want)


def test_run_seeds_compare_each_method_by_its_mean_over_the_seeds(zoo):
    # seed 1: NGOpt ahead (0.09 against 0.08); seed 2: ours ahead (0.10 against 0.07).
    # Over both, ours 0.09 against NGOpt's 0.08: ahead by the means, 0.889 at worst by one seed
    def doc(ours, ngopt, plane):
        methods = {"ours": {"efficiency": ours}, "ngopt": {"efficiency": ngopt}, "plane": {"efficiency": plane}}
        return {"family": "lambertian-wall", "table": {"name": "zoo-lambertian-wall-1"}, "methods": methods}

    text = zoo.summarize_run_seeds({1: [doc(0.08, 0.09, 0.05)], 2: [doc(0.10, 0.07, 0.06)]})
    row = next(line for line in text.splitlines() if line.startswith("| zoo-lambertian-wall-1 |"))
    assert "| 0.0900 (0.0800-0.1000) |" in row and "| 1.125 (ngopt) |" in row and "0.889, 1.429" in row
    family = next(line for line in text.splitlines() if line.startswith("| lambertian-wall |"))
    assert family == "| lambertian-wall | 1 | 1.125 | 1.125 | 1.159 | 0.889 |"


def test_run_seeds_hold_every_part_to_the_limits_before_taking_the_means(zoo):
    # NGOpt's part leads on seed 1 but breaks the slope limit on seed 2 (counts 0 there):
    # by the means within the limits the plane (not shaped: its surface) is the best baseline
    def doc(ours, ngopt, ngopt_violation, plane):
        face = {"max_slope_deg": 40.0, "min_radius_mm": 5.0, "violation": 0.0}
        part = {"shape_exit": 0, "verify_exit": 0, "part_efficiency": ours, "face": face}
        methods = {"ours": {"efficiency": ours}, "ngopt": {"efficiency": ngopt}, "plane": {"efficiency": plane}}
        ngopt_part = dict(part, part_efficiency=ngopt, face=dict(face, violation=ngopt_violation))
        return {"family": "lambertian-wall", "table": {"name": "zoo-lambertian-wall-1"}, "methods": methods,
                "part": part, "baseline_parts": {"ngopt": ngopt_part}}

    text = zoo.summarize_run_seeds({1: [doc(0.08, 0.09, 0.0, 0.05)], 2: [doc(0.10, 0.09, 2.0, 0.06)]})
    within = text[text.index("parts held to the limits"):].splitlines()
    row = next(line for line in within if line.startswith("| zoo-lambertian-wall-1 |"))
    assert row == ("| zoo-lambertian-wall-1 | 0.0900 (0.0800-0.1000) | 0.0550 (plane: 0.0500-0.0600) | "
                   "1.636 | 0.889, 1.667 |")
    assert "| lambertian-wall | 1 | 1.636 | 1.636 | 1.278 | 0.889 |" in within
