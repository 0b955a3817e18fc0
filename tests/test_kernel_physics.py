"""Physical truths for the heightfield kernel."""

from __future__ import annotations

import dataclasses

import numba
import numpy as np
import pytest
from scipy import stats

from pipeline.surface_io import Heightfield
from pipeline.trace.kernel import trace_heightfield, trace_paths, trace_population
from pipeline.trace.sources import sample_photons, stream_key

from helpers import antenna_scene, arapuca_scene, paraboloid, random_smooth


def test_paraboloid_focuses_parallel_beam_on_window_sensor():
    r = trace_heightfield(antenna_scene("parallel"), paraboloid(128), 100_000, seed=7)
    assert r.efficiency >= 0.99
    # every detected photon took exactly one reflection, on the paraboloid
    assert r.histogram[1] >= 0.99 * r.photons


def test_flat_top_parallel_beam_never_reaches_a_wall_sensor():
    hf = Heightfield.flat(100.0, 80.0, 12.0, 32, 32)
    r = trace_heightfield(arapuca_scene("parallel"), hf, 20_000, seed=3)
    assert r.detected == 0
    assert r.efficiency == 0.0
    assert r.lost_limit == r.photons  # bounces straight up and down to the limit


@pytest.mark.parametrize("source", ["parallel", "isotropic", "lambertian"])
@pytest.mark.parametrize("face", ["x0", "window"])
def test_perfect_mirrors_lose_photons_only_at_the_limit(source, face):
    scene = arapuca_scene(source, face)
    r = trace_heightfield(scene, random_smooth(4), 20_000, seed=11)
    assert r.absorbed == 0 and r.escaped == 0
    assert r.detected + r.lost_limit == r.photons


@pytest.mark.parametrize("k", [1, 3, 10, 25])
def test_survival_after_k_reflections_follows_r_to_the_k(k):
    # Flat top, parallel beam, wall sensor: nothing is detected, so every photon
    # either is absorbed or survives all k reflections and is lost at the limit.
    scene = arapuca_scene("parallel").replace(max_reflections=k, r_reflector=0.9,
                                              r_walls=0.9, r_window=0.9)
    n = 40_000
    r = trace_heightfield(scene, Heightfield.flat(100.0, 80.0, 12.0), n, seed=5)
    p = 0.9 ** k
    sigma = np.sqrt(p * (1 - p) / n)
    assert abs(r.lost_limit / n - p) < 4 * sigma
    assert r.lost_limit + r.absorbed == n


def test_survival_applies_per_surface_kind():
    # Only the window absorbs: photons of a parallel beam under a flat top meet
    # the window on every second reflection.
    k = 10
    scene = arapuca_scene("parallel").replace(max_reflections=k, r_window=0.8)
    r = trace_heightfield(scene, Heightfield.flat(100.0, 80.0, 12.0), 40_000, seed=5)
    p = 0.8 ** (k // 2)
    assert abs(r.lost_limit / r.photons - p) < 4 * np.sqrt(p * (1 - p) / r.photons)


def test_sensor_efficiency_scales_detection():
    scene = antenna_scene("parallel")
    full = trace_heightfield(scene, paraboloid(64), 40_000, seed=2)
    half_sensor = dataclasses.replace(scene.sensors[0], efficiency=0.5)
    half = trace_heightfield(scene.replace(sensors=(half_sensor,)), paraboloid(64), 40_000, seed=2)
    p = 0.5 * full.efficiency
    assert abs(half.efficiency - p) < 4 * np.sqrt(p * (1 - p) / half.photons)
    assert half.absorbed == full.detected - half.detected


def _directions(source, n=200_000):
    scene = arapuca_scene(source)
    return sample_photons(scene.params, np.uint64(stream_key(9)), 0, n)[:2]


def test_isotropic_sampler_is_uniform_in_solid_angle():
    o, d = _directions("isotropic")
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert d[:, 2].min() > 0
    # uniform solid angle over the hemisphere: cos(theta) ~ U(0, 1), phi ~ U(0, 2 pi)
    assert stats.kstest(d[:, 2], "uniform").pvalue > 1e-3
    phi = np.arctan2(d[:, 1], d[:, 0]) % (2 * np.pi)
    assert stats.kstest(phi / (2 * np.pi), "uniform").pvalue > 1e-3


def test_lambertian_sampler_is_cosine_weighted():
    o, d = _directions("lambertian")
    # cosine-weighted: P(cos theta < c) = c^2
    assert stats.kstest(d[:, 2] ** 2, "uniform").pvalue > 1e-3
    assert stats.kstest(d[:, 2], "uniform").pvalue < 1e-6  # and it is not isotropic


def test_start_points_are_uniform_on_the_window_outside_a_window_sensor():
    scene = arapuca_scene("parallel", "window")
    o, d, _ = sample_photons(scene.params, np.uint64(stream_key(4)), 0, 200_000)
    u0, u1, v0, v1 = scene.rect
    inside = (o[:, 0] >= u0) & (o[:, 0] <= u1) & (o[:, 1] >= v0) & (o[:, 1] <= v1)
    assert not inside.any()
    assert np.all(o[:, 2] == pytest.approx(1e-4))
    assert stats.kstest(o[:, 0] / 100.0, "uniform").pvalue > 1e-3
    assert np.all(d == np.array([0.0, 0.0, 1.0]))


def test_same_seed_same_result_at_one_and_two_threads():
    scene = arapuca_scene("isotropic")
    hf = random_smooth(1)
    before = numba.get_num_threads()
    try:
        results = []
        for threads in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            numba.set_num_threads(threads)
            results.append(trace_heightfield(scene, hf, 30_000, seed=21))
    finally:
        numba.set_num_threads(before)
    a, b = results
    assert (a.detected, a.lost_limit, a.segments) == (b.detected, b.lost_limit, b.segments)
    assert np.array_equal(a.histogram, b.histogram)
    other = trace_heightfield(scene, hf, 30_000, seed=22)
    assert other.segments != a.segments


def test_photon_ranges_continue_one_stream():
    scene = arapuca_scene("isotropic")
    hf = random_smooth(2)
    whole = trace_heightfield(scene, hf, 20_000, seed=3)
    first = trace_heightfield(scene, hf, 12_000, seed=3)
    rest = trace_heightfield(scene, hf, 8_000, seed=3, first_photon=12_000)
    assert first.detected + rest.detected == whole.detected
    assert first.segments + rest.segments == whole.segments


def test_population_matches_single_traces_and_batches_add_up():
    scene = arapuca_scene("isotropic")
    surfaces = [random_smooth(s) for s in (5, 6, 7)]
    zs = np.stack([hf.z for hf in surfaces])
    pop = trace_population(scene, surfaces[0].x, surfaces[0].y, zs, 6_000, seed=8, batches=5)
    assert pop.detected_by_batch.shape == (3, 5)
    for hf, det in zip(surfaces, pop.detected):
        assert trace_heightfield(scene, hf, 6_000, seed=8).detected == det
    assert np.array_equal(pop.detected_by_batch.sum(axis=1), pop.detected)


def test_nonuniform_grid_traces_the_same_surface():
    # A plane z = 8 + 0.05 x is represented exactly on any grid: a uniform and a
    # strongly graded grid must give identical photon histories.
    scene = arapuca_scene("isotropic")
    f = lambda X, Y: 8.0 + 0.05 * X + 0.02 * Y
    uniform = Heightfield.from_function(100.0, 80.0, 33, 29, f)
    x = 100.0 * np.linspace(0, 1, 41) ** 2
    y = 80.0 * np.sqrt(np.linspace(0, 1, 23))
    X, Y = np.meshgrid(x, y)
    graded = Heightfield(x, y, f(X, Y))
    a = trace_heightfield(scene, uniform, 20_000, seed=4)
    b = trace_heightfield(scene, graded, 20_000, seed=4)
    assert abs(a.detected - b.detected) <= 2  # same photons; only rounding differs
    assert abs(a.segments - b.segments) <= 0.001 * a.segments


def test_paths_start_on_the_window_and_stay_in_the_box():
    scene = antenna_scene("parallel")
    paths = trace_paths(scene, paraboloid(64), 20, seed=1)
    assert len(paths) == 20
    for pts, outcome in paths:
        assert pts[0, 2] == pytest.approx(1e-4)
        assert np.all(pts[:, :2] >= -1e-9) and np.all(pts[:, 0] <= 100 + 1e-9)
        assert np.all(pts[:, 2] <= 40 + 1e-6)
