"""The kernel and the Embree mesh engine agree, photon for photon.

They share the photon stream (same seed, same photons, same survival and
sensor draws) but no intersection code, so they are compared as pairs: what
may differ is only what rounding changes (`pipeline.tolerances.PAIRED`):
detections after few reflections within 2 photons, everything else within
4 standard deviations of the photons a rounding difference can flip (13 of
20,000), not 3 binomial standard errors (72 to 183 of 20,000 here).  The
physics is shared (`pipeline.trace.interaction`); where the engines hand out
each photon's fate (`photon_fates`), the fates are compared one by one.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipeline.surface_io import Heightfield
from pipeline.tolerances import PAIRED
from pipeline.trace import kernel, mesh
from pipeline.trace.kernel import trace_heightfield
from pipeline.trace.mesh import MeshScene, trace_mesh
from pipeline.trace.scene import SceneGuide, SceneSensor
from pipeline.trace.surface_mesh import heightfield_mesh, heightfield_triangles

from helpers import antenna_scene, arapuca_scene, paraboloid, random_smooth

N = 20_000

SURFACES = {
    "flat": lambda: Heightfield.flat(100.0, 80.0, 11.0, 16, 16),
    "random-smooth": lambda: random_smooth(3),
}
#: Lossy optics, every surface different, so that a parameter read from the
#: wrong surface (or ignored) by one engine shows.
LOSSY_SURFACES = dict(r_reflector=0.97, r_walls=0.9, r_window=0.8)


def lossy(scene, sensor_efficiency=0.6, **surfaces):
    """`scene` with lossy surfaces and a sensor that misses some of the photons reaching it."""
    first, *rest = scene.sensors
    sensor = SceneSensor(first.face, first.rect, sensor_efficiency, first.reflectivity)
    return scene.replace(sensors=(sensor, *rest), **(LOSSY_SURFACES | surfaces))


def _pair(scene, hf, n=N, seed=13):
    a = trace_heightfield(scene, hf, n, seed)
    mesh_scene = MeshScene(*heightfield_triangles(hf))
    try:
        b = trace_mesh(scene, mesh_scene, n, seed)
    finally:
        mesh_scene.close()
    return a, b


def assert_paired(a, b, scene):
    """Kernel result `a` and mesh result `b` of the same photons agree as pairs."""
    n = a.photons
    assert b.photons == n
    k = PAIRED.early_reflections
    early_a, early_b = int(a.histogram[: k + 1].sum()), int(b.histogram[: k + 1].sum())
    assert abs(early_a - early_b) <= PAIRED.early(n), ("detected within", k, "reflections", early_a, early_b)
    for name in ("detected", "absorbed", "lost_limit"):
        x, y = getattr(a, name), getattr(b, name)
        assert abs(x - y) <= PAIRED.detected(n), (name, x, y, PAIRED.detected(n))
    assert a.escaped == 0 and b.escaped <= 2  # closed trap; float32 may let a rare photon through an edge
    # every segment is one straight piece; the photons that diverge change a few
    allowed = (scene.max_reflections + 1) * PAIRED.detected(n)
    assert abs(a.segments - b.segments) <= allowed, (a.segments, b.segments, allowed)


@pytest.mark.parametrize("surface", sorted(SURFACES))
@pytest.mark.parametrize("source", ["parallel", "isotropic"])
@pytest.mark.parametrize("face", ["x0", "window"])
def test_engines_agree_on_the_arapuca_cell(surface, source, face):
    scene = arapuca_scene(source, face)
    a, b = _pair(scene, SURFACES[surface]())
    assert_paired(a, b, scene)
    if source == "parallel" and surface == "flat" and face == "x0":
        assert a.detected == b.detected == 0
        assert a.lost_limit == b.lost_limit == N


@pytest.mark.parametrize("source", ["parallel", "isotropic"])
def test_engines_agree_on_the_paraboloid(source):
    scene = antenna_scene(source)
    a, b = _pair(scene, paraboloid(64))
    assert_paired(a, b, scene)
    if source == "parallel":
        assert a.efficiency > 0.98 and b.efficiency > 0.98
        assert a.detected == b.detected  # one reflection each: nothing to diverge


@pytest.mark.parametrize("source", ["parallel", "isotropic"])
@pytest.mark.parametrize("face", ["x0", "window"])
def test_engines_agree_with_lossy_optics(source, face):
    """Reflectivity per surface and the sensor's efficiency, in both engines, on the same draws."""
    scene = lossy(arapuca_scene(source, face))
    a, b = _pair(scene, random_smooth(5))
    assert a.absorbed > 0.3 * N  # the losses are doing something
    assert_paired(a, b, scene)


def test_engines_agree_on_the_paraboloid_with_a_lossy_sensor():
    scene = lossy(antenna_scene("parallel"), 0.5, r_reflector=0.9, r_walls=1.0, r_window=1.0)
    a, b = _pair(scene, paraboloid(64))
    assert (a.detected, a.absorbed) == (b.detected, b.absorbed)  # one reflection: every draw shared
    assert a.detected == pytest.approx(0.45 * N, rel=0.03)


def test_mesh_engine_closed_mirror_box_loses_nothing():
    scene = arapuca_scene("isotropic")
    ms = MeshScene(*heightfield_triangles(random_smooth(8)))
    r = trace_mesh(scene, ms, N, seed=2)
    assert r.absorbed == 0
    assert r.escaped <= 2  # float32 Embree may let a rare photon slip through an edge
    assert r.detected + r.lost_limit + r.escaped == r.photons


def test_mesh_engine_sees_a_hole_in_the_reflector():
    hf = Heightfield.flat(100.0, 80.0, 12.0, 21, 17)
    mesh = heightfield_mesh(hf)
    centers = mesh.triangles_center
    hole = (np.abs(centers[:, 0] - 50) < 15) & (np.abs(centers[:, 1] - 40) < 15)
    mesh.update_faces(~hole)
    ms = MeshScene.from_trimesh(mesh)
    r = trace_mesh(arapuca_scene("parallel"), ms, N, seed=2)
    # the parallel beam under the hole leaves the box: exactly the photons that start under it
    share = (30 * 30) / (100 * 80)
    assert r.escaped / r.photons == pytest.approx(share, rel=0.1)


def test_mesh_engine_reads_an_exported_stl(tmp_path):
    hf = paraboloid(48)
    path = tmp_path / "antenna.stl"
    heightfield_mesh(hf).export(path)
    mesh = trimesh.load(path, force="mesh")
    ms = MeshScene.from_trimesh(mesh)
    r = trace_mesh(antenna_scene("parallel"), ms, 5_000, seed=1)
    assert r.efficiency > 0.98


DICHROIC = dict(window="dichroic", transmission=((0.0, 0.84), (23.99, 0.85), (35.09, 0.02), (90.0, 0.02)),
                medium_index=1.23)
SENSORS = (SceneSensor("x0", (37.0, 43.0, 4.5, 10.5), 0.4, 0.2), SceneSensor("y1", (20.0, 26.0, 2.0, 8.0), 0.5),
           SceneSensor("window", (60.0, 66.0, 30.0, 36.0), 0.7))
LOSSY = dict(sensors=SENSORS, max_reflections=200, r_reflector=0.98, r_walls=0.97, r_window=0.99)
GUIDE = SceneGuide(2.0, 5.5, 1.58, 3000.0)
FEATURES = {
    "several sensors, PDE and reflectivity": dict(LOSSY),
    "diffuse reflector, walls and window": dict(LOSSY, diffuse_reflector=0.3, diffuse_walls=0.5, diffuse_window=0.2),
    "dichroic window": dict(LOSSY, **DICHROIC),
    "guide, emission inside it": dict(LOSSY, source="guide", guide=GUIDE, **DICHROIC),
    "guide, window source, diffuse walls": dict(LOSSY, source="lambertian", medium_index=1.23,
                                                guide=SceneGuide(2.0, 5.5, 1.58, 300.0), diffuse_walls=0.5),
}


@pytest.mark.parametrize("feature", sorted(FEATURES))
def test_engines_give_the_same_fate_to_each_photon(feature):
    # Same photons, so compare them one by one.  Measured on 100,000 photons per
    # feature (seed 5): 0 or 1 differ, each a ray grazing a ridge of the reflector
    # within the 1e-4 mm offset of Embree's query ray (the kernel, exact, sees the
    # graze; the query ray passes beside it).  Allowed: 2 in 10,000.
    scene = arapuca_scene("isotropic").replace(**FEATURES[feature])
    hf = random_smooth(3)
    hf = Heightfield(hf.x, hf.y, np.clip(hf.z, 6.0, 15.0))   # clear of the guide
    n = 10_000
    a = kernel.photon_fates(scene, hf, n, 5)
    ms = MeshScene(*heightfield_triangles(hf))
    try:
        b = mesh.photon_fates(scene, ms, n, 5)
    finally:
        ms.close()
    differ = np.flatnonzero(a[0] != b[0])
    assert differ.size <= 2, f"photons {differ[:10]}: kernel {a[0][differ[:10]]}, mesh {b[0][differ[:10]]}"
    assert np.count_nonzero(a[2] != b[2]) <= 2   # and the same number of segments


def test_the_mesh_engine_does_not_depend_on_the_triangles_winding():
    # A part's triangles may come wound either way (an STL from another tool, a
    # closed part's faces wound outward): a surface reflects the same whichever
    # way its normals point.  Same photons, so every photon's fate, reflections
    # and segments must be identical; with a diffuse reflector, so the normal's
    # side matters to more than the specular formula (invariant to its sign).
    scene = arapuca_scene("isotropic").replace(**FEATURES["diffuse reflector, walls and window"])
    vertices, faces = heightfield_triangles(random_smooth(3))
    fates = []
    for wound in (faces, faces[:, ::-1].copy()):
        ms = MeshScene(vertices, wound)
        try:
            fates.append(mesh.photon_fates(scene, ms, 5_000, 5))
        finally:
            ms.close()
    for a, b in zip(*fates):
        np.testing.assert_array_equal(a, b)
