"""Tolerance analysis (issue 12): a resonance loses under a 0.5 mm offset, a plane does not; terraces
are terraces; `pipeline tolerance` on STL, 3MF and STEP parts; verify's check; the model on meshes and
heightfields agrees."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import helpers_verify as hv
from pipeline.cli.main import main
from pipeline.design import load_design
from pipeline.geometry.export_mesh import print_transform
from pipeline.surface_io import Heightfield, load_surface
from pipeline.tolerance import model as tm
from pipeline.tolerance.analysis import analyse
from pipeline.tolerance.settings import ToleranceSettings
from pipeline.tolerance.stairs import build_axis, build_heights, terraces
from pipeline.trace.surface_mesh import heightfield_mesh

ROOT = Path(__file__).resolve().parents[1]
#: The default optimiser's arapuca-parallel result (main e7a4190, seed 1): 0.915, a multi-bounce resonance.
RESONANCE = Path(__file__).parent / "data" / "arapuca-parallel-resonance.npz"
#: Only a z offset of +-0.5 mm (the issue's), one step per side.
OFFSETS = ToleranceSettings(photons=20_000, samples=0, steps=1, offset=0.5, tilt=0.0, warp=0.0, layer=0.0,
                            diffuse=0.0, reflectivity=1.0)


def _offsets(design, hf):
    mesh = heightfield_mesh(hf)
    doc = analyse(design, mesh, print_transform(mesh, "shell")[0], settings=OFFSETS)
    return doc, {c["value"]: c for c in doc["cases"]}


def test_resonance_loses_under_half_a_millimetre_and_a_plane_does_not():
    design = load_design(ROOT / "designs" / "arapuca-parallel.toml")
    box = design.box
    doc, by = _offsets(design, load_surface(RESONANCE, box.width, box.depth, box.height))
    assert doc["nominal"]["efficiency"] > 0.85
    for value in (-0.5, 0.5):   # measured: -9.4 % and -6.3 % of 0.913 (28 and 21 paired standard errors)
        c = by[value]
        assert c["relative_change"] < -0.03 and c["difference"] < -5 * c["difference_stderr"], (value, c)
    # a plane in the middle of the isotropic cell (clear of the sensor's top edge at 10.5 mm, below
    # which it covers the sensor, and of the wall tops at 15 mm, above which light leaves over them)
    iso = load_design(ROOT / "designs" / "arapuca-isotropic.toml")
    doc, by = _offsets(iso, Heightfield.flat(box.width, box.depth, 12.0, 16, 16))
    for value in (-0.5, 0.5):
        c = by[value]
        assert abs(c["difference"]) < 3 * c["difference_stderr"] and abs(c["relative_change"]) < 0.05, (value, c)


def test_paired_errors_are_the_spread_of_per_photon_differences():
    from pipeline.tolerance.paired import paired_difference

    rng = np.random.default_rng(4)
    a = rng.random(10_000) < 0.6
    b = a.copy()
    flip = rng.random(a.size) < 0.05
    b[flip] = ~b[flip]
    mean, err = paired_difference(b, a)
    d = b.astype(float) - a.astype(float)
    assert mean == pytest.approx(d.mean())
    assert err == pytest.approx(d.std(ddof=1) / np.sqrt(d.size))
    assert err < 0.5 * np.hypot(a.std(), b.std()) / np.sqrt(a.size)   # far below unpaired


def _tilted_plane(n=9):
    return Heightfield.from_function(20.0, 20.0, n, n, lambda X, Y: 5.0 + 0.1 * X + 0.03 * Y)


def test_terraces_are_treads_and_risers_of_the_layer():
    hf = _tilted_plane()
    mesh = heightfield_mesh(hf)
    T = print_transform(mesh, "shell")[0]
    layer = 0.2
    v, f = terraces(mesh.vertices, mesh.faces, T, layer)
    axis = build_axis(T)
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(n, axis=1)
    cos = np.abs(n @ axis) / (2 * area)
    tread = cos > 1 - 1e-9
    riser = cos < 1e-9
    assert np.all(tread | riser)                                   # nothing else
    s = build_heights(tri[tread].reshape(-1, 3), T)
    assert np.allclose(s / layer, np.round(s / layer), atol=1e-9)  # treads on whole layers
    # the treads cover the face's shadow along the axis exactly; the risers are one layer tall
    projected = 0.5 * np.abs(np.cross(mesh.triangles[:, 1] - mesh.triangles[:, 0],
                                      mesh.triangles[:, 2] - mesh.triangles[:, 0]) @ axis).sum()
    assert area[tread].sum() == pytest.approx(projected, rel=1e-9)
    span = build_heights(tri[riser].reshape(-1, 3), T).reshape(-1, 3)
    assert np.allclose(span.max(axis=1) - span.min(axis=1), layer)
    # a plane lying on a layer boundary is its own terrace
    flat = heightfield_mesh(Heightfield.flat(20.0, 20.0, 6.0, 5, 5))
    v2, f2 = terraces(flat.vertices, flat.faces, print_transform(flat, "shell")[0], 0.25)
    assert np.allclose(v2[:, 2], 6.0) and len(f2) == len(flat.faces)


def test_mesh_and_heightfield_models_agree():
    design = load_design(ROOT / "designs" / "arapuca-parallel.toml")
    box = design.box
    hf = Heightfield.from_function(box.width, box.depth, 17, 13, lambda X, Y: 8 + 0.02 * X - 0.01 * Y)
    mesh = heightfield_mesh(hf)
    s = ToleranceSettings()
    warp = tm.warp_field(s, design, 1, 5)
    X, Y = np.meshgrid(hf.x, hf.y)
    assert np.abs(warp(X, Y)).max() <= 1 + 1e-12
    for p in (tm.Perturbation(offset=0.3), tm.Perturbation(warp=0.3, warp_index=1),
              tm.Perturbation(tilt_x=0.3, tilt_y=-0.2, offset=-0.1)):
        on_grid = tm.perturb_heights(hf.z[None], hf.x, hf.y, p, design, warp)[0]
        moved, _ = tm.mount_mesh(mesh.vertices, p, design, warp)
        # the mesh's nodes move sideways by (z - H) sin(tilt) at most: compare heights there
        sideways = 15 * np.sin(np.radians(0.3))
        slope = 0.03
        assert np.allclose(moved[:, 2], on_grid.ravel(), atol=slope * sideways + 1e-9), p


def test_layers_on_a_heightfield_round_the_build_height():
    z = np.array([[0.31, 0.49, 10.0]])
    q = tm.quantise_heights(z, 0.2, 18.0)
    assert np.allclose(q, [[0.4, 0.4, 10.0]])


@pytest.fixture(scope="module")
def part(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tolerance-part")
    design_path, design = hv.make_part(folder)
    return folder, design_path, design


def test_cli_on_stl_3mf_and_step_parts(part, tmp_path, capsys):
    folder, design_path, _ = part
    docs = {}
    for fmt in ("stl", "3mf", "step"):
        rc = main(["tolerance", str(design_path), "--mesh", str(folder / f"reflector.{fmt}"), "--photons",
                   "2000", "--samples", "3", "--out", str(tmp_path / fmt), "--json"])
        out, err = capsys.readouterr()
        assert rc == 0, err
        doc = json.loads(out)
        assert json.loads((tmp_path / fmt / "tolerance.json").read_text()) == doc
        for key in ("nominal", "cases", "p5", "median", "worst"):
            assert key in doc
        for c in doc["cases"]:
            assert {"kind", "value", "efficiency", "stderr"} <= set(c)
        assert doc["print_direction"]["source"].endswith("print_copy.transform")
        assert len(doc["samples"]) == 3 and doc["worst"] <= doc["p5"] <= doc["median"]
        docs[fmt] = doc
    # the focusing paraboloid: a parallel beam straight onto terraces comes straight back
    layer = [c for c in docs["stl"]["cases"] if c["kind"] == "layer"]
    assert layer and all(c["efficiency"] == 0.0 for c in layer)
    n = {fmt: d["nominal"]["efficiency"] for fmt, d in docs.items()}
    assert n["stl"] > 0.95 and abs(n["3mf"] - n["stl"]) <= 2 / 2000 and abs(n["step"] - n["stl"]) < 0.02


def test_verify_runs_the_analysis_and_its_check_names_the_case(part, tmp_path, capsys):
    folder, _, _ = part
    section = "\n[tolerance]\nphotons = 1000\nsamples = 2\nsteps = 1\nlayer = 0.0\nmin_efficiency = {m}\n"
    for m, rc_expected in ((0.5, 0), (0.999, 1)):
        design_path = hv.write_design(tmp_path / f"m{m}")
        design_path.write_text(design_path.read_text() + section.format(m=m))
        rc = main(["verify", str(design_path), "--mesh", str(folder / "reflector.stl"), "--out",
                   str(tmp_path / f"m{m}"), "--json"])
        out, err = capsys.readouterr()
        doc = json.loads(out)
        assert rc == rc_expected, err
        assert doc["tolerance"]["nominal"]["photons"] == 1000 and doc["tolerance"]["cases"]
        check = doc["checks"]["tolerance"]
        assert check["pass"] is (rc_expected == 0)
        if rc_expected:
            assert "tolerance" in doc["failures"] and "FAILED tolerance" in err
            failing = [f["case"] for f in check["failing"]]
            assert any(name.startswith("warp") for name in failing), failing   # the warp costs it 6-9 %
    # the report draws efficiency against each tolerance from verify.json's analysis
    from pipeline.report import build_report

    report = build_report(load_design(design_path), tmp_path / f"m{m}")
    assert (tmp_path / f"m{m}" / "tolerance.png").is_file() and "## Tolerances" in report.read_text()
    # a threshold whose analysis is off (photons = 0): the check did not run, and that is no PASS
    design_path = hv.write_design(tmp_path / "off")
    design_path.write_text(design_path.read_text() + "\n[tolerance]\nphotons = 0\nmin_efficiency = 0.5\n")
    rc = main(["verify", str(design_path), "--mesh", str(folder / "reflector.stl"), "--out",
               str(tmp_path / "off"), "--json"])
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert rc == 1 and doc["pass"] is False and "tolerance" not in doc
    assert doc["checks"]["tolerance"]["pass"] is None and doc["checks"]["tolerance"]["status"] == "not run"
    assert "NOT RUN tolerance" in err and "photons = 0" in err
    # no [tolerance] section: no analysis, no check
    design = load_design(hv.write_design(tmp_path / "plain"))
    from pipeline.verify.stage import verify

    doc = verify(design, folder / "reflector.stl", 500, out_dir=tmp_path / "plain")
    assert "tolerance" not in doc and "tolerance" not in doc["checks"]


def test_the_check_holds_every_case_and_the_p5_to_its_thresholds():
    from pipeline.tolerance.analysis import check

    def case(kind, value, eff, diff_err):
        return {"kind": kind, "value": value, "unit": "mm", "efficiency": eff, "stderr": 0.002,
                "difference": eff - 0.9, "difference_stderr": diff_err}

    doc = {"nominal": {"efficiency": 0.9, "stderr": 0.002},
           "cases": [case("offset", -0.3, 0.80, 0.003), case("offset", 0.3, 0.895, 0.003),
                     case("warp", 0.3, 0.805, 0.004)],
           "samples": [{"efficiency": e, "stderr": 0.002, "difference_stderr": 0.003} for e in
                       (0.7, 0.85, 0.86, 0.88)], "p5": 0.7225}
    assert check(doc, ToleranceSettings(), 3.0) is None                       # no threshold: no check
    loss = check(doc, ToleranceSettings(max_loss=0.1), 3.0)   # 10 % of 0.9 = 0.09, + 3 x paired error
    assert [f["case"] for f in loss["failing"]] == ["offset -0.3 mm", "p5 of 4 random parts"]
    assert loss["pass"] is False and loss["limit"] == pytest.approx(0.81) and loss["value"] == 0.7225
    low = check(doc, ToleranceSettings(min_efficiency=0.7), 3.0)
    assert low["pass"] is True and low["failing"] == []


def test_tolerance_bad_input_exits_2(part, tmp_path, capsys):
    folder, design_path, _ = part
    for argv, key in ((["--photons", "0"], "--photons"), (["--samples", "-1"], "--samples")):
        rc = main(["tolerance", str(design_path), "--mesh", str(folder / "reflector.stl"), *argv])
        _, err = capsys.readouterr()
        assert rc == 2 and key in err and len(err.strip().splitlines()) == 1
    # a geometry.json whose print transform is not a rigid motion: one line naming the key
    import shutil

    shutil.copy(folder / "reflector.stl", tmp_path / "reflector.stl")
    geometry = json.loads((folder / "geometry.json").read_text())
    geometry["print_copy"]["transform"] = [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    (tmp_path / "geometry.json").write_text(json.dumps(geometry))
    rc = main(["tolerance", str(design_path), "--mesh", str(tmp_path / "reflector.stl")])
    _, err = capsys.readouterr()
    assert rc == 2 and "print_copy.transform" in err and not (tmp_path / "tolerance.json").exists()
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"not a mesh")
    rc = main(["tolerance", str(design_path), "--mesh", str(bad)])
    _, err = capsys.readouterr()
    assert rc == 2 and "bad.stl" in err and not (tmp_path / "tolerance.json").exists()
