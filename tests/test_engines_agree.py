"""The kernel and the Embree mesh engine agree on the same surfaces.

They share the photon stream but no intersection code; agreement within
3 combined standard errors is the contract, and since the photons are the
same, the paired difference is in fact much smaller.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipeline.surface_io import Heightfield
from pipeline.trace.kernel import trace_heightfield
from pipeline.trace.mesh import MeshScene, trace_mesh
from pipeline.trace.surface_mesh import heightfield_mesh, heightfield_triangles

from helpers import antenna_scene, arapuca_scene, paraboloid, random_smooth

N = 20_000

SURFACES = {
    "flat": lambda: Heightfield.flat(100.0, 80.0, 11.0, 16, 16),
    "random-smooth": lambda: random_smooth(3),
}


def _compare(scene, hf, n=N, seed=13):
    a = trace_heightfield(scene, hf, n, seed)
    mesh_scene = MeshScene(*heightfield_triangles(hf))
    try:
        b = trace_mesh(scene, mesh_scene, n, seed)
    finally:
        mesh_scene.close()
    combined = np.hypot(a.stderr, b.stderr)
    return a, b, combined


@pytest.mark.parametrize("surface", sorted(SURFACES))
@pytest.mark.parametrize("source", ["parallel", "isotropic"])
@pytest.mark.parametrize("face", ["x0", "window"])
def test_engines_agree_on_the_arapuca_cell(surface, source, face):
    a, b, combined = _compare(arapuca_scene(source, face), SURFACES[surface]())
    assert abs(a.efficiency - b.efficiency) <= 3 * combined + 1e-12
    assert b.escaped <= 0.001 * b.photons
    if source == "parallel" and surface == "flat" and face == "x0":
        assert a.detected == b.detected == 0


@pytest.mark.parametrize("source", ["parallel", "isotropic"])
def test_engines_agree_on_the_paraboloid(source):
    a, b, combined = _compare(antenna_scene(source), paraboloid(64))
    assert abs(a.efficiency - b.efficiency) <= 3 * combined + 1e-12
    if source == "parallel":
        assert a.efficiency > 0.98 and b.efficiency > 0.98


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
    # the parallel beam under the hole leaves the box: about the hole's area share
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
