"""`engines_agree` on shared photons: the kernel on the part's own face beside the mesh engine.

Real parts from `pipeline.geometry.stage.shape`; the defects are made with
trimesh.  Where the paired rule and the two-sample rule it replaced (the
mesh engine against geometry.json's own kernel trace, in combined standard
errors) differ, the test also asserts what the old rule said on the same
part, so it fails where the old rule would have been right.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import trimesh

import helpers_verify as hv
from pipeline.design import load_design
from pipeline.geometry.stage import build_part, shape
from pipeline.surface_io import Heightfield
from pipeline.verify.claims import pooled_z, z_score
from pipeline.verify.paired import part_face, traced_nodes
from pipeline.verify.stage import verify

PHOTONS = 40_000


def _isotropic_part(folder, efficiency_photons: int = 4000, seed: int = 1, surface=None):
    """The verify fixture's cell with an isotropic source, shaped; returns the design."""
    path = hv.write_design(folder)
    text = path.read_text().replace('kind = "parallel"', 'kind = "isotropic"')
    text = text.replace("efficiency_photons = 4000", f"efficiency_photons = {efficiency_photons}")
    path.write_text(text + f"\n[ga]\nseed = {seed}\n")
    design = load_design(path)
    shape(design, surface if surface is not None else hv.paraboloid(), folder, source="test")
    return design


def _two_sample_z(doc, folder) -> float:
    """What the old rule computed: the part against geometry.json's smoothed face, two samples."""
    claim = json.loads((folder / "geometry.json").read_text())["efficiency"]["smoothed"]
    return z_score(doc["efficiency"], doc["stderr"], claim["efficiency"], claim["stderr"])


def _pooled_z(doc, folder) -> float:
    """The rule now, where the photons cannot be paired: two binomial traces, pooled."""
    claim = json.loads((folder / "geometry.json").read_text())["efficiency"]["smoothed"]
    return pooled_z(doc["efficiency"], doc["photons"], claim["efficiency"], claim["photons"])


def test_two_unpaired_traces_near_an_efficiency_of_1_are_compared_in_their_pooled_error():
    # a Geant4 trace of arapuca-parallel's part (2,000 photons, 4 lost) against the kernel's
    # 20,000 on its face (0.99455): each one's own error, near 1, puts them 3.06 apart, where
    # 20,000 Geant4 photons read 0.995; pooled and continuity-corrected, 1.89
    assert z_score(0.998, (0.998 * 0.002 / 2000) ** 0.5, 0.99455, (0.99455 * 0.00545 / 20000) ** 0.5) > 3
    assert abs(pooled_z(0.998, 2000, 0.99455, 20000) - 1.89) < 0.01
    # none lost of 40,000 against 1 of 4,000 (exact conditional p = 0.09): not a disagreement
    assert abs(pooled_z(1.0, 40000, 0.99975, 4000) - 1.42) < 0.01
    assert pooled_z(0.985, 2000, 0.99455, 20000) < -3        # 30 lost where 11 are expected
    assert pooled_z(0.5, 4000, 0.5, 100) == 0.0


def _vouch(folder, stl) -> None:
    """geometry.json lists `stl` as its STL: an export that wrote this file."""
    g = json.loads((folder / "geometry.json").read_text())
    g["files"]["stl"]["sha256"] = hashlib.sha256(stl.read_bytes()).hexdigest()
    (folder / "geometry.json").write_text(json.dumps(g))


def test_an_unlucky_trace_in_geometry_json_no_longer_fails_a_good_part(tmp_path):
    """geometry.json's 1,000 photons of seed 495 read 0.064 on a face that catches 0.090."""
    design = _isotropic_part(tmp_path, efficiency_photons=1000, seed=495)
    doc = verify(design, tmp_path / "reflector.stl", photons=PHOTONS, write=False, skip=("efficiency",))
    agree = doc["checks"]["engines_agree"]
    assert _two_sample_z(doc, tmp_path) > 3          # the old rule failed this good part
    assert agree["paired"] and agree["status"] == "pass" and doc["verdict"] == "pass"
    assert abs(agree["net_detected"]) <= 2           # the same photons, the same face
    export = agree["export"]
    assert (export["photons"], export["seed"]) == (1000, 495)
    assert abs(export["face_detected"] - export["claimed_detected"]) <= 1
    assert agree["face"]["from_rays"] == 0           # every node of this face is a vertex of the part
    threemf = verify(design, tmp_path / "reflector.3mf", photons=PHOTONS, write=False, skip=("efficiency",))
    assert threemf["checks"]["engines_agree"]["paired"] and threemf["verdict"] == "pass"


def test_a_stray_plate_in_the_part_fails_engines_agree_where_the_two_sample_rule_passed(tmp_path):
    """A 5 x 5 mm plate under the face (an export that left a sliver in the trap) lifts the part's
    light by a tenth; the kernel's face read at the nodes holds it only as a heightfield can."""
    design = _isotropic_part(tmp_path)
    good = trimesh.load(tmp_path / "reflector.stl")
    plate = trimesh.creation.box(extents=(5.0, 5.0, 0.2))
    plate.apply_translation((8.0, 15.0, 2.0))        # corners off the 16 x 16 nodes
    bad = tmp_path / "with-plate.stl"
    trimesh.util.concatenate([good, plate]).export(bad)
    _vouch(tmp_path, bad)
    doc = verify(design, bad, photons=PHOTONS, write=False, skip=("efficiency",))
    agree = doc["checks"]["engines_agree"]
    assert abs(_two_sample_z(doc, tmp_path)) < 3     # the old rule let it pass
    assert agree["paired"] and abs(agree["value"]) > 3 and agree["status"] == "fail"
    assert "engines_agree" in doc["failures"]


def test_a_failed_export_pair_is_named_in_the_one_line(tmp_path):
    """engines_agree fails when either pair fails, but its value is the engines' pair: a
    part verified beside another part's geometry.json failed it saying "0.1081 standard
    errors ..., limit 3". The line must say which pair failed, with its numbers."""
    from pipeline.verify.report_json import failure_lines

    design = _isotropic_part(tmp_path)
    g = json.loads((tmp_path / "geometry.json").read_text())
    fates = g["efficiency"]["smoothed"]["fates"]["detected"]
    fates["total"] = fates["total"] // 2                     # another face's claim
    (tmp_path / "geometry.json").write_text(json.dumps(g))
    doc = verify(design, tmp_path / "reflector.stl", photons=PHOTONS, write=False, skip=("efficiency",))
    agree = doc["checks"]["engines_agree"]
    assert abs(agree["value"]) <= 3 and agree["export"]["pass"] is False and agree["status"] == "fail"
    line = next(x for x in failure_lines(doc) if x.startswith("FAILED engines_agree"))
    assert "the export pair failed" in line and f"geometry.json's face {fates['total']}" in line


def test_the_face_read_back_from_a_creased_part_is_the_face_the_geometry_stage_traced(tmp_path):
    """A paraboloid cut by the box top: a plateau, so the kernel's grid is refined and most nodes
    are read by rays, those on the walls too (a ray on the wall plane slips past the edge)."""
    c = hv.W / 2
    dome = Heightfield.from_function(hv.W, hv.D, 16, 16,
                                     lambda X, Y: np.minimum(12.0 - ((X - c) ** 2 + (Y - c) ** 2) / 36.0,
                                                             hv.H))
    design = _isotropic_part(tmp_path, surface=dome)
    geometry = json.loads((tmp_path / "geometry.json").read_text())
    x, y = traced_nodes(geometry)
    smoothed = build_part(design, dome).smoothed_heightfield
    assert x.size > 16 and np.array_equal(x, smoothed.x) and np.array_equal(y, smoothed.y)
    face, from_rays = part_face(trimesh.load(tmp_path / "reflector.stl"), x, y)
    assert from_rays > 0
    assert np.abs(face.z - smoothed.z).max() < 1e-4
    doc = verify(design, tmp_path / "reflector.stl", photons=PHOTONS, write=False, skip=("efficiency",))
    assert doc["checks"]["engines_agree"]["status"] == "pass"
    assert doc["checks"]["engines_agree"]["face"]["from_rays"] == from_rays


def test_a_step_part_falls_back_to_the_two_sample_rule_and_says_why(tmp_path):
    """The STEP carries a B-spline, tessellated afresh on reading: its triangles are not the face's."""
    _, design = hv.make_part(tmp_path)
    doc = verify(design, tmp_path / "reflector.step", photons=PHOTONS, write=False)
    agree = doc["checks"]["engines_agree"]
    assert agree["paired"] is False and "reflector.step" in agree["pairing"]
    assert agree["value"] == _pooled_z(doc, tmp_path)
    assert agree["status"] == "pass"
