"""Fates and batches: where every photon went adds up, and long traces go in
batches whose counts are summed (memory flat), identical to one call."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.cli.main import main
from pipeline.surface_io import Heightfield
from pipeline.trace import kernel, mesh
from pipeline.trace.mesh import MeshScene
from pipeline.trace.scene import SceneGuide
from pipeline.trace.surface_mesh import heightfield_triangles

from helpers import arapuca_scene, random_smooth, write_design

SCENE = arapuca_scene("isotropic").replace(
    r_reflector=0.97, r_walls=0.95, diffuse_walls=0.3, window="dichroic", medium_index=1.23,
    transmission=((0.0, 0.8), (30.0, 0.5), (40.0, 0.0), (90.0, 0.0)),
    guide=SceneGuide(1.0, 3.0, 1.58, 500.0))


def _surface():
    hf = random_smooth(4)
    return Heightfield(hf.x, hf.y, np.clip(hf.z, 6.0, 15.0))


def _trace(engine, photons, first=0, progress=None):
    hf = _surface()
    if engine == "kernel":
        return kernel.trace_heightfield(SCENE, hf, photons, 3, first, progress=progress)
    ms = MeshScene(*heightfield_triangles(hf))
    try:
        return mesh.trace_mesh(SCENE, ms, photons, 3, first, progress=progress)
    finally:
        ms.close()


@pytest.mark.parametrize("engine", ["kernel", "mesh"])
def test_batches_add_up_to_one_call_and_memory_stays_flat(engine, monkeypatch):
    module = kernel if engine == "kernel" else mesh
    whole = _trace(engine, 7_000)
    seen = []
    inner_name = "_trace_many" if engine == "kernel" else "_trace_batch"
    inner = getattr(module, inner_name)

    def spy(*args):
        seen.append(args[-1])   # the batch's photon count
        return inner(*args)

    monkeypatch.setattr(module, "BATCH", 1_000)
    monkeypatch.setattr(module, inner_name, spy)
    done = []
    batched = _trace(engine, 7_000, progress=done.append)
    assert max(seen) <= 1_000 and sum(seen) == 7_000
    assert done == sorted(done) and done[-1] == 7_000
    assert batched.fates == whole.fates
    assert np.array_equal(batched.histogram, whole.histogram) and batched.segments == whole.segments


def test_fates_add_up_and_split_absorption_by_place():
    r = _trace("kernel", 20_000)
    f = r.fates
    assert f.photons == r.photons == 20_000
    assert r.detected == f.detected and r.escaped == f.escaped and r.absorbed == f.absorbed
    assert r.lost_limit == f.lost_at_cap
    assert f.escaped_window > 0 and f.absorbed_guide > 0 and f.absorbed_walls > 0
    assert f.absorbed_reflector > 0 and f.absorbed_window == 0     # reflectivity.window = 1
    d = f.to_dict()
    leaves = d["detected"]["total"] + sum(d["escaped"].values()) + sum(d["absorbed"].values())
    assert leaves + d["lost_at_cap"] == d["photons"]


def test_trace_json_reports_fates(tmp_path, capsys):
    design = write_design(tmp_path)
    assert main(["trace", str(design), "--flat", "10", "--photons", "4000", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert set(r["fates"]) == {"photons", "detected", "escaped", "absorbed", "lost_at_cap"}
    assert r["fates"]["detected"]["by_sensor"] == [r["detected"]]
    assert r["fates"]["lost_at_cap"] == r["lost_limit"]
    assert main(["trace", str(design), "--flat", "10", "--photons", "4000"]) == 0
    out = capsys.readouterr().out
    assert "absorbed" in out and "at the cap" in out


def test_a_population_traced_from_a_later_photon_completes_an_earlier_trace():
    """`trace_population(..., first_photon=k)` traces ids k .. n-1 counted in the batches of all n:
    added to a trace of the first k photons (regrouped into those batches), it is one whole call,
    batch by batch and fate by fate -- the screened GA's finalists rely on it (pipeline/ga/screen.py)."""
    hf = _surface()
    zs = np.stack([hf.z, np.clip(hf.z - 1.0, 6.0, 15.0), np.full_like(hf.z, 12.0)])
    n, batches, k = 3_000, 10, 600                # the first 600: 10 batches of 60, in 2 of 300
    whole = kernel.trace_population(SCENE, hf.x, hf.y, zs, n, 5, batches)
    head = kernel.trace_population(SCENE, hf.x, hf.y, zs, k, 5, batches)
    tail = kernel.trace_population(SCENE, hf.x, hf.y, zs, n, 5, batches, first_photon=k)
    assert tail.photons == n - k
    regrouped = head.detected_by_batch.reshape(3, 2, 5).sum(axis=2)
    completed = tail.detected_by_batch.copy()
    completed[:, :2] += regrouped
    assert np.array_equal(completed, whole.detected_by_batch)
    assert np.array_equal(head.fates + tail.fates, whole.fates)
    assert head.segments + tail.segments == whole.segments
    with pytest.raises(ValueError, match="first_photon"):
        kernel.trace_population(SCENE, hf.x, hf.y, zs, n, 5, batches, first_photon=n)
