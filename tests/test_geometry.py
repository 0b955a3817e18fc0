"""Geometry stage: volumes and genus of known parts, smoothing, the optical face, exports."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.design import design_from_dict
from pipeline.errors import CheckFailed, DesignError
from pipeline.geometry.features import hole_polygon_area
from pipeline.geometry.smoothing import (EXACT_FIT_MM, EXACT_FIT_TIGHT_MM, sensor_floors,
                                         smooth_heightfield, solve_spd)
from pipeline.geometry.stage import build_part, shape, smooth_for_part
from pipeline.surface_io import Heightfield

W, D, H = 30.0, 24.0, 10.0
N = 24


def small_design(**geometry) -> object:
    """A 30 x 24 x 10 mm cell with a wall sensor; geometry settings as given."""
    return design_from_dict({
        "name": "geometry-test",
        "box": {"width": W, "depth": D, "height": H},
        "sensor": {"face": "x0", "center": [12.0, 4.0], "size": [3.0, 3.0]},
        "source": {"kind": "parallel"},
        "geometry": {"efficiency_photons": 0, **geometry},
    })


def paraboloid(n: int = N, top: float = 9.5, k: float = 0.01) -> Heightfield:
    return Heightfield.from_function(W, D, n, n, lambda X, Y: top - k * ((X - W / 2) ** 2 + (Y - D / 2) ** 2))


def floor_creased_dome() -> Heightfield:
    """A dome clipped at a floor plateau (z = 1 mm), the fit dipping below it at the rim."""
    return Heightfield.from_function(W, D, N, N, lambda X, Y: np.clip(
        6.0 - 0.05 * ((X - 15.0) ** 2 + (Y - 12.0) ** 2), 1.0, H))


def paraboloid_integral(top: float = 9.5, k: float = 0.01) -> float:
    """Exact integral of the paraboloid over the window, mm^3."""
    return top * W * D - k * (D * W**3 / 12 + W * D**3 / 12)


def flange_plate_area(g) -> float:
    f = g.flange_width
    return (W + 2 * f) * (D + 2 * f) - W * D - 4 * hole_polygon_area(g.hole_diameter, g.hole_segments)


def test_flat_shell_volume_and_genus():
    c = 6.0
    design = small_design()
    g = design.geometry
    part = build_part(design, Heightfield.flat(W, D, c, N, N))
    lw, t, top = g.lip_width, g.thickness, H + g.flange_thickness
    # the back is lifted by the sampling allowance (spacing^2 / 8t), never below t
    lift = part.back.lift
    assert 0 < lift < 0.005 * t
    inner = (W - 2 * lw) * (D - 2 * lw)
    expected = (W * D - inner) * (top - c) + inner * (t + lift) + flange_plate_area(g) * g.flange_thickness
    assert part.manifold.volume() == pytest.approx(expected, rel=1e-9)
    assert part.mesh.volume == pytest.approx(expected, rel=1e-9)
    assert part.manifold.genus() == 4 and part.info["genus"] == 4
    assert part.info["bodies"] == 1
    assert part.info["thickness"]["min_measured_mm"] == pytest.approx(t + lift, abs=1e-6)
    assert part.info["min_wall_mm"] == pytest.approx(min(t, lw, g.flange_thickness), rel=1e-3)


def test_genus_follows_the_holes():
    design = small_design(hole_positions=[-4.0, 12.0, 34.0, 12.0])
    assert build_part(design, Heightfield.flat(W, D, 6.0, 8, 8)).manifold.genus() == 2
    design = small_design(holes=False)
    assert build_part(design, Heightfield.flat(W, D, 6.0, 8, 8)).manifold.genus() == 0


def test_paraboloid_flat_back_volume():
    design = small_design(back="flat")
    g = design.geometry
    part = build_part(design, paraboloid())
    z_top = max(9.5 + g.thickness, H + g.flange_thickness)
    expected = z_top * W * D - paraboloid_integral() + flange_plate_area(g) * (z_top - H)
    assert part.layout.z_top == pytest.approx(z_top)
    # the meshed face is piecewise linear: under this concave face it lies lower
    # (more material) by at most the chord error over the window
    chord = part.info["optical_face_departure"]["chord_error_estimate_mm"]
    assert expected <= part.mesh.volume <= expected + chord * W * D
    assert part.manifold.volume() == pytest.approx(part.mesh.volume, rel=1e-9)
    assert part.info["genus"] == 4
    # flat back: the top is one plane, so the print copy rests on it
    assert part.mesh.bounds[1][2] == pytest.approx(z_top)


def test_paraboloid_shell_volume():
    """Shell volume = integral of (top - h) on the lip ring + t * sqrt(1 + |grad h|^2) inside."""
    from scipy.integrate import trapezoid

    design = small_design()
    g = design.geometry
    part = build_part(design, paraboloid())
    k, lw, t = 0.01, g.lip_width, g.thickness
    x = np.linspace(0, W, 601)
    y = np.linspace(0, D, 481)
    X, Y = np.meshgrid(x, y)
    h = 9.5 - k * ((X - W / 2) ** 2 + (Y - D / 2) ** 2)
    slope = np.sqrt(1 + (2 * k * (X - W / 2)) ** 2 + (2 * k * (Y - D / 2)) ** 2)
    ring = (X < lw) | (X > W - lw) | (Y < lw) | (Y > D - lw)
    col = np.where(ring, H + g.flange_thickness - h, t * slope)
    expected = trapezoid(trapezoid(col, x, axis=1), y) + flange_plate_area(g) * g.flange_thickness
    assert part.mesh.volume == pytest.approx(expected, rel=5e-3)
    assert part.info["genus"] == 4
    assert part.info["thickness"]["min_measured_mm"] >= 0.99 * t


def test_the_face_is_measured_against_the_limits_and_a_steeper_one_reported(caplog):
    import logging

    # the paraboloid: slope 2 k x, radius of curvature >= 1 / (2 k) = 50 mm; measured between
    # nodes, its steepest is the last cell's mean, 2 k (W / 2 - h / 2) (16.0 degrees)
    limits = build_part(small_design(), paraboloid()).info["optical_face_limits"]
    assert limits["within_limits"] is True and limits["violation"] == 0.0
    h = W / (N - 1)
    assert limits["max_slope_deg"] == pytest.approx(np.degrees(np.arctan(0.02 * (W / 2 - h / 2))), abs=0.1)
    assert limits["min_radius_mm"] > 45.0
    assert (limits["max_slope_limit_deg"], limits["min_radius_limit_mm"], limits["grid"]) == (50.0, 2.0, [N, N])
    # a ridge falling at 70 degrees across the middle (a user's surface, not the optimiser's): it is
    # smoothed only to the departure bounds, so the part stays steep, and says so
    ridge = Heightfield.from_function(W, D, N, N, lambda X, Y: np.clip(
        5.0 + np.tan(np.radians(70.0)) * (W / 2 - X), 1.0, 9.5))
    with caplog.at_level(logging.WARNING, logger="pipeline.geometry.stage"):
        limits = build_part(small_design(), ridge).info["optical_face_limits"]
    assert limits["within_limits"] is False and limits["max_slope_deg"] > 55.0
    assert "outside the fabrication limits" in caplog.text


def test_smoothing_departure_within_tolerance():
    rng = np.random.default_rng(3)
    base = paraboloid(32)
    noisy = Heightfield(base.x, base.y, base.z + 0.03 * rng.standard_normal(base.z.shape))
    res = smooth_heightfield(noisy, 0.1, H)
    z = res.surface.grid(noisy.x, noisy.y)
    assert res.departure_max <= 0.1 + 1e-12
    assert np.abs(z - noisy.z).max() == pytest.approx(res.departure_max)
    assert res.departure_rms <= res.departure_max
    assert res.surface.smoothing_factor > 0
    # noise of 0.03 mm rms under a 0.1 mm tolerance: the fit recovers the paraboloid
    assert np.abs(np.diff(z, 2, axis=1)).mean() < 0.5 * np.abs(np.diff(noisy.z, 2, axis=1)).mean()
    assert np.abs(z - base.z).max() < 0.05
    assert z.max() <= H


def test_smoothing_keeps_a_wall_sensor_uncovered():
    design = small_design()
    # the sensor on x0 spans y in [10.5, 13.5], z up to 5.5: the surface clears it at 5.6
    hf = Heightfield.from_function(W, D, N, N, lambda X, Y: 5.6 + 0.0 * X + 0.3 * np.cos(X))
    floors = sensor_floors(design, hf)
    assert floors and floors[0][4] == pytest.approx(5.5)
    res = smooth_heightfield(hf, 0.5, H, floors)
    yy = np.linspace(10.5, 13.5, 31)
    assert res.surface(np.zeros_like(yy), yy).min() >= 5.5


def test_bad_hole_positions_refused():
    with pytest.raises(DesignError, match="geometry.hole_positions"):
        small_design(hole_positions=[5.0, 5.0])          # inside the opening
    with pytest.raises(DesignError, match="geometry.hole_positions"):
        small_design(hole_positions=[-4.0])               # odd count
    with pytest.raises(DesignError, match="geometry.nonsense"):
        small_design(nonsense=1)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """One full export of a 24 x 24 paraboloid (shared by the export tests)."""
    out = tmp_path_factory.mktemp("shape")
    design = small_design()
    hf = paraboloid()
    info = shape(design, hf, out, source="paraboloid")
    return design, hf, out, info


def test_geometry_json(exported):
    design, hf, out, info = exported
    on_disk = json.loads((out / "geometry.json").read_text())
    assert on_disk == json.loads(json.dumps(info))
    for key in ("volume_mm3", "bounding_box_mm", "thickness", "features", "smoothing", "print_copy",
                "triangles", "versions", "step", "files", "optical_face_departure", "optical_face_limits",
                "efficiency"):
        assert key in on_disk
    assert [h["diameter_mm"] for h in on_disk["features"]["holes"]] == [3.4] * 4
    assert on_disk["smoothing"]["departure_max_mm"] <= design.geometry.smoothing_tolerance
    assert on_disk["efficiency"] == {"skipped": "geometry.efficiency_photons = 0"}
    assert sorted(p.name for p in out.iterdir()) == [
        "geometry.json", "reflector-print.stl", "reflector.3mf", "reflector.gdml", "reflector.step",
        "reflector.stl", "trap.gdml"]


def test_part_stays_out_of_the_cavity(exported):
    """Inside the opening nothing lies below the optical face; outside, nothing below the wall tops."""
    import trimesh

    design, hf, out, info = exported
    mesh = trimesh.load(out / "reflector.stl")
    v = mesh.vertices
    inside = (v[:, 0] > 1e-4) & (v[:, 0] < W - 1e-4) & (v[:, 1] > 1e-4) & (v[:, 1] < D - 1e-4)
    f32 = 1e-5  # STL stores float32
    assert v[~inside, 2].min() >= min(hf.z.min(), H) - f32
    res = smooth_heightfield(hf, design.geometry.smoothing_tolerance, H, sensor_floors(design, hf))
    outside = (v[:, 0] < -1e-4) | (v[:, 0] > W + 1e-4) | (v[:, 1] < -1e-4) | (v[:, 1] > D + 1e-4)
    assert v[outside, 2].min() >= H - f32
    assert np.all(v[inside, 2] >= res.surface(v[inside, 0], v[inside, 1]) - design.geometry.mesh_tolerance - f32)


def test_stl_optical_face_within_tolerance_by_rays(exported):
    import trimesh

    design, hf, out, info = exported
    mesh = trimesh.load(out / "reflector.stl")
    assert mesh.is_watertight and mesh.volume == pytest.approx(info["volume_mm3"], rel=1e-6)
    g = design.geometry
    surface = smooth_heightfield(hf, g.smoothing_tolerance, H, sensor_floors(design, hf)).surface
    rng = np.random.default_rng(11)
    xy = rng.uniform([0, 0], [W, D], size=(3000, 2))
    origins = np.column_stack([xy, np.full(len(xy), -1.0)])
    dirs = np.tile([0.0, 0.0, 1.0], (len(xy), 1))
    locs, idx, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
    assert len(idx) == len(xy)
    dev = np.abs(locs[:, 2] - surface(xy[idx, 0], xy[idx, 1]))
    assert dev.max() <= g.mesh_tolerance


def test_step_reimports_as_one_valid_solid(exported):
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.STEPControl import STEPControl_Reader
    from OCP.TopAbs import TopAbs_SOLID
    from OCP.TopExp import TopExp_Explorer

    design, hf, out, info = exported
    reader = STEPControl_Reader()
    reader.ReadFile(str(out / "reflector.step"))
    reader.TransferRoots()
    shape_ = reader.OneShape()
    exp, solids = TopExp_Explorer(shape_, TopAbs_SOLID), []
    while exp.More():
        solids.append(exp.Current())
        exp.Next()
    assert len(solids) == 1
    assert BRepCheck_Analyzer(solids[0]).IsValid()
    props = GProp_GProps()
    BRepGProp.VolumeProperties_s(solids[0], props, 1e-6, False, False)
    assert props.Mass() == pytest.approx(info["volume_mm3"], rel=0.01)
    assert abs(info["step"]["volume_vs_stl_rel"]) < 1e-3


def test_3mf_holds_the_same_mesh_in_mm(exported):
    import trimesh

    from pipeline.geometry.export_mesh import read_3mf

    design, hf, out, info = exported
    v, f, unit = read_3mf((out / "reflector.3mf").read_bytes())
    assert unit == "millimeter"
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_watertight and m.volume == pytest.approx(info["volume_mm3"], rel=1e-9)


def test_3mf_entries_are_dated_the_zip_epoch_not_the_time_of_writing(exported):
    import zipfile

    design, hf, out, info = exported
    with zipfile.ZipFile(out / "reflector.3mf") as z:
        assert {e.date_time for e in z.infolist()} == {(1980, 1, 1, 0, 0, 0)}


def test_with_source_date_epoch_the_part_s_files_are_byte_identical_run_to_run(tmp_path):
    # `pipeline shape` twice, a second or more apart: only the STEP header's time stamp
    # could differ, and SOURCE_DATE_EPOCH fixes it.  (OCC numbers the STEP product of
    # every file a process writes, so the comparison is between processes, as runs are.)
    import os
    import subprocess
    import sys
    import time

    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, SOURCE_DATE_EPOCH="1000000000")
    for run in ("a", "b"):
        subprocess.run([sys.executable, "-m", "pipeline", "shape", str(root / "designs" / "antenna.toml"),
                        "--surface", str(root / "designs" / "antenna" / "surface.npz"),
                        "--out", str(tmp_path / run)], check=True, env=env, capture_output=True)
        time.sleep(1.1)
    assert "'2001-09-09T01:46:40'" in (tmp_path / "a" / "reflector.step").read_text()[:400]
    for name in ("reflector.stl", "reflector.3mf", "reflector.step", "reflector-print.stl", "reflector.gdml",
                 "trap.gdml"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    files = [json.loads((tmp_path / run / "geometry.json").read_text())["files"] for run in ("a", "b")]
    assert files[0] == files[1]


def test_a_malformed_source_date_epoch_is_one_line_naming_it(monkeypatch):
    from pipeline.errors import InputError
    from pipeline.geometry.export_step import step_time_stamp

    monkeypatch.setenv("SOURCE_DATE_EPOCH", "yesterday")
    with pytest.raises(InputError, match="SOURCE_DATE_EPOCH.*whole seconds"):
        step_time_stamp()
    monkeypatch.delenv("SOURCE_DATE_EPOCH")
    assert step_time_stamp() is None


def test_print_copy_transform(exported):
    import trimesh

    design, hf, out, info = exported
    box_frame = trimesh.load(out / "reflector.stl")
    printed = trimesh.load(out / "reflector-print.stl")
    T = np.array(info["print_copy"]["transform"])
    moved = box_frame.vertices @ T[:3, :3].T + T[:3, 3]
    assert np.allclose(np.sort(moved, axis=0), np.sort(printed.vertices, axis=0), atol=1e-4)
    assert printed.bounds[0] == pytest.approx([0, 0, 0], abs=1e-6)
    assert printed.volume == pytest.approx(box_frame.volume, rel=1e-6)


def test_failed_export_writes_nothing(tmp_path, monkeypatch):
    import pipeline.geometry.export_step as es

    (tmp_path / "reflector.stl").write_bytes(b"old")

    def boom(*args, **kwargs):
        raise CheckFailed("geometry: STEP: simulated failure")

    monkeypatch.setattr(es, "build_step_solid", boom)
    with pytest.raises(CheckFailed):
        shape(small_design(), Heightfield.flat(W, D, 6.0, 8, 8), tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["reflector.stl"]
    assert (tmp_path / "reflector.stl").read_bytes() == b"old"


def test_thin_wall_is_refused():
    # holes 0.9 mm from the opening and the flange edge: allowed (min_wall 0.5)...
    design = small_design(min_wall=0.5, hole_positions=[-2.6, 12.0], flange_width=5.2)
    part = build_part(design, Heightfield.flat(W, D, 6.0, 8, 8))
    assert part.info["min_wall_mm"] == pytest.approx(0.9, abs=0.05)
    # ...and a check that demands more refuses the same geometry
    from pipeline.geometry.solid_checks import check_min_wall

    with pytest.raises(CheckFailed, match="below min_wall"):
        check_min_wall(part.mesh, 1.0, "part")


@pytest.mark.parametrize("face,center,expect", [
    ("y1", [15.0, 4.0], 5.5),      # (x, z) on the wall y = D
    ("window", [15.0, 12.0], None),
])
def test_sensor_floor_faces(face, center, expect):
    design = design_from_dict({
        "name": "floors", "box": {"width": W, "depth": D, "height": H},
        "sensor": {"face": face, "center": center, "size": [3.0, 3.0]},
        "source": {"kind": "parallel"}})
    hf = Heightfield.flat(W, D, 6.0, N, N)
    floors = sensor_floors(design, hf)
    if expect is None:
        assert floors == ()
    else:
        (x0, x1, y0, y1, z), = floors
        assert (x0, x1, y0, y1) == (13.5, 16.5, D, D) and z == pytest.approx(expect)
    # a surface that already covers the sensor is not ours to change
    assert sensor_floors(design, Heightfield.flat(W, D, 3.0, N, N)) == ()


def ga_clipped_surface(seed: int = 8, n: int = N) -> Heightfield:
    """A GA individual as the optimiser makes one: 3 x 3 Fourier modes, clipped into [floor, H].

    Scaled so that about a quarter of the nodes sit at the ceiling and a fifth at
    the floor, with jumps of several mm between neighbours (like the real
    arapuca-parallel and antenna outputs that the first geometry stage refused).
    """
    from pipeline.ga.bounds import clip_heights, height_floor
    from pipeline.ga.chromosome import FourierChromosome

    design = small_design()
    chrom = FourierChromosome(n, n, 3)
    genes = np.random.default_rng(seed).normal(0.0, 1.0, chrom.size) / (1.0 + chrom.levels) ** 1.5
    z = chrom.decode(genes)
    z = 5.5 + 6.0 * (z - z.mean()) / z.std()
    x, y = np.linspace(0, W, n), np.linspace(0, D, n)
    return Heightfield(x, y, clip_heights(z, height_floor(design, x, y), H))


def test_adaptive_face_is_conforming():
    import trimesh

    from pipeline.geometry.heightmesh import adaptive_triangulation, refine_axis, surface_slab

    factors = np.ones((5, 6), int)
    factors[2, 3], factors[2, 2], factors[0, 0] = 4, 2, 8
    lattice, faces, fmax = adaptive_triangulation(7, 6, factors)
    x, y = refine_axis(np.linspace(0, 1, 7), fmax), refine_axis(np.linspace(0, 1, 6), fmax)
    v = np.column_stack([x[lattice[:, 0]], y[lattice[:, 1]]])
    a = v[faces]
    area = 0.5 * ((a[:, 1, 0] - a[:, 0, 0]) * (a[:, 2, 1] - a[:, 0, 1])
                  - (a[:, 2, 0] - a[:, 0, 0]) * (a[:, 1, 1] - a[:, 0, 1]))
    assert area.min() > 0 and area.sum() == pytest.approx(1.0)     # counter-clockwise, covers the cell
    verts, tris = surface_slab(v, 0.1 * np.sin(5 * v[:, 0]), faces, 1.0)
    m = trimesh.Trimesh(verts, tris, process=False)
    assert m.is_watertight and m.is_winding_consistent and m.euler_number == 2


def test_ga_clipped_surface_shapes(tmp_path):
    """A rough, clipped GA surface: smoothed within bounds, meshed within tolerance, exported."""
    import trimesh

    hf = ga_clipped_surface()
    assert 0.15 < np.mean(hf.z >= H) < 0.4 and 0.1 < np.mean(hf.z <= hf.z.min()) < 0.4
    assert max(np.abs(np.diff(hf.z, axis=0)).max(), np.abs(np.diff(hf.z, axis=1)).max()) > 2.5
    design = small_design()
    g = design.geometry
    info = shape(design, hf, tmp_path, source="ga-like")
    sm = info["smoothing"]
    # the walls' and the sensor's raises on top: the face is held to max_slope within min_wall
    # of each wall (0.159 mm here; 0.143 when only the wall's first cell was, leaving 57
    # degrees 0.8 mm from the y walls: a knife edge)
    assert sm["departure_rms_mm"] <= g.smoothing_tolerance + 0.07
    assert sm["departure_max_mm"] <= g.smoothing_max + 0.5
    assert sm["clipped_input_nodes"]["ceiling"] > 0.15
    assert info["genus"] == 4 and info["bodies"] == 1
    assert info["optical_face_departure"]["max_mm"] <= g.mesh_tolerance
    assert abs(info["step"]["volume_vs_stl_rel"]) < 0.01
    assert info["mesh_grid"]["refine_max"] > 1                          # refined only where needed
    assert info["mesh_grid"]["cells_by_refine"].get("1", 0) > 0
    mesh = trimesh.load(tmp_path / "reflector.stl")
    v = mesh.vertices
    inside = (v[:, 0] > 1e-4) & (v[:, 0] < W - 1e-4) & (v[:, 1] > 1e-4) & (v[:, 1] < D - 1e-4)
    assert v[inside, 2].min() >= hf.z.min() - 1e-5 and v[:, 2][inside].max() <= H + 3.0 + 1e-5
    # the optical face, by rays, against the smoothed surface (clipped to [min z, H])
    res = smooth_for_part(design, hf)
    rng = np.random.default_rng(2)
    xy = rng.uniform([0, 0], [W, D], size=(3000, 2))
    locs, idx, _ = mesh.ray.intersects_location(np.column_stack([xy, np.full(len(xy), -1.0)]),
                                                np.tile([0.0, 0.0, 1.0], (len(xy), 1)), multiple_hits=False)
    assert len(idx) == len(xy)
    assert np.abs(locs[:, 2] - res.surface(xy[idx, 0], xy[idx, 1])).max() <= g.mesh_tolerance
    assert locs[:, 2].max() <= H + 1e-5 and locs[:, 2].min() >= hf.z.min() - 1e-5


def test_the_face_is_meshed_to_four_fifths_of_its_chord_tolerance():
    # The mesh's chord error is sampled at 7 points a triangle; the last fifth of the
    # tolerance is for what the samples miss, which rays through the part then find
    # (test_ga_clipped_surface_shapes, on CPUs whose rounding puts a ray there).
    from pipeline.geometry.stage import mesh_face, smooth_for_part

    hf = ga_clipped_surface()
    design = small_design()
    g = design.geometry
    face = mesh_face(smooth_for_part(design, hf).surface, hf, g.mesh_tolerance, g.max_refine, "ga-like")
    assert 1 < face.factors.max() < g.max_refine                   # refined, and not stopped by max_refine
    assert face.chord_error <= 0.8 * g.mesh_tolerance


def test_a_buildable_surface_is_fitted_through_its_nodes_not_smoothed():
    # a quintic-ish surface within the slope and curvature limits, clipped at the box top:
    # smoothing it to the default 0.1 mm RMS would move a resonance off its optimum
    x, y = np.linspace(0, 100, 64), np.linspace(0, 80, 64)
    X, Y = np.meshgrid(x, y)
    u, v = X / 50 - 1, Y / 40 - 1
    z = 16 + 0.5 * u - 4.0 * u**2 + 0.8 * u**3 * v**2 - 3.0 * v**2 + 0.6 * u**5
    hf = Heightfield(x, y, np.clip(z, 0.3, 15.0))
    assert np.mean(hf.z >= 15.0) > 0.02                       # a clipped plateau at the top
    exact = smooth_heightfield(hf, 0.1, 15.0, (), 1.0, 50.0, 2.0)
    assert exact.surface.spline is not None and exact.exact
    assert exact.departure_max <= 0.005 + 1e-9
    # without the limits (as before) the same surface is smoothed to its tolerance
    smoothed = smooth_heightfield(hf, 0.1, 15.0, (), 1.0, 50.0, None)
    assert not smoothed.exact and smoothed.departure_rms > 0.02
    # a rough surface is not buildable as it is: smoothed
    rough = Heightfield(x, y, np.clip(12 + np.random.default_rng(0).normal(0, 0.5, z.shape), 0.3, 15))
    assert not smooth_heightfield(rough, 0.1, 15.0, (), 1.0, 50.0, 2.0).exact


def test_step_of_a_surface_a_quarter_on_the_floor_keeps_the_stls_volume(tmp_path):
    """A robust arapuca-parallel surface (issue 12) with a quarter of its nodes on the floor.

    The exact fit leaves those nodes to the floor plane and the spline dives below it
    between them; the face's prism then fell short of the flange and the STEP lost
    1.07 % of the STL's volume (shape refused the part).
    """
    from pipeline.design import load_design
    from pipeline.surface_io import load_surface

    root = Path(__file__).resolve().parents[1]
    design = load_design(root / "designs" / "arapuca-parallel.toml")
    design = design.replace(geometry=dataclasses.replace(design.geometry, efficiency_photons=0),
                            export=dataclasses.replace(design.export, gdml=False))
    hf = load_surface(Path(__file__).parent / "data" / "arapuca-parallel-robust.npz",
                      design.box.width, design.box.depth, design.box.height)
    info = shape(design, hf, tmp_path, source="robust")
    assert info["smoothing"]["clipped_input_nodes"]["floor"] > 0.2
    assert abs(info["step"]["volume_vs_stl_rel"]) < 1e-3


def test_step_of_a_plane_just_below_a_sensor_top_keeps_the_stls_volume(tmp_path):
    """The optimiser's plane result a little below a wall sensor's top edge, its skirt raised.

    Most of the fit lies exactly on the floor plane; a clip box coplanar with it made
    the STEP boolean drop a third of the part (xarapuca-cell: -32.8 %).
    """
    from pipeline.ga.fabrication import FabricationLimits

    design = small_design()
    x, y = np.linspace(0, W, N), np.linspace(0, D, N)
    limits = FabricationLimits.from_design(design, x, y)
    z = limits.project(np.full((1, N, N), 5.3))[0]          # the sensor's top edge is 5.5 mm
    assert limits.violation(z[None])[0] == 0 and z.max() > 5.45
    info = shape(design, Heightfield(x, y, z), tmp_path, source="plane")
    assert info["smoothing"]["exact"]
    assert abs(info["step"]["volume_vs_stl_rel"]) < 1e-3


def test_a_flat_reflector_at_a_wall_sensors_top_edge_exports_its_step(tmp_path):
    """One flat plane at the sensor's top edge, not projected (a user's flat part; the zoo's
    plane baseline). Every node lies inside the floor plateau, so nothing was left to fit:
    the spline fell to z = 0 under the ridge, the sensor floor lifted it back at one wall,
    and the STEP's clip came out empty: arapuca-parallel's box (SiPM z 4.5-10.5 mm) on a
    48 x 48 grid lost 61 % of the STL's volume and was refused.
    """
    from pipeline.design import load_design

    d = load_design(Path(__file__).parents[1] / "designs" / "arapuca-parallel.toml")
    d = d.replace(geometry=dataclasses.replace(d.geometry, efficiency_photons=0))
    hf = Heightfield.flat(d.box.width, d.box.depth, 10.5, 48, 48)
    info = shape(d, hf, tmp_path, source="flat")
    assert abs(info["step"]["volume_vs_stl_rel"]) < 1e-3
    X, Y = np.meshgrid(np.linspace(0, d.box.width, 101), np.linspace(0, d.box.depth, 81))
    raw = smooth_for_part(d, hf).surface.raw(X, Y)
    assert np.abs(raw - 10.5).max() < 1e-9                  # the spline is the plane


def test_the_step_clip_at_the_floor_survives_occs_empty_common(tmp_path, monkeypatch):
    """OCC's common of the face's prism and the clip box came out empty ("0 solids") on a
    zoo resonance (seed 31's perfect-mirror parallel-wall-1, its fit dipping 0.07 mm below
    the floor): the STEP was 81 % short and the part fell back to the 5 um fit. The same
    empty result, forced here on a dome clipped at the floor, must leave the tight fit's
    STEP whole: the clip is then built as a cut.
    """
    import pipeline.geometry.export_step as es
    from OCP.BRep import BRep_Builder
    from OCP.TopoDS import TopoDS_Compound

    real, labels = es._op, []

    def occ_empty_at_the_clip(kind, a, b, label):
        labels.append(label)
        if label == "clip below":
            empty = TopoDS_Compound()
            BRep_Builder().MakeCompound(empty)
            return empty
        return real(kind, a, b, label)

    monkeypatch.setattr(es, "_op", occ_empty_at_the_clip)
    hf = floor_creased_dome()
    info = shape(small_design(), hf, tmp_path, source="dome")
    assert "clip below" in labels
    assert info["smoothing"]["exact_fit_mm"] == EXACT_FIT_TIGHT_MM
    assert not info["smoothing"]["exact_fits_refused"]
    assert abs(info["step"]["volume_vs_stl_rel"]) < 1e-3     # the common's own: -4.8e-4 (chords)


def test_a_step_boolean_that_occ_leaves_empty_is_built_again_fuzzy(tmp_path, monkeypatch):
    """OCC's exact common of the face's prism and the floor's clip box, and then its cut,
    came out other than one solid on a zoo resonance (seed 33's perfect-mirror
    parallel-wall-1, its fit 0.065 mm below the floor: "0 solids"), and the part fell back
    to the 5 um fit; with a fuzzy value of 1e-5 mm OCC builds the one solid.  The same
    failure, forced here on the last common (which has no other way round), must leave the
    tight fit's STEP whole: every boolean that is not one solid is built again fuzzy.
    """
    import pipeline.geometry.export_step as es
    from OCP.BRep import BRep_Builder
    from OCP.TopoDS import TopoDS_Compound

    real, calls = es._boolean, []

    def occ_empty_unless_fuzzy(kind, a, b, label, fuzzy):
        calls.append((label, fuzzy))
        if label == "part" and fuzzy == 0.0:
            empty = TopoDS_Compound()
            BRep_Builder().MakeCompound(empty)
            return empty
        return real(kind, a, b, label, fuzzy)

    monkeypatch.setattr(es, "_boolean", occ_empty_unless_fuzzy)
    info = shape(small_design(), floor_creased_dome(), tmp_path, source="dome")
    assert ("part", es.FUZZY_RETRIES[0]) in calls
    assert all(fuzzy == 0.0 for label, fuzzy in calls if label != "part")
    assert info["smoothing"]["exact_fit_mm"] == EXACT_FIT_TIGHT_MM
    assert not info["smoothing"]["exact_fits_refused"]
    assert abs(info["step"]["volume_vs_stl_rel"]) < 1e-3


def chamfered_top(ny: int) -> Heightfield:
    """A user's flat top with a 58-degree chamfer down to the y walls over their last 1.5 mm."""
    return Heightfield.from_function(W, D, 60, ny, lambda X, Y: 9.5 - 1.6 * np.maximum(
        0.0, 1.5 - np.minimum(Y, D - Y)))


def test_a_face_steep_at_a_wall_on_a_fine_grid_is_held_to_max_slope_within_a_printable_wall():
    """Where a face rises steeply away from a wall, the lip and the face make a knife edge.

    Smoothing held the face to max_slope only over 60 % of the wall's first cell; on a fine
    grid that is less than min_wall, and a user's dome on seed 33's lambertian-window-0
    (56 x 56 nodes, 0.58 mm cells, 57 degrees 0.53 mm from the wall) was refused: "wall
    0.589 mm thick". Within min_wall of each wall the face must now rise no steeper than
    max_slope, and the part must build; on a coarse grid, whose first cell covers that, the
    fit is the one the wall's own raise gave (every committed part unchanged).
    """
    m = np.tan(np.radians(50.0))
    fine = chamfered_top(48)                       # 0.51 mm cells across the y walls
    near = np.linspace(0.0, 0.8, 41)
    X, Y = np.meshgrid(np.linspace(1.0, W - 1.0, 29), np.r_[near, D - near])

    held = smooth_heightfield(fine, 0.1, H, (), 1.0, 50.0, 2.0, wall_reach=0.8)
    assert not held.exact and held.surface.spline.slope(X, Y).max() <= m * (1 + 1e-9)
    one_cell = smooth_heightfield(fine, 0.1, H, (), 1.0, 50.0, 2.0)
    assert one_cell.surface.spline.slope(X, Y).max() > np.tan(np.radians(53.0))   # the knife edge before
    part = build_part(small_design(), fine)                            # refused before
    assert part.info["min_wall_mm"] >= 0.8
    coarse = chamfered_top(12)                     # 2.2 mm cells: the first covers 0.8 mm
    a = smooth_heightfield(coarse, 0.1, H, (), 1.0, 50.0, 2.0, wall_reach=0.8).surface.spline.tck[2]
    b = smooth_heightfield(coarse, 0.1, H, (), 1.0, 50.0, 2.0).surface.spline.tck[2]
    assert np.array_equal(a, b)


def test_a_face_creased_by_the_floor_is_traced_as_the_part_carries_it():
    """A dome clipped at the floor (a zoo window-sensor optimum): the crease runs inside cells.

    There the kernel's interpolation of the clipped nodes departs from the part by 0.32 mm,
    and on a zoo design the part caught 4.9 % more light than its traced face.  The face
    handed to the kernel (geometry.json's smoothed efficiency) must follow the part.
    """
    from pipeline.trace.surface_mesh import heightfield_mesh

    hf = floor_creased_dome()
    part = build_part(small_design(), hf)
    assert part.smoothing.exact
    rng = np.random.default_rng(3)
    xy = rng.uniform([0.5, 0.5], [W - 0.5, D - 0.5], (4000, 2))
    origins = np.column_stack([xy, np.full(len(xy), -1.0)])
    up = np.tile([0.0, 0.0, 1.0], (len(xy), 1))

    def first_hit(mesh):
        loc, ray, _ = mesh.ray.intersects_location(origins, up, multiple_hits=True)
        z = np.full(len(xy), np.inf)
        np.minimum.at(z, ray, loc[:, 2])
        return z

    traced, carried = first_hit(heightfield_mesh(part.smoothed_heightfield)), first_hit(part.mesh)
    assert np.abs(traced - carried).max() <= 0.06
    # away from the crease the kernel sees the part's facets (0.006 mm here), not the
    # spline they approximate (the spline on the same grid: 0.036 mm)
    away = carried > hf.z.min() + 0.2
    assert np.abs(traced - carried)[away].max() <= 0.015


def test_the_exact_fit_passes_through_a_floor_plateaus_rim():
    """The rim of a clipped plateau is fitted, so the crease stays where the optimiser's grid put it.

    Left free (only the plateau's inside may pass below the floor), the spline dove below
    the floor at the rim, the crease moved into the dome's foot, and a zoo part caught
    4.9 % more light than its surface (docs/geometry.md).
    """
    from pipeline.geometry.smoothing import RIM_DIP_MM
    hf = floor_creased_dome()
    res = smooth_heightfield(hf, 0.1, H, (), 1.0, 50.0, 2.0)
    assert res.exact
    on_floor = hf.z <= hf.z.min() + 1e-9
    free = np.pad(~on_floor, 1)
    near_free = np.zeros_like(on_floor)
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            near_free |= free[dy:dy + N, dx:dx + N]
    rim = on_floor & near_free                       # floor nodes with a free neighbour
    assert rim.sum() > 20 and (on_floor & ~near_free).sum() > 20
    X, Y = np.meshgrid(hf.x, hf.y)
    # aimed just below the floor, so the spline crosses it there (a tangent spline left slivers)
    dip = RIM_DIP_MM
    assert np.abs(res.surface.raw(X[rim], Y[rim]) - (hf.z.min() - dip)).max() <= 0.005 + 1e-9
    assert np.abs(res.surface.grid(hf.x, hf.y) - hf.z).max() <= 0.005 + 1e-9     # the part: on every node



def test_a_surface_that_clears_a_wall_sensor_is_fitted_through_its_nodes_beside_it():
    """The sensor floor raises the wall's spline only where the fit dips below it.

    The surface clears the sensor's top edge (10.5 mm) over its span on the wall and falls
    below it just beyond.  The convex-hull raise, applied whether needed or not, lifted the
    wall's coefficients two cells past the span and moved the nodes there by more than the
    exact fit's tolerance, so the part was smoothed instead: 0.15 mm on a zoo optimum, 9.5 %
    of its light.
    """
    from pipeline.geometry.smoothing import EXACT_FIT_MM

    design = design_from_dict({
        "name": "floors", "box": {"width": 100.0, "depth": 80.0, "height": 15.0},
        "sensor": {"face": "x0", "center": [40.0, 7.5], "size": [6.0, 6.0]},
        "source": {"kind": "parallel"}})
    hf = Heightfield.from_function(100.0, 80.0, 64, 64,
                                   lambda X, Y: 10.6 - 0.01 * (Y - 40.0) ** 2 - 0.0002 * X ** 2)
    floors = sensor_floors(design, hf)
    assert len(floors) == 1 and floors[0][4] == pytest.approx(10.5)
    beside = (np.abs(hf.y - 40.0) > 3.0) & (np.abs(hf.y - 40.0) < 6.0)
    assert hf.z[beside, 0].min() < 10.5 - 0.1              # below the floor two cells beyond the span
    res = smooth_heightfield(hf, 0.1, 15.0, floors, 1.0, 50.0, 2.0)
    assert res.exact and res.departure_max <= EXACT_FIT_MM + 1e-12
    # and the wall still clears the sensor along its span
    span = np.linspace(37.0, 43.0, 601)
    assert res.surface.spline.ev(np.zeros_like(span), span).min() >= 10.5 - 1e-6


def test_a_plane_at_a_wall_sensors_top_edge_keeps_its_nodes():
    """The diffuse optimum, the lowest plane that leaves the sensor uncovered, is fitted as it is.

    Its lowest nodes are the sensor's top edge, so the exact fit aims them 0.05 mm below it
    (a plateau's rim) and the spline dips there; lifting the wall's row by that shortfall
    moved the plane's nodes by 0.2 mm, raising the coefficients to the floor (the convex
    hull) by 0.006 mm at most.  A zoo design's box (seed 2, isotropic-wall-0).
    """
    from pipeline.ga.fabrication import FabricationLimits

    design = design_from_dict({
        "name": "plane", "box": {"width": 47.042665445681926, "depth": 27.868138151390347,
                                 "height": 10.830704708818393},
        "sensor": {"face": "y1", "center": [38.39997359179344, 6.6879836188137665],
                   "size": [6.498422825291036, 6.498422825291036]},
        "source": {"kind": "isotropic"}})
    x, y = np.linspace(0, 47.042665445681926, 64), np.linspace(0, 27.868138151390347, 64)
    top = 6.6879836188137665 + 6.498422825291036 / 2
    z = FabricationLimits.from_design(design, x, y).project(np.full((64, 64), top))
    hf = Heightfield(x, y, z)
    floors = sensor_floors(design, hf)
    assert len(floors) == 1 and z.min() == pytest.approx(top)
    res = smooth_heightfield(hf, 0.1, design.box.height, floors, 1.0, 50.0, 2.0)
    assert res.exact and res.departure_max < 0.01
    span = np.linspace(floors[0][0], floors[0][1], 601)
    assert res.surface.spline.ev(span, np.full_like(span, y[-1])).min() >= top - 1e-6


def test_a_coarse_plane_on_three_sensors_top_edge_keeps_a_flat_face():
    """A 9 x 9 plane at the top edge of arapuca-cell's three SiPMs (12.5 mm cells, 6 mm SiPMs).

    Its spline runs below the clip plane between the nodes; lifting the wall's row by the
    shortfall there raised the face 0.4 mm above the plane (the part failed its face check),
    where raising the coefficients to the floor keeps it flat.
    """
    from pipeline.design import load_design

    d = load_design(Path(__file__).parents[1] / "designs" / "arapuca-cell.toml")
    d = d.replace(export=dataclasses.replace(d.export, step=False),
                  geometry=dataclasses.replace(d.geometry, efficiency_photons=0))
    part = build_part(d, Heightfield.flat(d.box.width, d.box.depth, 10.5, 9, 9))
    X, Y = np.meshgrid(np.linspace(0, d.box.width, 201), np.linspace(0, d.box.depth, 161))
    assert np.abs(part.smoothing.surface(X, Y) - 10.5).max() < 1e-6

#: Three zoo optima (benchmarks/design_zoo.py) with plateaus on the floor, as the exported
#: parts broke them: the spline tangent to the floor at a plateau's rim (seed 2), a node
#: 1.7e-7 mm above the floor at a wall (seed 1, with the rim already aimed below), and a
#: row of nodes snapped onto the floor with their neighbours above (seed 2).
ZOO_PARTS = {
    "zoo-lambertian-wall-3.npz": {
        "box": {"width": 120.65460991326796, "depth": 76.32769827936731, "height": 22.08545793514578},
        "sensor": {"face": "y1", "center": [113.97848908146523, 4.7837952680176805],
                   "size": [3.1058742142902918, 3.1058742142902918]},
        "source": {"kind": "lambertian"},
        "optics": {"max_reflections": 50, "reflectivity": {
            "reflector": 0.9153605211123853, "walls": 0.9432667419443398, "window": 0.9597569568149742}}},
    "zoo-lambertian-window-3.npz": {
        "box": {"width": 56.886264178962676, "depth": 43.17518643030934, "height": 12.143534305074404},
        "sensor": {"face": "window", "center": [28.179176975543697, 31.922409862937933],
                   "size": [9.098202889184135, 9.098202889184135]},
        "source": {"kind": "lambertian"},
        "optics": {"max_reflections": 50, "reflectivity": {
            "reflector": 0.9882176795610569, "walls": 0.9111764988119108, "window": 0.919576350349671}}},
    "zoo1-isotropic-window-0.npz": {
        "box": {"width": 104.84522682924529, "depth": 53.70647873311943, "height": 19.317046405225735},
        "sensor": {"face": "window", "center": [88.76721434314098, 38.48305750838634],
                   "size": [9.06113898437645, 9.06113898437645]},
        "source": {"kind": "isotropic"},
        "optics": {"max_reflections": 50, "reflectivity": {
            "reflector": 0.9660355380520523, "walls": 0.9245552267243178, "window": 0.9768516998896255}}},
}


def _zoo_part(surface: str, table: dict, step: bool):
    """A zoo design (`table`, no optimiser sections) and its optimum tests/data/`surface`."""
    from pipeline.surface_io import load_surface

    design = design_from_dict({"name": surface[:-4], **table, "geometry": {"efficiency_photons": 0},
                               "export": {"step": step, "gdml": False, "threemf": False}})
    b = design.box
    return design, load_surface(Path(__file__).parent / "data" / surface, b.width, b.depth, b.height)


@pytest.mark.parametrize("surface", sorted(ZOO_PARTS))
def test_a_zoo_part_with_floor_plateaus_exports_a_watertight_stl(tmp_path, surface):
    """Zoo optima with plateaus on the floor: the STL `pipeline verify` reads must be closed.

    With the plateaus' rims aimed at the floor itself the spline ran tangent to it, and
    the booleans left slivers (open edges in the first STL); aimed 0.05 mm below, the
    spline crosses the floor.  With nodes snapped onto the floor only within 1e-7 mm, one
    1.7e-7 mm above it at a wall left an edge of four faces (the second); snapped onto it
    within 1e-5 mm, a row of nodes on the floor between higher ones did (the third).
    """
    import trimesh

    design, hf = _zoo_part(surface, ZOO_PARTS[surface], step=False)
    assert np.mean(hf.z <= hf.z.min() + 1e-9) > 0.1                   # plateaus on the floor
    info = shape(design, hf, tmp_path)
    assert info["smoothing"]["exact"]
    mesh = trimesh.load(tmp_path / "reflector.stl")
    assert mesh.is_watertight and len(mesh.split(only_watertight=False)) == 1


#: How far beyond its clip plane the fitted spline must pass at a plateau's rim so that
#: the plane crosses it instead of touching it (a tangent left slivers in the booleans).
#: Independent of the code's constant on purpose: the watertight test above only bites on
#: a CPU whose rounding makes the slivers (not on the AMD EPYC Zen 5 of 2026-12-24).
RIM_CROSSING_MM = 0.02


@pytest.mark.parametrize("surface", sorted(ZOO_PARTS))
def test_the_exact_fit_crosses_the_floor_at_every_plateau_rim(surface):
    from pipeline.geometry.smoothing import _has_neighbour, plateau
    from pipeline.geometry.stage import smooth_for_part

    design, hf = _zoo_part(surface, ZOO_PARTS[surface], step=False)
    sm = smooth_for_part(design, hf)
    assert sm.exact
    on = hf.z <= hf.z.min() + 1e-9
    rim = on & _has_neighbour(on) & ~plateau(on)      # the rim as rim_targets finds it
    assert rim.sum() > 10
    X, Y = np.meshgrid(hf.x, hf.y)
    below = hf.z.min() - sm.surface.spline.ev(X[rim], Y[rim])
    assert below.min() > RIM_CROSSING_MM, f"the spline {below.min():.4f} mm below the floor at a rim"


@pytest.mark.parametrize("surface", sorted(ZOO_PARTS))
def test_no_meshed_node_of_the_face_lies_on_a_clip_plane(surface):
    # a node on the plane between higher neighbours made an STL edge of four faces; every
    # node within the snap distance goes beyond the plane (stage.mesh_face), on any CPU
    from pipeline.geometry.smoothing import SNAP_MM
    from pipeline.geometry.stage import mesh_face, smooth_for_part

    design, hf = _zoo_part(surface, ZOO_PARTS[surface], step=False)
    sm = smooth_for_part(design, hf)
    g = design.geometry
    face = mesh_face(sm.surface, hf, g.mesh_tolerance, g.max_refine, "<test>")
    z = face.vertices[:, 2]
    for plane in (sm.surface.z_lo, sm.surface.z_hi):
        gap = np.abs(z - plane)
        assert gap.min() >= 0.5 * SNAP_MM, f"a node {gap.min():.2e} mm from the plane {plane:g}"
    # the fit dips below the floor at the rims, and snapped nodes sit just beyond it: the test bites
    assert (np.abs(z - sm.surface.z_lo) < 2 * SNAP_MM).any()


#: A zoo optimum (seed 3) with a third of it on the top clip plane, as the STEP broke it.
ZOO_TOP_PLATEAU = {
    "box": {"width": 133.44064523084904, "depth": 131.1208744122388, "height": 29.458427787398442},
    "sensor": {"face": "window", "center": [33.881953291956336, 70.6153331319245],
               "size": [9.373302936185176, 9.373302936185176]},
    "source": {"kind": "isotropic"},
    "optics": {"max_reflections": 50, "reflectivity": {
        "reflector": 0.9051882527726626, "walls": 0.9679884167224071, "window": 0.9368281835139081}}}


def test_the_step_s_region_above_the_wall_top_starts_clear_of_a_face_that_touches_it():
    # A box face on the plane a top plateau's fit touches made OCC's last boolean empty;
    # the test below meets that only where the CPU's rounding puts the fit on the plane.
    from pipeline.geometry.export_step import above_wall_bottom

    H = 20.0
    assert above_wall_bottom(H, H, np.array([3.0, H - 0.5])) == H          # face below: the wall top
    gap = above_wall_bottom(H, H, np.array([3.0, H])) - H                   # face on the top plane
    assert 1e-5 <= gap <= 1e-2        # clear of OCC's 1e-7 mm, far below a printer's resolution


def test_a_zoo_part_with_a_plateau_on_the_top_exports_one_step_solid(tmp_path):
    """The fit over a plateau on the wall-top plane touches that plane; with the STEP's
    region above the wall top starting exactly there, the last boolean came out empty
    ("STEP: 0 solids") and `pipeline shape` refused the optimiser's own result."""
    design, hf = _zoo_part("zoo3-isotropic-window-1.npz", ZOO_TOP_PLATEAU, step=True)
    assert np.mean(hf.z >= design.box.height - 1e-9) > 0.3            # a plateau on the top
    info = shape(design, hf, tmp_path)
    assert info["smoothing"]["exact"]
    assert info["step"]["reimported"]["solids"] == 1
    assert abs(info["step"]["volume_vs_stl_rel"]) < 1e-3


#: The default's optimum of zoo seed 8's isotropic-window-3: a funnel down to the window
#: SiPM (pipeline/ga/funnel.py), its spout and rim rounded to the smallest radius.
ZOO_FUNNEL = {
    "box": {"width": 91.32912948946674, "depth": 87.98511828837654, "height": 20.00174743848663},
    "sensor": {"face": "window", "center": [5.758436750712737, 45.16181096310387],
               "size": [4.690367825645544, 4.690367825645544]},
    "source": {"kind": "isotropic"},
    "optics": {"max_reflections": 50, "reflectivity": {
        "reflector": 0.9989692010044969, "walls": 0.9637819938637174, "window": 0.9092047810370617}}}


def test_a_funnel_is_built_as_the_optimiser_proposed_it(tmp_path):
    """The funnel's spout is as tight as the part may curve: the geometry stage must fit it
    through its nodes, not round it further, and export one closed solid (STL and STEP)."""
    import trimesh

    design, hf = _zoo_part("zoo8-isotropic-window-3-funnel.npz", ZOO_FUNNEL, step=True)
    j = np.argmin(np.abs(hf.x - 5.76))
    i = np.argmin(np.abs(hf.y - 45.16))
    assert hf.z[i, j] < np.median(hf.z) - 2.0                          # the spout over the SiPM
    info = shape(design, hf, tmp_path)
    assert info["smoothing"]["exact"] and info["smoothing"]["departure_max_mm"] <= EXACT_FIT_MM + 1e-12
    assert info["step"]["reimported"]["solids"] == 1
    mesh = trimesh.load(tmp_path / "reflector.stl")
    assert mesh.is_watertight and len(mesh.split(only_watertight=False)) == 1


#: A zoo optimum (seed 1, Lambertian light, a funnel over its window SiPM) whose face meets
#: the floor in a shallow valley between grid nodes.
ZOO_FLOOR_VALLEY = {
    "box": {"width": 83.51120631576717, "depth": 81.04487769557952, "height": 29.83678337720865},
    "sensor": {"face": "window", "center": [77.82987743718446, 58.97147527829754],
               "size": [4.810828806521981, 4.810828806521981]},
    "source": {"kind": "lambertian"},
    "optics": {"max_reflections": 50, "reflectivity": {
        "reflector": 0.9641513589505604, "walls": 0.9380981539293087, "window": 0.938149293263992}}}


def test_a_face_creased_by_the_floor_between_points_of_the_chord_estimate_is_meshed_within_tolerance(tmp_path):
    """The chord error peaks on a clip plane's crease, wherever it cuts a triangle: sampled at
    7 points per triangle, this face read under 0.04 mm where the rays up through the window
    found 0.0508 mm, and `pipeline shape` refused the optimiser's own result (mesh_tolerance
    0.05 mm).  Creased triangles are sampled on a 45-point lattice and refined until within."""
    design, hf = _zoo_part("zoo1-lambertian-window-2.npz", ZOO_FLOOR_VALLEY, step=False)
    info = shape(design, hf, tmp_path)
    dep = info["optical_face_departure"]
    assert dep["max_mm"] <= design.geometry.mesh_tolerance and dep["rays"] == 4000


#: A zoo optimum (seed 2) whose STEP solid is invalid with its face fitted to 0.5 um.
ZOO_TIGHT_STEP = {
    "box": {"width": 84.660542200236, "depth": 83.5803514559474, "height": 14.500417651734923},
    "sensor": {"face": "y1", "center": [71.49685092961892, 7.60967743827891],
               "size": [8.446432488834322, 8.446432488834322]},
    "source": {"kind": "isotropic"},
    "optics": {"max_reflections": 50, "reflectivity": {
        "reflector": 0.9713639030958797, "walls": 0.919259497537902, "window": 0.9548691375990993}}}


def test_a_part_whose_tight_fit_breaks_its_step_is_fitted_to_the_next_tolerance(tmp_path):
    """Fitted to 0.5 um, the spline bends more between the nodes, and this optimum's STEP
    solid is invalid (BRepCheck): `pipeline shape` refused the optimiser's own result.  It
    now fits the face to the next tolerance, 5 um, and records why the first was refused."""
    design, hf = _zoo_part("zoo2-isotropic-wall-2.npz", ZOO_TIGHT_STEP, step=True)
    info = shape(design, hf, tmp_path)
    sm = info["smoothing"]
    if sm["exact_fit_mm"] == EXACT_FIT_TIGHT_MM:   # OCC is not pinned: a later one may build it
        pytest.skip("this OCC version makes a valid STEP of the 0.5 um fit: no fallback to test")
    assert sm["exact"] and sm["exact_fit_mm"] == EXACT_FIT_MM
    assert [fit for fit, _ in sm["exact_fits_refused"]] == [EXACT_FIT_TIGHT_MM]
    assert "STEP" in sm["exact_fits_refused"][0][1]
    assert info["step"]["reimported"]["solids"] == 1
    assert abs(info["step"]["volume_vs_stl_rel"]) < 1e-3


def test_a_tight_fit_the_face_mesh_cannot_meet_falls_back_to_the_next_tolerance(tmp_path):
    """The same fallback on any CPU and OCC: the test above needs a STEP that OCC breaks,
    which it does not on every machine (on the Zen 5 of 2026-12-24 it skips).  Here the
    face's mesh refusal triggers it: with at most 4 subdivisions a cell, this optimum's
    0.5 um fit meets a chord tolerance of 17.74 um and its 5 um fit one of 17.20 um
    (bisected), so at 17.5 um only the looser fit makes a part."""
    name = "zoo-lambertian-wall-3.npz"
    design, hf = _zoo_part(name, ZOO_PARTS[name], step=False)
    design = design.replace(geometry=dataclasses.replace(design.geometry, max_refine=4,
                                                         mesh_tolerance=0.0175))
    sm = shape(design, hf, tmp_path)["smoothing"]
    assert sm["exact"] and sm["exact_fit_mm"] == EXACT_FIT_MM
    assert [fit for fit, _ in sm["exact_fits_refused"]] == [EXACT_FIT_TIGHT_MM]
    assert "geometry.mesh_tolerance" in sm["exact_fits_refused"][0][1]


#: A zoo optimum (seed 2, perfect mirrors) whose resonance is in the 64 x 64 grid's facets.
ZOO_FACET_RESONANCE = {
    "box": {"width": 147.10466466757453, "depth": 117.09987413483358, "height": 48.453897047370255},
    "sensor": {"face": "x1", "center": [23.362160367511592, 11.933958639494481],
               "size": [9.892949827937683, 9.892949827937683]},
    "source": {"kind": "parallel"},
    "optics": {"max_reflections": 50, "reflectivity": {"reflector": 1.0, "walls": 1.0, "window": 1.0}}}


def test_a_part_that_loses_its_surfaces_light_says_where_it_went(tmp_path, caplog):
    """Fitted through its nodes to 0.5 um, this optimum's part still catches 0.957 against
    0.986: the light was in the flat facets between the nodes.  `pipeline shape` says so,
    by verify's own rule, instead of leaving the user a bare verify failure."""
    design, hf = _zoo_part("zoo2p-parallel-wall-2.npz", ZOO_FACET_RESONANCE, step=False)
    design = design.replace(geometry=dataclasses.replace(design.geometry, efficiency_photons=20000))
    with caplog.at_level("WARNING", logger="pipeline.geometry.stage"):
        info = shape(design, hf, tmp_path)
    eff = info["efficiency"]
    assert info["smoothing"]["exact_fit_mm"] == EXACT_FIT_TIGHT_MM
    assert eff["smoothed"]["efficiency"] < 0.98 * eff["optimised"]["efficiency"]
    assert "facets" in eff["difference"]["note"] and "surface.nx" in eff["difference"]["note"]
    assert any("facets" in r.getMessage() for r in caplog.records)


def test_a_resonance_keeps_its_light_with_its_face_fitted_to_half_a_micrometre():
    """arapuca-parallel's default optimum, a radial profile at 0.98, is a resonance: with its
    face fitted through the nodes to 5 um its part caught 0.961.  Fitted to 0.5 um, the part's
    face (as the STL carries it) traces what the surface traces, on the same photons."""
    from pipeline.design import load_design
    from pipeline.surface_io import load_surface
    from pipeline.trace.kernel import trace_heightfield
    from pipeline.trace.scene import Scene

    design = load_design(Path(__file__).resolve().parents[1] / "designs" / "arapuca-parallel.toml")
    b = design.box
    hf = load_surface(Path(__file__).parent / "data" / "arapuca-parallel-radial.npz", b.width, b.depth, b.height)
    part = build_part(design, hf)
    assert part.smoothing.exact and part.smoothing.exact_fit_mm == EXACT_FIT_TIGHT_MM
    assert part.smoothing.departure_max <= EXACT_FIT_TIGHT_MM
    scene = Scene.from_design(design)
    surface = trace_heightfield(scene, hf, photons=20000, seed=5).efficiency
    face = trace_heightfield(scene, part.smoothed_heightfield, photons=20000, seed=5).efficiency
    assert surface > 0.97
    assert abs(face - surface) < 0.004     # 5 um: 0.9628 against 0.9804


def test_a_finer_input_grid_is_traced_at_the_same_spacing_not_eight_times_finer():
    """The face handed to the kernel keeps at most TRACE_CELLS_MAX cells a side: 8 x the
    127 cells of a directed beam's optimiser grid; its 255-node output grid is refined 4 x."""
    from types import SimpleNamespace

    from pipeline.geometry.stage import TRACE_CELLS_MAX, TRACE_REFINE_CREASED, Part

    def cap(nx, ny):
        grid = (np.linspace(0.0, 100.0, nx), np.linspace(0.0, 80.0, ny))
        return Part._refine_cap.fget(SimpleNamespace(input_grid=grid))

    assert cap(64, 64) >= TRACE_REFINE_CREASED and cap(128, 103) == TRACE_REFINE_CREASED   # as before
    assert cap(255, 205) == 4 and 254 * cap(255, 205) <= TRACE_CELLS_MAX
    assert cap(2000, 3) == 1


def test_the_exact_fits_symmetric_solve_matches_a_pivoting_solve_on_a_spline_system():
    """solve_spd (SuperLU without row pivoting) on the censored fit's kind of system.

    A = B^T W B + lam P + ridge for a bicubic spline on a 40 x 30 grid with
    a third of the nodes unweighted (a plateau): symmetric positive definite,
    so diagonal pivots must give partial pivoting's solution.
    """
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    rng = np.random.default_rng(3)
    def second_difference(n):
        return sp.diags([np.ones(n - 2), -2 * np.ones(n - 2), np.ones(n - 2)], [0, 1, 2], shape=(n - 2, n))
    def basis(n, m):     # each node a local blend of four neighbouring coefficients
        rows = np.repeat(np.arange(n), 4)
        cols = np.clip(np.floor(np.linspace(0, m - 4, n))[:, None] + np.arange(4), 0, m - 1).ravel()
        return sp.csr_matrix((np.tile([1, 4, 4, 1], n) / 10.0, (rows, cols)), shape=(n, m))
    Bx, By = basis(40, 20), basis(30, 16)
    B = sp.kron(Bx, By, format="csr")
    P = sp.kron(second_difference(20).T @ second_difference(20), sp.identity(16)) \
        + sp.kron(sp.identity(20), second_difference(16).T @ second_difference(16))
    weight = (rng.random(B.shape[0]) > 1 / 3).astype(float)
    A = (B.T @ sp.diags(weight) @ B + 1e-3 * P + 1e-10 * sp.identity(B.shape[1])).tocsc()
    b = B.T @ (weight * rng.normal(10.0, 2.0, B.shape[0]))
    x = solve_spd(A, b)
    assert np.abs(A @ x - b).max() < 1e-9 * np.abs(b).max()
    assert np.abs(x - spsolve(A, b)).max() < 1e-6
