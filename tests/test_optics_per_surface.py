"""Each optical parameter moves its own outcome, in each engine.

A 45-degree mirror makes every photon's path known: in a 10 x 10 x 15 mm
box under the plane z = 13 - x, a parallel beam (+z) reflects off the plane
into -x, off the wall x = 0 back into +x, off the plane again straight down,
off the window up, and so on.  Reflections 1, 3, 5 are on the reflector,
2 and 6 on a wall, 4 on the window; with max_reflections = 6 and no sensor
in the way (it sits on the wall y = 0, which no photon reaches), a photon
survives with probability R^3, R^2 or R depending on which surface alone has
reflectivity R.  Swap two surfaces' reflectivities in either engine and one
of these fails.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.surface_io import Heightfield
from pipeline.trace.kernel import trace_heightfield
from pipeline.trace.mesh import MeshScene, trace_mesh
from pipeline.trace.scene import Scene, SceneSensor
from pipeline.trace.surface_mesh import heightfield_triangles

from helpers import antenna_scene, paraboloid, write_design

N = 20_000
R = 0.7
#: Reflections on each surface kind among the first six (see the module doc).
HITS = {"r_reflector": 3, "r_walls": 2, "r_window": 1}
#: The fate of a photon absorbed on each surface kind.
ABSORBED = {"r_reflector": "absorbed_reflector", "r_walls": "absorbed_walls", "r_window": "absorbed_window"}


def mirror_45() -> Heightfield:
    return Heightfield.from_function(10.0, 10.0, 9, 7, lambda X, Y: 13.0 - X + 0.0 * Y)


def mirror_scene(**changes) -> Scene:
    # the sensor on y = 0: no photon moves along y, so none is ever detected
    scene = Scene(10.0, 10.0, 15.0, (SceneSensor("y0", (2.0, 4.0, 2.0, 4.0)),), "parallel", max_reflections=6)
    return scene.replace(**changes)


def with_efficiency(scene: Scene, efficiency: float) -> Scene:
    """`scene` with its (first) sensor's detection efficiency set."""
    first, *rest = scene.sensors
    return scene.replace(sensors=(SceneSensor(first.face, first.rect, efficiency, first.reflectivity), *rest))


def trace(engine: str, scene: Scene, hf: Heightfield, n: int = N, seed: int = 4):
    if engine == "kernel":
        return trace_heightfield(scene, hf, n, seed)
    ms = MeshScene(*heightfield_triangles(hf))
    try:
        return trace_mesh(scene, ms, n, seed)
    finally:
        ms.close()


ENGINES = ["kernel", "mesh"]


@pytest.mark.parametrize("engine", ENGINES)
def test_the_45_degree_mirror_path(engine):
    # all mirrors perfect: every photon makes exactly 6 reflections and is lost at the 7th
    r = trace(engine, mirror_scene(), mirror_45())
    assert (r.detected, r.absorbed, r.escaped, r.lost_limit) == (0, 0, 0, N)
    assert r.segments == 7 * N


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("surface", sorted(HITS))
def test_each_reflectivity_acts_on_its_own_surface(engine, surface):
    r = trace(engine, mirror_scene(**{surface: R}), mirror_45())
    p = R ** HITS[surface]
    sigma = np.sqrt(p * (1 - p) / N)
    assert abs(r.lost_limit / N - p) < 4 * sigma, (surface, r.lost_limit / N, p)
    assert r.lost_limit + r.absorbed == N
    # p for 3, 2 and 1 hits: 0.343, 0.49, 0.7, each 30+ sigma from the others
    if r.fates is not None:  # and every absorbed photon was absorbed on that surface
        assert {k: getattr(r.fates, v) for k, v in ABSORBED.items()} == {
            k: (r.absorbed if k == surface else 0) for k in ABSORBED}


@pytest.mark.parametrize("surface", sorted(HITS))
def test_the_engines_absorb_the_same_photons(surface):
    # the survival draw of reflection n of photon i is shared: same photons lost
    scene, hf = mirror_scene(**{surface: R}), mirror_45()
    a, b = trace("kernel", scene, hf), trace("mesh", scene, hf)
    assert (a.absorbed, a.lost_limit) == (b.absorbed, b.lost_limit)


@pytest.mark.parametrize("engine", ENGINES)
def test_max_reflections_is_the_last_reflection_allowed(engine):
    # the sensor on the wall x = 0 at the heights the photons reach: detected after exactly 1 reflection
    scene = Scene(10.0, 10.0, 15.0, (SceneSensor("x0", (0.0, 10.0, 2.5, 13.5)),), "parallel")
    hf = mirror_45()
    one = trace(engine, scene.replace(max_reflections=1), hf)
    assert one.detected == N and one.histogram[1] == N
    none = trace(engine, scene.replace(max_reflections=0), hf)
    assert none.detected == 0 and none.lost_limit == N


@pytest.mark.parametrize("engine", ENGINES)
def test_sensor_efficiency_scales_detection(engine):
    scene = antenna_scene("parallel")
    full = trace(engine, scene, paraboloid(64), 40_000, 2)
    half = trace(engine, with_efficiency(scene, 0.5), paraboloid(64), 40_000, 2)
    p = 0.5 * full.efficiency
    assert abs(half.efficiency - p) < 4 * np.sqrt(p * (1 - p) / half.photons)
    assert half.absorbed == full.detected - half.detected  # perfect mirrors: the sensor absorbed them
    if half.fates is not None:
        assert half.fates.absorbed_sensors == half.absorbed


def test_the_design_file_reaches_the_scene(tmp_path):
    """Every optical key of a design lands on its own field of the tracers' scene."""
    from pipeline.design import load_design

    text = (open(write_design(tmp_path)).read()
            .replace("max_reflections = 50", "max_reflections = 37")
            .replace("reflectivity = { reflector = 1.0, walls = 1.0, window = 1.0 }",
                     "reflectivity = { reflector = 0.91, walls = 0.82, window = 0.73 }")
            .replace("size = [6.0, 6.0]", "size = [6.0, 4.0]\nefficiency = 0.64"))
    path = tmp_path / "optics.toml"
    path.write_text(text)
    s = Scene.from_design(load_design(path))
    assert (s.max_reflections, s.r_reflector, s.r_walls, s.r_window, s.sensor_efficiency) == (
        37, 0.91, 0.82, 0.73, 0.64)
    assert (s.face, s.rect, s.source) == ("x0", (37.0, 43.0, 5.5, 9.5), "isotropic")
    assert (s.width, s.depth, s.height) == (100.0, 80.0, 15.0)
