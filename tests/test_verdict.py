"""One verdict rule: exit 0 only when every check that applies ran and passed.

A check that could not run is named and makes the verdict "incomplete"
(exit 1), unless the user skipped it by name (`--skip CHECK`).
"""

from __future__ import annotations

import json
import shutil

import pytest

import helpers_verify as hv
from pipeline.cli.main import main
from pipeline.verdict import FAIL, INCOMPLETE, NOT_RUN, PASS, SKIPPED, check_skips, summarise, verdict
from pipeline.verify.report_json import CHECKS


@pytest.mark.parametrize("states, expected", [
    ([PASS, PASS], PASS),
    ([PASS, SKIPPED], PASS),
    ([PASS, NOT_RUN], INCOMPLETE),
    ([NOT_RUN, FAIL], FAIL),
    ([SKIPPED, NOT_RUN, PASS], INCOMPLETE),
    ([], PASS),
])
def test_the_rule(states, expected):
    assert verdict(states) == expected


def test_summary_names_each_state():
    checks = {"a": {"pass": True}, "b": {"pass": None, "skipped": "no claim"}, "c": {"pass": False},
              "d": {"pass": None, "status": SKIPPED}}
    assert summarise(checks) == {"verdict": FAIL, "failures": ["c"], "not_run": ["b"], "skipped": ["d"]}


def test_unknown_skip_is_bad_input():
    from pipeline.errors import InputError

    assert check_skips(["a", "a"], ["a", "b"]) == ("a",)
    with pytest.raises(InputError, match="unknown check 'z'"):
        check_skips(["z"], ["a", "b"])


@pytest.fixture(scope="module")
def bare_part(tmp_path_factory):
    """An exported part alone: no surface.json, no geometry.json, no print copy beside it."""
    made = tmp_path_factory.mktemp("made")
    design_path, _ = hv.make_part(made)
    bare = tmp_path_factory.mktemp("bare")
    shutil.copy(made / "reflector.stl", bare / "reflector.stl")
    return design_path, made, bare


def _verify(capsys, *argv):
    rc = main(["verify", *map(str, argv)])
    out, err = capsys.readouterr()
    return rc, out, err


def test_verify_without_claims_is_incomplete_not_pass(bare_part, capsys):
    design, _, bare = bare_part
    rc, out, err = _verify(capsys, design, "--mesh", bare / "reflector.stl")
    assert rc == 1
    doc = json.loads((bare / "verify.json").read_text())
    assert doc["verdict"] == INCOMPLETE and doc["pass"] is False and doc["failures"] == []
    assert doc["not_run"] == ["efficiency", "engines_agree", "overhang"]
    assert "PASS" not in out and "INCOMPLETE" in out
    for name in doc["not_run"]:
        assert f"NOT RUN {name}" in err
        assert doc["checks"][name]["status"] == NOT_RUN


def test_verify_skipped_by_name_passes_and_says_so(bare_part, capsys):
    design, _, bare = bare_part
    rc, out, err = _verify(capsys, design, "--mesh", bare / "reflector.stl", "--json", "--skip", "efficiency",
                           "--skip", "engines_agree", "--skip", "overhang")
    assert rc == 0, err
    doc = json.loads(out)
    assert doc["verdict"] == PASS and doc["pass"] is True
    assert doc["skipped"] == ["efficiency", "engines_agree", "overhang"] and doc["not_run"] == []
    assert doc["checks"]["overhang"]["status"] == SKIPPED


def test_verify_with_its_claims_runs_every_check(bare_part, capsys):
    design, made, _ = bare_part
    rc, out, err = _verify(capsys, design, "--mesh", made / "reflector.stl", "--json")
    assert rc == 0, err
    doc = json.loads(out)
    # the names --skip takes are the checks verify makes (tolerance: only for a [tolerance] threshold)
    assert tuple(doc["checks"]) == tuple(c for c in CHECKS if c != "tolerance")
    assert {c["status"] for c in doc["checks"].values()} == {PASS}
    assert doc["verdict"] == PASS and doc["not_run"] == doc["skipped"] == doc["failures"] == []


def test_a_failed_check_fails_even_with_others_skipped(bare_part, capsys, tmp_path):
    design, made, _ = bare_part
    text = open(design).read().replace("[verify]\n", "[verify]\nmin_wall = 5.0\n")
    strict = tmp_path / "strict.toml"
    strict.write_text(text)
    rc, out, err = _verify(capsys, strict, "--mesh", made / "reflector.stl", "--out", tmp_path,
                           "--skip", "overhang")
    assert rc == 1 and "FAILED min_wall" in err
    doc = json.loads((tmp_path / "verify.json").read_text())
    assert doc["verdict"] == FAIL and doc["failures"] == ["min_wall"] and doc["skipped"] == ["overhang"]


def test_verify_unknown_skip_is_exit_2_nothing_written(bare_part, capsys, tmp_path):
    design, made, _ = bare_part
    rc, _, err = _verify(capsys, design, "--mesh", made / "reflector.stl", "--out", tmp_path, "--skip", "colour")
    assert rc == 2 and "unknown check 'colour'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "verify.json").exists()


def test_a_tolerance_threshold_not_run_is_incomplete_unless_skipped(bare_part, capsys, tmp_path):
    # issue 12's check under the same rule: a threshold whose analysis is off did not run
    design, made, _ = bare_part
    off = tmp_path / "off.toml"
    off.write_text(design.read_text() + "\n[tolerance]\nphotons = 0\nmin_efficiency = 0.5\n")
    rc, out, err = _verify(capsys, off, "--mesh", made / "reflector.stl", "--out", tmp_path, "--json")
    doc = json.loads(out)
    assert rc == 1 and doc["verdict"] == INCOMPLETE and doc["not_run"] == ["tolerance"], err
    rc, out, err = _verify(capsys, off, "--mesh", made / "reflector.stl", "--out", tmp_path, "--json",
                           "--skip", "tolerance")
    doc = json.loads(out)
    assert rc == 0 and doc["verdict"] == PASS and doc["skipped"] == ["tolerance"], err
    assert doc["checks"]["tolerance"]["status"] == SKIPPED
