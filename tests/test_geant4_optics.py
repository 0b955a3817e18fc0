"""Geant4 with the real optics of the design file: several sensors, a dichroic window, a light guide.

Where Geant4 makes no random choice (every reflectivity and efficiency 1, a
dichroic that transmits everything) it is compared with the kernel photon by
photon: the fates must be identical.  Where it draws its own numbers
(Fresnel at the guide, a real dichroic table), the comparison is
statistical; docs/tracers.md records the measured differences at 100,000
photons.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from pipeline.design import load_design
from pipeline.geant4 import engine
from pipeline.geometry import gdml
from pipeline.surface_io import Heightfield
from pipeline.trace.kernel import trace_heightfield
from pipeline.trace.scene import Scene

from helpers_geant4 import cpu_workers, g4_inspect, needs_geant4

pytestmark = needs_geant4
DESIGNS = Path(__file__).resolve().parent.parent / "designs"
SEED = 5


def _lossless(d, **window):
    """The design with every reflectivity and sensor efficiency 1 (Geant4 then draws nothing that matters)."""
    optics = dataclasses.replace(
        d.optics, max_reflections=50,
        reflectivity=dataclasses.replace(d.optics.reflectivity, reflector=1.0, walls=1.0, window=1.0),
        window=dataclasses.replace(d.optics.window, **window) if window else d.optics.window)
    sensors = tuple(dataclasses.replace(s, efficiency=1.0) for s in d.sensors)
    return d.replace(optics=optics, sensors=sensors)


def _flat(d, z):
    return Heightfield.flat(d.box.width, d.box.depth, z, 9, 9)


def test_several_sensors_photon_for_photon():
    d = _lossless(load_design(DESIGNS / "arapuca-cell.toml"), kind="mirror", transmission=())
    hf = _flat(d, 10.5)
    g = engine.trace_geant4(d, hf, 4_000, SEED, workers=cpu_workers())
    k = trace_heightfield(Scene.from_design(d), hf, 4_000, SEED)
    assert len(d.sensors) == 6
    assert g.fates.detected_by_sensor == k.fates.detected_by_sensor       # each of the six, exactly
    assert g.fates.to_dict() == k.fates.to_dict()
    assert g.detected > 0.02 * g.photons
    np.testing.assert_array_equal(g.histogram, k.histogram)
    assert g.extra["irregular"] == 0


def test_dichroic_that_transmits_everything_known_answer():
    # T = 1 at every angle: a photon is detected only before its first window hit,
    # and every other photon leaves through the window (issue 9's physical truth)
    d = _lossless(load_design(DESIGNS / "arapuca-cell.toml"), kind="dichroic",
                  transmission=((0.0, 1.0), (90.0, 1.0)))
    hf = _flat(d, 10.5)
    g = engine.trace_geant4(d, hf, 4_000, SEED, workers=cpu_workers())
    k = trace_heightfield(Scene.from_design(d), hf, 4_000, SEED)
    assert g.fates.to_dict() == k.fates.to_dict()                          # photon for photon
    # nothing is absorbed: each photon is detected, leaves through the window, or
    # (a few grazing ones) is still bouncing between the walls and the top at the cap
    assert g.fates.escaped_window + g.detected + g.fates.lost_at_cap == g.photons
    assert g.fates.escaped_window > 0.5 * g.photons and g.fates.lost_at_cap < 0.01 * g.photons


def test_dichroic_table_file_is_what_geant4_reads(tmp_path):
    d = load_design(DESIGNS / "arapuca-cell.toml")
    path = engine.write_trap(d, _flat(d, 10.5), tmp_path / "trap.gdml")
    table = (tmp_path / "trap.dichroic").read_text().split("\n")
    assert table[0] == "0 2 91"                                            # 2 wavelengths x 91 angles
    rows = np.array([[float(v) for v in line.split()] for line in table[3:94]])
    angles = np.arange(91.0)
    want = 100 * np.interp(angles, *np.asarray(d.optics.window.transmission).T)
    np.testing.assert_allclose(rows[:, 0], want)
    seen = g4_inspect(path)
    assert seen["volumes"]["window"]["surface"]["type"] == "dielectric_dichroic"
    assert seen["volumes"]["window"]["surface"]["model"] == "dichroic"


def test_guide_in_the_gdml():
    d = load_design(DESIGNS / "xarapuca-cell.toml")
    boxes = {b.name: b for b in gdml.trap_boxes(d)}
    g = boxes["guide"]
    assert g.lo == (0.0, 0.0, d.guide.bottom) and g.hi == (d.box.width, d.box.depth, d.guide.top)
    assert g.surface is None                         # Geant4's own dielectric boundary: Fresnel
    m = gdml.guide_material(d.guide)
    assert m.properties == {"RINDEX": d.guide.index, "ABSLENGTH": d.guide.attenuation_length}
    assert gdml.medium(d).properties == {"RINDEX": d.optics.medium_index}


def test_light_guide_agrees_with_the_kernel():
    d = load_design(DESIGNS / "xarapuca-cell.toml")
    hf = _flat(d, 7.9)
    n = 10_000
    g = engine.trace_geant4(d, hf, n, SEED, workers=cpu_workers())
    k = trace_heightfield(Scene.from_design(d), hf, n, SEED)
    for name, a, b in (("efficiency", g.detected, k.detected),
                       ("escaped through the window", g.fates.escaped_window, k.fates.escaped_window),
                       ("absorbed in the guide", g.fates.absorbed_guide, k.fates.absorbed_guide)):
        pa, pb = a / n, b / n
        se = np.hypot(np.sqrt(pa * (1 - pa) / n), np.sqrt(pb * (1 - pb) / n))
        assert abs(pa - pb) <= 3 * se, (name, a, b)
    assert g.fates.absorbed_guide > 0 and g.fates.lost_at_cap == 0
    assert sum(g.fates.to_dict()["detected"]["by_sensor"]) == g.detected


def test_sensor_reflectivity_and_diffuse_in_the_gdml():
    d = load_design(DESIGNS / "arapuca-cell.toml")
    s = dataclasses.replace(d.sensors[0], efficiency=0.4, reflectivity=0.5)
    surf = gdml.sensor_surface("sensor_0_surface", s)
    r, e = surf.properties["REFLECTIVITY"], surf.properties["EFFICIENCY"]
    assert r == pytest.approx(0.6 * 0.5)                   # reflected: not detected, then reflected
    assert (1 - r) * e == pytest.approx(0.4)               # detected: the PDE
    m = gdml.mirror("wall_surface", 0.98, 0.25)
    assert m.finish == "ground" and m.properties["SPECULARSPIKECONSTANT"] == 0.75
    assert gdml.mirror("wall_surface", 0.98, 0.0).finish == "polished"


def test_diffuse_reflection_agrees_with_the_kernel():
    # Geant4's unified model, ground finish, sigma_alpha 0: a Lambertian reflection with
    # probability 1 - SPECULARSPIKECONSTANT; ours: the same cosine law, our own draws
    d = load_design(DESIGNS / "arapuca-cell.toml")
    optics = dataclasses.replace(
        d.optics, window=dataclasses.replace(d.optics.window, kind="mirror", transmission=()),
        reflectivity=dataclasses.replace(d.optics.reflectivity, reflector=0.9, walls=0.9, window=0.9),
        diffuse=dataclasses.replace(d.optics.diffuse, reflector=1.0, walls=0.5))
    d = d.replace(optics=optics)
    hf = _flat(d, 10.5)
    n = 10_000
    g = engine.trace_geant4(d, hf, n, SEED, workers=cpu_workers())
    k = trace_heightfield(Scene.from_design(d), hf, n, SEED)
    f_g, f_k = g.fates, k.fates
    for name, a, b in (("detected", g.detected, k.detected),
                       ("absorbed on the reflector", f_g.absorbed_reflector, f_k.absorbed_reflector),
                       ("absorbed on the walls", f_g.absorbed_walls, f_k.absorbed_walls),
                       ("absorbed on the window", f_g.absorbed_window, f_k.absorbed_window)):
        pa, pb = a / n, b / n
        se = np.hypot(np.sqrt(pa * (1 - pa) / n), np.sqrt(pb * (1 - pb) / n))
        assert abs(pa - pb) <= 3 * se, (name, a, b)
    # and the diffuse walls change the answer: the same cell all specular differs
    spec = d.replace(optics=dataclasses.replace(optics, diffuse=dataclasses.replace(d.optics.diffuse,
                                                                                    reflector=0.0, walls=0.0)))
    s = trace_heightfield(Scene.from_design(spec), hf, n, SEED)
    assert abs(s.fates.absorbed_reflector - f_g.absorbed_reflector) > 3 * np.sqrt(f_g.absorbed_reflector)


def test_shape_writes_the_dichroic_table_beside_trap_gdml(tmp_path):
    from pipeline.geometry.stage import shape

    d = load_design(DESIGNS / "arapuca-cell.toml")
    d = d.replace(export=dataclasses.replace(d.export, step=False),
                  geometry=dataclasses.replace(d.geometry, efficiency_photons=0))
    info = shape(d, _flat(d, 10.5), tmp_path)
    assert (tmp_path / "trap.dichroic").read_bytes() == gdml.dichroic_table(d)
    assert info["files"]["trap_dichroic"]["file"] == "trap.dichroic"
    seen = g4_inspect(tmp_path / "trap.gdml")          # reads it through G4DICHROICDATA
    assert seen["volumes"]["window"]["surface"]["type"] == "dielectric_dichroic"
