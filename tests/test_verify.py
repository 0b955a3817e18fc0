"""Verification stage: a good part passes; punched, drilled, thin and shifted parts fail by name."""

from __future__ import annotations

import json

import pytest

import helpers_verify as hv
from pipeline.cli.main import main
from pipeline.design import load_design
from pipeline.verify.stage import verify

REQUIRED = ("efficiency", "stderr", "photons", "claimed_efficiency", "claimed_stderr", "z", "checks", "pass")


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    folder = tmp_path_factory.mktemp("good")
    design_path, design = hv.make_part(folder)
    return folder, design_path, design


def _cli(capsys, *argv):
    rc = main(["verify", *map(str, argv)])
    out, err = capsys.readouterr()
    return rc, out, err


def test_good_part_passes_and_writes_verify_json(good, capsys):
    folder, design_path, _ = good
    rc, out, err = _cli(capsys, design_path, "--mesh", folder / "reflector.stl", "--json")
    assert rc == 0, err
    doc = json.loads(out)
    for key in REQUIRED:
        assert key in doc
    assert doc["pass"] is True and doc["failures"] == []
    for name, ch in doc["checks"].items():
        assert {"value", "limit", "pass"} <= set(ch), name
        assert ch["pass"] in (True, None), name
    assert doc["photons"] == 4000
    assert doc["claimed_efficiency"] == pytest.approx(
        json.loads((folder / "surface.json").read_text())["efficiency"])
    assert doc["checks"]["genus"]["value"] == 4                     # the four mounting holes
    assert doc["checks"]["holes"]["pass"] is True
    assert doc["checks"]["overhang"]["supports_allowed"] is True    # shell back: needs supports
    on_disk = json.loads((folder / "verify.json").read_text())
    assert on_disk["efficiency"] == doc["efficiency"]
    f = doc["fates"]   # where every re-traced photon went
    assert f["photons"] == doc["photons"] and f["detected"]["total"] == doc["detected"]
    assert (f["detected"]["total"] + sum(f["escaped"].values()) + sum(f["absorbed"].values())
            + f["lost_at_cap"]) == doc["photons"]
    geometry = json.loads((folder / "geometry.json").read_text())["efficiency"]
    for face in ("optimised", "smoothed"):
        assert geometry[face]["fates"]["photons"] == geometry[face]["photons"]
    assert "note" not in geometry["difference"]      # a part that passes has no loss to explain


def test_step_part_passes(good, tmp_path):
    folder, _, design = good
    doc = verify(design, folder / "reflector.step", out_dir=tmp_path)
    assert doc["format"] == "step"
    assert doc["pass"], doc["failures"]
    geo = json.loads((folder / "geometry.json").read_text())
    assert doc["checks"]["volume"]["value"] == pytest.approx(geo["volume_mm3"], rel=2e-3)
    assert (tmp_path / "verify.json").is_file()


def _defect(good, tmp_path, mesh):
    folder, _, design = good
    return verify(design, hv.save_stl(mesh, tmp_path / "reflector.stl"))


def test_punched_hole_fails_watertight(good, tmp_path, capsys):
    folder, design_path, _ = good
    mesh = hv.punched(hv.load_stl(folder / "reflector.stl"))
    path = hv.save_stl(mesh, tmp_path / "reflector.stl")
    rc, out, err = _cli(capsys, design_path, "--mesh", path)
    assert rc == 1
    assert "FAILED watertight" in err
    doc = json.loads((tmp_path / "verify.json").read_text())
    assert {"watertight", "covers_window"} <= set(doc["failures"])
    assert doc["checks"]["watertight"]["value"] > 0


def test_drilled_hole_fails_genus_and_window(good, tmp_path):
    doc = _defect(good, tmp_path, hv.drilled(hv.load_stl(good[0] / "reflector.stl")))
    assert doc["checks"]["watertight"]["pass"] is True
    assert doc["checks"]["genus"]["value"] == 5
    assert {"genus", "covers_window"} <= set(doc["failures"])


def test_shifted_part_fails_box_frame(good, tmp_path):
    doc = _defect(good, tmp_path, hv.shifted(hv.load_stl(good[0] / "reflector.stl"), 5.0))
    assert "inside_box" in doc["failures"] and "holes" in doc["failures"]
    assert doc["checks"]["inside_box"]["value"] == pytest.approx(5.0, abs=0.01)


def test_part_below_window_fails(good, tmp_path):
    mesh = hv.load_stl(good[0] / "reflector.stl")
    mesh.apply_translation([0.0, 0.0, -4.0])
    doc = _defect(good, tmp_path, mesh)
    assert "inside_box" in doc["failures"] and "covers_window" in doc["failures"]


def test_too_thin_part_fails_min_wall(tmp_path):
    # the geometry stage allows 0.5 mm (its own min_wall 0.4); the printer needs 0.8
    design_path, design = hv.make_part(tmp_path, geometry="thickness = 0.5\nmin_wall = 0.4")
    doc = verify(design, tmp_path / "reflector.stl")
    assert doc["failures"] == ["min_wall"]
    ch = doc["checks"]["min_wall"]
    assert ch["limit"] == 0.8 and ch["value"] == pytest.approx(0.5, abs=0.02)


def test_efficiency_short_of_claim_fails(good, tmp_path):
    folder, _, design = good
    claim = tmp_path / "surface.json"
    claim.write_text(json.dumps({"efficiency": 1.0, "stderr": 0.0, "photons": 10}))
    mesh = hv.drilled(hv.load_stl(folder / "reflector.stl"), centre=(10.0, 10.0), radius=3.0)
    doc = verify(design, hv.save_stl(mesh, tmp_path / "reflector.stl"), claim=claim)
    assert "efficiency" in doc["failures"]
    assert doc["z"] < -3


def test_flat_back_needs_no_supports(tmp_path):
    _, design = hv.make_part(tmp_path, geometry='back = "flat"', verify='supports = "no"')
    doc = verify(design, tmp_path / "reflector.stl")
    assert doc["pass"], doc["failures"]
    assert doc["checks"]["overhang"]["value"] <= 1e-6


def test_shell_without_supports_fails_overhang(good, tmp_path):
    folder, _, design = good
    design = design.replace(verify=design.verify.__class__(photons=1000, supports="no"))
    doc = verify(design, folder / "reflector.stl", out_dir=tmp_path)
    assert doc["failures"] == ["overhang"]
    assert doc["checks"]["overhang"]["value"] > 45


def test_printer_too_small_fails(good, tmp_path):
    folder, _, design = good
    design = design.replace(verify=design.verify.__class__(photons=1000, printer_volume=(30.0, 30.0, 30.0)))
    doc = verify(design, folder / "reflector.stl", out_dir=tmp_path)
    assert doc["failures"] == ["printer_volume"]


@pytest.mark.parametrize("name,data", [("garbage.stl", b"\x00garbage" * 7),
                                       ("garbage.step", b"ISO-10303-21;\nnot really\n"),
                                       ("missing.stl", None)])
def test_bad_input_exits_2_one_line(good, tmp_path, capsys, name, data):
    path = tmp_path / name
    if data is not None:
        path.write_bytes(data)
    rc, out, err = _cli(capsys, good[1], "--mesh", path)
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and str(path) in err
    assert not (tmp_path / "verify.json").exists()


def test_bad_photons_exit_2(good, capsys):
    rc, _, err = _cli(capsys, good[1], "--mesh", good[0] / "reflector.stl", "--photons", "0")
    assert rc == 2 and "--photons" in err


def test_bad_claim_file_exit_2(good, tmp_path, capsys):
    bad = tmp_path / "surface.json"
    bad.write_text("{not json")
    rc, _, err = _cli(capsys, good[1], "--mesh", good[0] / "reflector.stl", "--claim", bad, "--out", tmp_path)
    assert rc == 2 and "surface.json" in err
    assert not (tmp_path / "verify.json").exists()


def test_engines_agree_on_exported_paraboloid(tmp_path):
    """Kernel on the part's optical face vs Embree on the exported part, on the same photons:
    within the rounding bounds of `pipeline.tolerances.PAIRED` (an uncreased face: the kernel's
    grid is the part's triangles)."""
    from pipeline.geometry.stage import build_part
    from pipeline.tolerances import PAIRED
    from pipeline.trace.kernel import trace_heightfield
    from pipeline.trace.result import binomial_stderr
    from pipeline.trace.scene import Scene
    from pipeline.verify.retrace import retrace

    design = load_design(hv.write_design(tmp_path))
    part = build_part(design, hv.paraboloid())
    assert part.trace_refine == 1 and not part.creased
    n = 40_000
    early = PAIRED.early_reflections + 1
    for kind in ("parallel", "isotropic"):
        d = design.replace(source=design.source.__class__(kind=kind))
        k = trace_heightfield(Scene.from_design(d), part.smoothed_heightfield, n, seed=12)
        m = retrace(d, part.mesh, n, seed=12)
        assert abs(m.detected - k.detected) <= PAIRED.detected(n), (kind, k.detected, m.detected)
        assert abs(int(m.histogram[:early].sum()) - int(k.histogram[:early].sum())) <= PAIRED.early(n)
        assert m.escaped == 0
    assert binomial_stderr(k.detected, n) > 0          # the isotropic case is not trivial