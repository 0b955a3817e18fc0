"""The Fourier chromosome, the height bounds and the spherical initial population."""

import numpy as np
import pytest

from pipeline.design import design_from_dict
from pipeline.ga.bounds import clip_heights, height_floor
from pipeline.ga.chromosome import FourierChromosome
from pipeline.ga.population import detector_centre, sphere_radii, sphere_sections

from helpers import benchmark_module


def _design(face="x0", center=(40.0, 7.5), height=15.0):
    return design_from_dict({
        "name": "t", "box": {"width": 100.0, "depth": 80.0, "height": height},
        "sensor": {"face": face, "center": list(center), "size": [6.0, 6.0]},
        "source": {"kind": "parallel"}, "surface": {"nx": 33, "ny": 24, "modes": 0}})


@pytest.mark.parametrize("nx, ny", [(8, 8), (9, 7), (33, 24), (64, 64)])
def test_fft_round_trip_of_a_surface(nx, ny):
    x, y = np.linspace(0, 100, nx), np.linspace(0, 80, ny)
    X, Y = np.meshgrid(x, y)
    z = 10 + 3 * np.sin(X / 7.0) * np.cos(Y / 5.0) + 0.01 * X
    c = FourierChromosome(nx, ny)
    assert c.size == nx * ny  # the genes are exactly the grid's degrees of freedom
    genes = c.encode(z)
    np.testing.assert_allclose(c.decode(genes), z, atol=1e-12)
    np.testing.assert_allclose(c.encode(c.decode(genes)), genes, atol=1e-12)
    assert genes[0] == pytest.approx(z.mean())  # DC gene = mean height, mm


def test_truncated_chromosome_keeps_low_modes_exactly():
    c = FourierChromosome(32, 32, modes=4)
    assert c.size == (2 * 4 - 1) ** 2
    rng = np.random.default_rng(0)
    genes = rng.normal(size=(3, c.size))
    z = c.decode(genes)
    assert z.shape == (3, 32, 32)
    np.testing.assert_allclose(c.encode(z), genes, atol=1e-12)
    # a band-limited surface survives; a high mode is dropped
    x = np.arange(32) / 32
    smooth = np.cos(2 * np.pi * 2 * x)[None, :] + np.sin(2 * np.pi * 3 * x)[:, None]
    np.testing.assert_allclose(c.decode(c.encode(smooth)), smooth, atol=1e-12)
    rough = np.cos(2 * np.pi * 9 * x)[None, :].repeat(32, 0)
    np.testing.assert_allclose(c.decode(c.encode(rough)), 0.0, atol=1e-12)


def test_genes_are_ordered_low_frequency_first():
    c = FourierChromosome(16, 16, modes=4)
    ky = np.where(c.rows <= 8, c.rows, c.rows - 16)
    level = np.maximum(np.abs(ky), c.cols)
    assert np.all(np.diff(level) >= 0)
    assert level[0] == 0 and not c.imag[0]


def test_wall_sensor_stays_uncovered():
    d = _design()
    x, y = np.linspace(0, 100, 33), np.linspace(0, 80, 24)
    floor = height_floor(d, x, y)
    z = clip_heights(np.zeros((24, 33)), floor, 15.0)
    on_sensor = (y >= 37) & (y <= 43)
    assert np.all(z[on_sensor, 0] >= 10.5)  # the sensor's top edge
    assert np.all(z > 0) and np.all(z <= 15.0)
    assert z[0, 0] == pytest.approx(0.02 * 15)


@pytest.mark.parametrize("face, center", [("window", (50.0, 40.0)), ("x0", (40.0, 7.5)),
                                          ("y1", (30.0, 5.0))])
def test_initial_spheres_inside_the_box_and_centred_on_the_detector(face, center):
    d = _design(face, center, height=50.0 if face == "window" else 15.0)
    x, y = np.linspace(0, 100, 101), np.linspace(0, 80, 81)
    radii = sphere_radii(d, 20)
    assert np.all(np.diff(radii) > 0)
    floor = height_floor(d, x, y)
    zs = sphere_sections(d, x, y, radii, floor)
    assert zs.shape == (20, 81, 101)
    assert np.all(zs > 0) and np.all(zs <= d.box.height)
    c = detector_centre(d)
    X, Y = np.meshgrid(x, y)
    for R, z in zip(radii, zs):
        # where the section is neither clipped nor floored it is the sphere about c
        free = (z > floor + 1e-9) & (z < d.box.height - 1e-9)
        if free.sum() < 10:
            continue
        dist = np.sqrt((X - c[0]) ** 2 + (Y - c[1]) ** 2 + (z - c[2]) ** 2)
        np.testing.assert_allclose(dist[free], R, rtol=1e-9)
    # the largest section reaches the farthest top corner: the flat top
    np.testing.assert_allclose(zs[-1], d.box.height, atol=1e-6)


@pytest.mark.parametrize("nx, ny, modes", [(64, 64, 0), (63, 31, 0), (64, 48, 5), (17, 16, 4), (2, 5, 0)])
def test_decoding_is_the_complex_assembly_to_the_bit(nx, ny, modes):
    # decode scatters the genes into the spectrum's float view; a run's bytes
    # depend on every height being what the complex additions gave, signed zeros too
    complex_add_decode = benchmark_module("ga_step_overhead").complex_add_decode
    c = FourierChromosome(nx, ny, modes)
    genes = np.random.default_rng(4).normal(size=(6, c.size))
    genes[0] = 0.0
    genes[1] = -0.0
    genes[2, ::3] = -0.0
    assert c.decode(genes).tobytes() == complex_add_decode(c, genes).tobytes()
    assert c.decode(genes[3]).tobytes() == complex_add_decode(c, genes[3]).tobytes()
    assert c.decode(genes[:0]).shape == (0, ny, nx)
