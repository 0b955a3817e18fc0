"""Geant4 against the kernel and the mesh engine, on the committed designs and their exported parts.

All three engines start the same photons (our stream), so each comparison is
paired: the difference of their detections comes only from photons whose
fates differ, and its standard error is measured from blocks of photons.
Every agreement test also asserts that it would see a 2 % bias.  The scenes
are chosen so that this is affordable: the antenna's paraboloid detects
~100 % after one reflection; the ARAPUCA cells are compared photon for
photon; flat tops under a parallel beam have a known answer (nothing reaches
a wall sensor).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from pipeline.cli.main import main
from pipeline.design import load_design
from pipeline.geant4 import engine, runtime
from pipeline.surface_io import Heightfield, load_surface
from pipeline.trace.kernel import trace_heightfield
from pipeline.trace.mesh import MeshScene, trace_mesh
from pipeline.trace.scene import Scene

from helpers_geant4 import assert_agree_sharply, blocks_of, cpu_workers, needs_geant4

pytestmark = needs_geant4
DESIGNS = Path(__file__).resolve().parent.parent / "designs"
BLOCKS = 40          # kernel comparisons: photons in blocks of photons / BLOCKS
MESH_BLOCKS = 20     # mesh engine comparisons (each block is one trace_mesh call: ~0.2 s)
SEED = 11


def design(name):
    return load_design(DESIGNS / f"{name}.toml")


def optimised(d):
    return load_surface(DESIGNS / d.name / "surface.npz", d.box.width, d.box.depth, d.box.height)


def focused_paraboloid(d, f=45.0):
    """z = f - r^2 / (4 f) over the window sensor: every photon detected after one reflection."""
    cx, cy = d.sensor.center
    return Heightfield.from_function(d.box.width, d.box.depth, 64, 64,
                                     lambda X, Y: f - ((X - cx) ** 2 + (Y - cy) ** 2) / (4 * f))


def flat(d, z):
    return Heightfield.flat(d.box.width, d.box.depth, z, 9, 9)


def compare_with_kernel(d, hf, photons, folder):
    scene = Scene.from_design(d)
    g, pp = engine.trace_gdml_photons(d, engine.write_trap(d, hf, folder / "trap.gdml"), photons, SEED,
                                      workers=cpu_workers())
    k = trace_heightfield(scene, hf, photons, SEED)
    kb = blocks_of(lambda n, lo: trace_heightfield(scene, hf, n, SEED, first_photon=lo), photons,
                   photons // BLOCKS)
    return g, pp, k, kb


@pytest.mark.parametrize("name,photons", [("antenna", 20_000), ("arapuca-parallel", 4_000),
                                          ("arapuca-isotropic", 4_000)])
def test_geant4_agrees_with_the_kernel_on_the_optimised_designs(name, photons, tmp_path):
    d = design(name)
    g, pp, k, kb = compare_with_kernel(d, optimised(d), photons, tmp_path)
    assert_agree_sharply(g, pp, k, kb, len(pp["outcome"]) // BLOCKS)
    assert g.escaped == 0 and g.absorbed == 0                  # a closed mirror box
    assert g.detected + g.lost_limit == photons
    np.testing.assert_array_equal(g.histogram, k.histogram)    # reflections counted alike
    if name == "antenna":
        assert g.efficiency > 0.99


def test_geant4_agrees_with_the_kernel_on_a_flat_isotropic_cell(tmp_path):
    d = design("arapuca-isotropic")
    g, pp, k, kb = compare_with_kernel(d, flat(d, 10.5), 4_000, tmp_path)
    assert_agree_sharply(g, pp, k, kb, len(pp["outcome"]) // BLOCKS)


@pytest.mark.parametrize("name", ["arapuca-parallel", "antenna"])
def test_geant4_flat_top_parallel_beam_known_answer(name):
    # A parallel beam under a flat top bounces straight up and down: it never
    # reaches a wall sensor, nor a window sensor it did not start on.
    d = design(name)
    g = engine.trace_geant4(d, flat(d, 0.7 * d.box.height), 1_000, SEED, workers=1)
    assert g.detected == 0 and g.lost_limit == 1_000
    # two steps per reflection, and the photon is stopped on the second step of reflection cap + 1
    assert g.segments == 1_000 * 2 * (d.optics.max_reflections + 1)


def _antenna_with(**optics):
    d = design("antenna")
    r = dataclasses.replace(d.optics.reflectivity, **optics.pop("reflectivity", {}))
    sensor = dataclasses.replace(d.sensor, **optics.pop("sensor", {}))
    d = d.replace(optics=dataclasses.replace(d.optics, reflectivity=r))
    return d.replace(sensors=(sensor,)) if hasattr(d, "sensors") else d.replace(sensor=sensor)


def test_geant4_reflectivity_and_sensor_efficiency_as_defined():
    # the paraboloid brings ~all photons to the sensor after one reflection, so
    # efficiency = p1 * R (reflector) and p1 * e (sensor): Geant4's own draws
    # (a paraboloid of its own: the committed antenna reference is a multi-bounce surface)
    d0 = design("antenna")
    base = engine.trace_geant4(d0, focused_paraboloid(d0), 10_000, SEED, workers=cpu_workers())
    assert base.histogram[1] > 0.9 * 10_000
    one = base.histogram[1] / 10_000
    for changes, expected, n in (({"reflectivity": {"reflector": 0.9}}, 0.9, 10_000),
                                 ({"sensor": {"efficiency": 0.5}}, 0.5, 30_000)):
        d = _antenna_with(**changes)
        g = engine.trace_geant4(d, focused_paraboloid(d), n, SEED, workers=cpu_workers())
        p = expected * one
        se = np.sqrt(p * (1 - p) / n)
        assert abs(g.efficiency - p) <= 3 * se + base.histogram[2:].sum() / 10_000
        assert 3 * se < 0.02 * p                                        # sharp enough for a 2 % bias
        assert g.absorbed == pytest.approx((1 - expected) * n, abs=4 * np.sqrt(n * expected * (1 - expected)))


def test_geant4_same_seed_same_result_at_any_worker_count(tmp_path):
    d = _antenna_with(reflectivity={"reflector": 0.8, "walls": 0.8, "window": 0.8})
    hf = optimised(d)
    gdml = engine.write_trap(d, hf, tmp_path / "trap.gdml")
    a, pa = engine.trace_gdml_photons(d, gdml, 2_000, 5, workers=1)
    b, pb = engine.trace_gdml_photons(d, gdml, 2_000, 5, workers=2)
    np.testing.assert_array_equal(pa["outcome"], pb["outcome"])
    np.testing.assert_array_equal(pa["nref"], pb["nref"])
    # and photons 1000..1999 alone are the second half of the stream
    c, pc = engine.trace_gdml_photons(d, gdml, 1_000, 5, first_photon=1_000, workers=1)
    np.testing.assert_array_equal(pc["outcome"], pa["outcome"][1_000:])


def _shaped(name, out, **geometry):
    """A committed design's reference surface shaped (no STEP: not needed here), as pipeline shape does."""
    from pipeline.geometry.stage import shape

    d = design(name)
    d = d.replace(export=dataclasses.replace(d.export, step=False),
                  geometry=dataclasses.replace(d.geometry, **geometry))
    shape(d, optimised(d), out, source="surface.npz")
    return d, out


@pytest.fixture(scope="module")
def part(tmp_path_factory):
    return _shaped("arapuca-parallel", tmp_path_factory.mktemp("g4-part"))


@pytest.fixture(scope="module")
def antenna_part(tmp_path_factory):
    return _shaped("antenna", tmp_path_factory.mktemp("g4-antenna"), efficiency_photons=0)


@pytest.mark.parametrize("which,photons", [("part", 4_000), ("antenna_part", 4_800)])
def test_geant4_on_trap_gdml_agrees_with_the_mesh_engine_on_the_stl(which, photons, request):
    d, out = request.getfixturevalue(which)
    n = photons
    g, pp = engine.trace_gdml_photons(d, out / "trap.gdml", n, SEED, workers=cpu_workers())
    mesh = trimesh.load(out / "reflector.stl")
    ms = MeshScene.from_trimesh(mesh)
    scene = Scene.from_design(d)
    try:
        m = trace_mesh(scene, ms, n, SEED)
        mb = blocks_of(lambda k, lo: trace_mesh(scene, ms, k, SEED, first_photon=lo), n, n // MESH_BLOCKS)
    finally:
        ms.close()
    assert_agree_sharply(g, pp, m, mb, n // MESH_BLOCKS)
    assert g.escaped <= 1
    if d.name == "antenna":
        assert g.efficiency > 0.99


def test_verify_engine_geant4_traces_the_shaped_trap(part, capsys):
    d, out = part
    design_file = DESIGNS / "arapuca-parallel.toml"
    code = main(["verify", str(design_file), "--mesh", str(out / "reflector.stl"), "--engine", "geant4",
                 "--photons", "2000", "--json", "--out", str(out / "v")])
    doc = json.loads(capsys.readouterr().out)
    assert doc["engine"] == "geant4"
    assert doc["gdml"]["file"] == str((out / "trap.gdml").resolve())
    assert "pipeline shape" in doc["gdml"]["source"]
    assert {"efficiency", "stderr", "photons", "detected"} <= set(doc)
    assert doc["checks"]["engines_agree"]["pass"] is True
    assert code in (0, 1)      # the printability verdict is not this test's business
    # a part that is not the shaped one gets a trap.gdml of its own
    moved = out / "copy"
    moved.mkdir()
    (moved / "reflector.stl").write_bytes((out / "reflector.stl").read_bytes())
    main(["verify", str(design_file), "--mesh", str(moved / "reflector.stl"), "--engine", "geant4",
          "--photons", "500", "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert doc["gdml"]["file"] is None and "for this check" in doc["gdml"]["source"]


def test_trace_cli_engine_geant4_json(capsys):
    code = main(["trace", str(DESIGNS / "antenna.toml"), "--surface", str(DESIGNS / "antenna" / "surface.npz"),
                 "--engine", "geant4", "--photons", "3000", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["engine"] == "geant4" and out["photons"] == 3000
    assert {"efficiency", "stderr", "detected", "absorbed", "lost_limit", "escaped", "histogram"} <= set(out)
    assert out["efficiency"] > 0.99


def test_trace_cli_geant4_refuses_an_open_mesh(tmp_path, capsys):
    from pipeline.trace.surface_mesh import heightfield_mesh

    heightfield_mesh(Heightfield.flat(100.0, 80.0, 10.0, 5, 5)).export(tmp_path / "open.stl")
    code = main(["trace", str(DESIGNS / "arapuca-parallel.toml"), "--mesh", str(tmp_path / "open.stl"),
                 "--engine", "geant4", "--photons", "10"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "closed solids only" in err[0]


@pytest.mark.parametrize("command", ["trace", "verify"])
def test_engine_geant4_without_geant4_says_what_to_install(command, monkeypatch, capsys, tmp_path):
    # the same code path as on a machine without geant4-pybind: runtime.missing() answers
    monkeypatch.setattr(runtime, "missing", lambda: "geant4-pybind is not installed")
    args = {"trace": ["--flat", "10"], "verify": ["--mesh", str(tmp_path / "part.stl")]}[command]
    code = main([command, str(DESIGNS / "arapuca-parallel.toml"), *args, "--engine", "geant4"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "pip install 'reflector-pipeline[geant4]'" in err[0]
