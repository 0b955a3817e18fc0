"""Physical truths for the real optics (issue 9), on both engines.

Fresnel at normal incidence, the trapped fraction cos(theta_c) of an emitter
inside a slab, Beer-Lambert in the guide, the integrating-cavity formula,
a fully transmitting dichroic, per-sensor counts, and each optical property
moving its own fate.  Each truth runs on the heightfield kernel and on the
Embree mesh engine (the same heightfield as triangles): one physics.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import stats

from pipeline.surface_io import Heightfield
from pipeline.trace import kernel, mesh
from pipeline.trace.interaction import (
    ABSORBED_WINDOW, DETECTED, ESCAPED_WINDOW, fresnel_unpolarised, lambertian,
)
from pipeline.trace.mesh import MeshScene
from pipeline.trace.scene import Scene, SceneGuide, SceneSensor
from pipeline.trace.surface_mesh import heightfield_triangles

from helpers import arapuca_scene, random_smooth

ENGINES = ("kernel", "mesh")
#: A window that lets every photon out: each photon ends at its first window hit.
OPEN_WINDOW = dict(window="dichroic", transmission=((0.0, 1.0), (90.0, 1.0)))


def trace(engine: str, scene: Scene, hf: Heightfield, photons: int, seed: int = 1):
    if engine == "kernel":
        return kernel.trace_heightfield(scene, hf, photons, seed)
    ms = MeshScene(*heightfield_triangles(hf))
    try:
        return mesh.trace_mesh(scene, ms, photons, seed)
    finally:
        ms.close()


def fates(engine: str, scene: Scene, hf: Heightfield, photons: int, seed: int = 1):
    """Per-photon fate codes of one engine."""
    if engine == "kernel":
        return kernel.photon_fates(scene, hf, photons, seed)[0]
    ms = MeshScene(*heightfield_triangles(hf))
    try:
        return mesh.photon_fates(scene, ms, photons, seed)[0]
    finally:
        ms.close()


def within(measured: float, expected: float, n: int, sigmas: float = 4.0) -> bool:
    return abs(measured - expected) <= sigmas * np.sqrt(max(expected * (1 - expected), 1e-12) / n)


# ---- the shared functions themselves ----------------------------------------------

@pytest.mark.parametrize("n1, n2", [(1.0, 1.5), (1.23, 1.58), (1.58, 1.23)])
def test_fresnel_function_at_normal_incidence_and_beyond_the_critical_angle(n1, n2):
    r, cos_t = fresnel_unpolarised(1.0, n1, n2)
    assert r == pytest.approx(((n1 - n2) / (n1 + n2)) ** 2, rel=1e-12)
    assert cos_t == pytest.approx(1.0)
    # reflectance is the same from both sides at corresponding angles (Stokes)
    cos_i = np.cos(np.radians(25.0))
    r12, c_t = fresnel_unpolarised(cos_i, n1, n2)
    if c_t > 0:
        r21, c_back = fresnel_unpolarised(c_t, n2, n1)
        assert r21 == pytest.approx(r12, rel=1e-9) and c_back == pytest.approx(cos_i, rel=1e-9)
    if n1 > n2:  # total internal reflection beyond asin(n2 / n1)
        theta_c = np.arcsin(n2 / n1)
        assert fresnel_unpolarised(np.cos(theta_c + 1e-3), n1, n2)[0] == 1.0
        assert fresnel_unpolarised(np.cos(theta_c - 1e-3), n1, n2)[0] < 1.0


def test_lambertian_directions_are_cosine_weighted_about_any_normal():
    rng = np.random.default_rng(3)
    for normal in (np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0]), rng.normal(size=3)):
        n = normal / np.linalg.norm(normal)
        u, v = rng.random(20_000), rng.random(20_000)
        d = np.array([lambertian(n[0], n[1], n[2], a, b) for a, b in zip(u, v)])
        assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
        cos = d @ n
        assert cos.min() > 0
        assert stats.kstest(cos ** 2, "uniform").pvalue > 1e-3   # P(cos < c) = c^2


# ---- truths through the engines ---------------------------------------------------

@pytest.mark.parametrize("engine", ENGINES)
def test_fresnel_reflection_at_normal_incidence(engine):
    # A parallel beam meets the guide's lower face at normal incidence: a fraction
    # ((n1 - n2) / (n1 + n2))^2 is reflected back out through a fully open window;
    # the rest enters a guide that absorbs it at once.
    n1, n2 = 1.23, 1.58
    scene = arapuca_scene("parallel").replace(
        medium_index=n1, guide=SceneGuide(2.0, 5.0, n2, attenuation_length=1e-9), **OPEN_WINDOW)
    n = 200_000
    r = trace(engine, scene, Heightfield.flat(100.0, 80.0, 12.0), n)
    expected = ((n1 - n2) / (n1 + n2)) ** 2
    assert within(r.fates.escaped_window / n, expected, n)
    assert r.fates.escaped_window + r.fates.absorbed_guide == n


@pytest.mark.parametrize("engine", ENGINES)
def test_bulk_absorption_in_the_guide_follows_beer_lambert(engine):
    # An index-matched guide (no Fresnel at its faces) of thickness t absorbs
    # 1 - exp(-t / L) of a beam crossing it once; the reflector absorbs the rest.
    t, length = 3.0, 5.0
    scene = arapuca_scene("parallel").replace(
        medium_index=1.5, guide=SceneGuide(2.0, 2.0 + t, 1.5, length), r_reflector=0.0)
    n = 100_000
    r = trace(engine, scene, Heightfield.flat(100.0, 80.0, 12.0), n)
    assert within(r.fates.absorbed_guide / n, 1 - np.exp(-t / length), n)
    assert r.fates.absorbed_guide + r.fates.absorbed_reflector == n


@pytest.mark.parametrize("engine", ENGINES)
def test_trapped_fraction_of_an_isotropic_emitter_in_a_wide_slab_is_cos_theta_c(engine):
    # Emitted isotropically inside a guide 0.1 mm thick and 1 m wide, a photon
    # beyond the critical angle is trapped by total internal reflection until it
    # reaches the (absorbing) walls; one inside the escape cone leaves through a
    # face after a few Fresnel reflections and is absorbed by window or reflector.
    # The trapped fraction of a full-sphere emission is cos(theta_c).  (Escape-cone
    # photons born near a wall reach it too: measured +0.0013, 1.7 standard errors, at
    # 400,000 photons; it shrinks as thickness / width.)
    n1, n2 = 1.23, 1.58
    sensor = SceneSensor("x0", (0.0, 1.0, 2.5, 2.9))  # out of the guide: detects nothing
    scene = Scene(1000.0, 1000.0, 3.0, (sensor,), "guide", max_reflections=100_000, medium_index=n1,
                  guide=SceneGuide(1.0, 1.1, n2), r_reflector=0.0, r_walls=0.0, r_window=0.0)
    n = 20_000 if engine == "kernel" else 5_000
    r = trace(engine, scene, Heightfield.flat(1000.0, 1000.0, 2.5), n)
    cos_theta_c = np.sqrt(1.0 - (n1 / n2) ** 2)
    assert within(r.fates.absorbed_walls / n, cos_theta_c, n)
    assert r.fates.lost_at_cap == 0 and r.detected == 0


@pytest.mark.parametrize("engine", ENGINES)
def test_refractions_do_not_count_toward_the_cap_but_guide_reflections_do(engine):
    # With max_reflections = 0 any reflection loses the photon; a photon born in the
    # guide that refracts straight out downwards escapes through the open window.
    # Expected: half the escape cone, weighted by the Fresnel transmission.
    n1, n2 = 1.23, 1.58
    sensor = SceneSensor("x0", (0.0, 1.0, 2.5, 2.9))
    scene = Scene(2000.0, 2000.0, 3.0, (sensor,), "guide", max_reflections=0, medium_index=n1,
                  guide=SceneGuide(1.0, 1.1, n2), **OPEN_WINDOW)
    n = 100_000
    r = trace(engine, scene, Heightfield.flat(2000.0, 2000.0, 2.5), n)
    # independent Fresnel (numpy), integrated over the downward escape cone, cos uniform
    c = np.linspace(np.sqrt(1 - (n1 / n2) ** 2), 1.0, 20_001)
    ct = np.sqrt(np.maximum(0.0, 1 - (n2 / n1) ** 2 * (1 - c * c)))
    rs = ((n2 * c - n1 * ct) / (n2 * c + n1 * ct)) ** 2
    rp = ((n2 * ct - n1 * c) / (n2 * ct + n1 * c)) ** 2
    expected = 0.5 * np.trapezoid(1 - 0.5 * (rs + rp), c)
    assert within(r.fates.escaped_window / n, expected, n)
    assert r.fates.lost_at_cap == n - r.fates.escaped_window  # every other photon reflected once


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("rho, efficiency, side, source", [(0.95, 0.5, 10.0, "lambertian"),
                                                           (0.98, 0.4, 6.0, "isotropic")])
def test_integrating_cavity_follows_the_closed_form(engine, rho, efficiency, side, source):
    # A 50 mm cube, every surface Lambertian with reflectivity rho, a sensor of area
    # fraction f and PDE e: each reflection lands on the sensor with probability f,
    # so eta = e f / (1 - (1 - f) rho).  Exact for a sphere; in a cube the first
    # bounces depart from it slightly (measured below 1.5 % at these rho).
    L = 50.0
    c = L / 2
    sensor = SceneSensor("x0", (c - side / 2, c + side / 2, c - side / 2, c + side / 2), efficiency)
    scene = Scene(L, L, L, (sensor,), source, max_reflections=5000, r_reflector=rho, r_walls=rho,
                  r_window=rho, diffuse_reflector=1.0, diffuse_walls=1.0, diffuse_window=1.0)
    n = 200_000 if engine == "kernel" else 50_000
    r = trace(engine, scene, Heightfield.flat(L, L, L), n, seed=3)
    f = side * side / (6 * L * L)
    eta = efficiency * f / (1 - (1 - f) * rho)
    assert abs(r.efficiency - eta) <= 0.03 * eta + 3 * r.stderr
    assert r.lost_limit == 0


def test_an_open_dichroic_gives_exactly_the_photons_detected_before_their_first_window_hit():
    # A window that absorbs every photon (mirror, reflectivity 0) and one that
    # transmits every photon (dichroic, T = 1) both end each photon at its first
    # window hit: same photons detected, the window's absorbed ones now escaped.
    sensors = (SceneSensor("x0", (37.0, 43.0, 4.5, 10.5), 0.6),
               SceneSensor("y1", (20.0, 26.0, 2.0, 8.0), 0.8, 0.3))
    base = Scene(100.0, 80.0, 15.0, sensors, "isotropic", r_reflector=0.97, r_walls=0.95,
                 diffuse_walls=0.2)
    hf = random_smooth(5)
    absorbing = kernel.photon_fates(base.replace(r_window=0.0), hf, 20_000, 4)[0]
    open_ = kernel.photon_fates(base.replace(**OPEN_WINDOW), hf, 20_000, 4)[0]
    assert np.array_equal(absorbing >= DETECTED, open_ >= DETECTED)
    assert np.array_equal(absorbing == ABSORBED_WINDOW, open_ == ESCAPED_WINDOW)
    assert (open_ == ESCAPED_WINDOW).sum() > 0.5 * open_.size


def test_per_sensor_counts_add_up_and_halves_of_a_sensor_detect_what_it_did():
    scene = arapuca_scene("isotropic").replace(r_walls=0.97)
    whole = dataclasses.replace(scene.sensors[0], efficiency=0.7)
    u0, u1, v0, v1 = whole.rect
    halves = (dataclasses.replace(whole, rect=(u0, 0.5 * (u0 + u1), v0, v1)),
              dataclasses.replace(whole, rect=(0.5 * (u0 + u1), u1, v0, v1)))
    other = SceneSensor("window", (20.0, 26.0, 30.0, 36.0), 0.5)
    hf = random_smooth(6)
    one = kernel.trace_heightfield(scene.replace(sensors=(whole, other)), hf, 30_000, 2)
    two = kernel.trace_heightfield(scene.replace(sensors=halves + (other,)), hf, 30_000, 2)
    for r in (one, two):
        assert sum(r.fates.detected_by_sensor) == r.detected
        assert r.fates.photons == r.photons
    a, b, c = two.fates.detected_by_sensor
    assert a > 0 and b > 0
    assert a + b == one.fates.detected_by_sensor[0] and c == one.fates.detected_by_sensor[1]


REFLECTIVITY_FATES = {"r_reflector": "absorbed_reflector", "r_walls": "absorbed_walls",
                      "r_window": "absorbed_window"}


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("knob", sorted(REFLECTIVITY_FATES))
def test_each_reflectivity_moves_its_own_fate(engine, knob):
    scene = arapuca_scene("isotropic").replace(**{knob: 0.5})
    r = trace(engine, scene, random_smooth(7), 5_000)
    moved = {name: getattr(r.fates, name) for name in REFLECTIVITY_FATES.values()}
    assert moved.pop(REFLECTIVITY_FATES[knob]) > 0.1 * r.photons
    assert all(v == 0 for v in moved.values()), moved
    assert r.fates.absorbed_sensors == 0 and r.fates.photons == r.photons


@pytest.mark.parametrize("engine", ENGINES)
def test_sensor_reflectivity_reflects_what_the_sensor_does_not_detect(engine):
    base = arapuca_scene("isotropic")
    hf = random_smooth(8)
    for refl in (0.0, 1.0, 0.5):
        sensor = dataclasses.replace(base.sensors[0], efficiency=0.5, reflectivity=refl)
        r = trace(engine, base.replace(sensors=(sensor,)), hf, 10_000)
        if refl == 1.0:
            assert r.fates.absorbed_sensors == 0
        else:
            assert r.fates.absorbed_sensors > 0
        assert r.detected > 0 and r.fates.absorbed_walls == r.fates.absorbed_reflector == 0


@pytest.mark.parametrize("engine", ENGINES)
def test_each_diffuse_fraction_moves_its_own_fate(engine):
    # A parallel beam under a flat top bounces straight up and down: a wall sensor
    # sees nothing until some reflection is diffuse.  The beam never meets the
    # walls, so diffuse walls change nothing; a diffuse reflector or window does.
    # With an absorbing window, a diffuse window changes nothing either (the
    # photon dies where it would scatter), while a diffuse reflector still does.
    hf = Heightfield.flat(100.0, 80.0, 12.0)
    base = arapuca_scene("parallel").replace(max_reflections=40)
    detected = {}
    for kind in ("none", "reflector", "walls", "window"):
        knobs = {} if kind == "none" else {f"diffuse_{kind}": 1.0}
        detected[kind] = trace(engine, base.replace(**knobs), hf, 5_000).detected
        knobs["r_window"] = 0.0
        detected[kind, "absorbing window"] = trace(engine, base.replace(**knobs), hf, 5_000).detected
    assert detected["none"] == detected["walls"] == 0
    assert detected["reflector"] > 0 and detected["window"] > 0
    assert detected["window", "absorbing window"] == 0
    assert detected["reflector", "absorbing window"] > 0


def test_a_fraction_of_diffuse_reflections_is_that_fraction():
    # Half diffuse: half the photons leave the flat top's first reflection in a
    # Lambertian direction; the others come straight back down, to the absorbing
    # window under their start point.
    scene = arapuca_scene("parallel").replace(diffuse_reflector=0.5, r_window=0.0)
    paths = kernel.trace_paths(scene, Heightfield.flat(100.0, 80.0, 12.0), 4000, seed=9)
    straight = sum(np.allclose(p[2, :2], p[0, :2]) for p, _ in paths)
    assert within(straight / len(paths), 0.5, len(paths))


@pytest.mark.parametrize("name", ["antenna", "arapuca-parallel", "arapuca-isotropic"])
def test_the_papers_designs_trace_as_before(name):
    # The paper's model (perfect specular mirrors, one sensor, PDE 1) is a special
    # case of the real optics: its reference surfaces, traced on the photons their
    # expected.json was made with (by the kernel before issue 9), give the same
    # count to a few photons (the same photons: only float rounding may differ).
    import json
    from pathlib import Path

    from pipeline.design import load_design
    from pipeline.surface_io import load_surface

    root = Path(__file__).resolve().parents[1] / "designs"
    design = load_design(root / f"{name}.toml")
    expected = json.loads((root / name / "expected.json").read_text())
    box = design.box
    hf = load_surface(root / name / "surface.npz", box.width, box.depth, box.height)
    r = kernel.trace_heightfield(Scene.from_design(design), hf, expected["photons"], expected["seed"])
    assert abs(r.detected - round(expected["efficiency"] * expected["photons"])) <= 5
    assert r.fates.photons == r.photons and r.fates.escaped == 0
