"""The numba loops that prepare each candidate reproduce numpy's expressions.

The kernel's triangle planes and block bounds (pipeline.trace.grid), the
slope and curvature measures (pipeline.geometry.limits) and the skirt blend
of the fabrication limits (pipeline.ga.fabrication) were numpy expressions;
they are loops now, for speed (docs/benchmarks.md, optimize_profile).  The
numpy expressions live on here as the references: the planes, bounds, slopes
and projected heights must be the same to the bit, so that every result
the optimiser gave before is still the one it gives.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.ga.fabrication import FabricationLimits, blend_width, soft_max
from pipeline.geometry.limits import max_curvature, max_slope
from pipeline.trace.grid import BLOCK_CELLS, block_bounds, heightfield_planes


def reference_planes(x, y, z):
    z00, z10, z01, z11 = z[..., :-1, :-1], z[..., :-1, 1:], z[..., 1:, :-1], z[..., 1:, 1:]
    hx, hy = np.diff(x)[None, :], np.diff(y)[:, None]
    xi, yj = x[:-1][None, :], y[:-1][:, None]
    planes = np.empty(z00.shape + (2, 4))
    for k, (a, b) in enumerate((((z10 - z00) / hx, (z11 - z10) / hy),
                                ((z11 - z01) / hx, (z01 - z00) / hy))):
        planes[..., k, 0] = a
        planes[..., k, 1] = b
        planes[..., k, 2] = z00 - a * xi - b * yj
        planes[..., k, 3] = 1.0 / np.sqrt(a * a + b * b + 1.0)
    corners = np.stack([z00, z10, z01, z11])
    return planes, corners.min(axis=0), corners.max(axis=0)


def reference_blocks(cmin, cmax):
    sy = np.arange(0, cmin.shape[-2], BLOCK_CELLS)
    sx = np.arange(0, cmin.shape[-1], BLOCK_CELLS)
    return (np.minimum.reduceat(np.minimum.reduceat(cmin, sy, axis=-2), sx, axis=-1),
            np.maximum.reduceat(np.maximum.reduceat(cmax, sy, axis=-2), sx, axis=-1))


def reference_slope(z, x, y):
    n = len(z)
    gx = np.abs(np.diff(z, axis=2) / np.diff(x)).reshape(n, -1)
    gy = np.abs(np.diff(z, axis=1) / np.diff(y)[:, None]).reshape(n, -1)
    out = np.zeros(n)
    for g in (gx, gy):
        if g.shape[1]:
            out = np.maximum(out, g.max(axis=1))
    return out


def reference_curvature(z, x, y, lower, upper):
    free = (z > np.asarray(lower) + 1e-9) & (z < upper - 1e-9)
    n, out = len(z), np.zeros(len(z))
    for axis, h in ((2, np.diff(x)), (1, np.diff(y))):
        zt, ft = np.moveaxis(z, axis, -1), np.moveaxis(free, axis, -1)
        if zt.shape[-1] < 3:
            continue
        second = 2.0 * ((zt[..., 2:] - zt[..., 1:-1]) / h[1:] - (zt[..., 1:-1] - zt[..., :-2]) / h[:-1]) \
            / (h[1:] + h[:-1])
        first = (zt[..., 2:] - zt[..., :-2]) / (h[1:] + h[:-1])
        k = np.abs(second) / (1.0 + first**2) ** 1.5
        ok = ft[..., 2:] & ft[..., 1:-1] & ft[..., :-2]
        out = np.maximum(out, np.where(ok, k, 0.0).reshape(n, -1).max(axis=1))
    return out


def _grids(rng, uniform):
    """Grids whose cells fill whole blocks and leave ragged ones, uniform (linspace) or not."""
    for nx, ny in ((2, 2), (11, 7), (17, 9), (33, 26)):
        if uniform:
            yield np.linspace(0.0, 90.0, nx), np.linspace(0.0, 60.0, ny)
        else:
            yield np.sort(rng.uniform(0.0, 90.0, nx)), np.sort(rng.uniform(0.0, 60.0, ny))


def _surfaces(rng, x, y, lead):
    """Rough (random nodes) and smooth (most second differences far below the largest)."""
    X, Y = np.meshgrid(x, y)
    smooth = 7.0 + 5.0 * np.sin(X / 20.0) * np.cos(Y / 15.0) + 0.02 * X
    yield rng.uniform(0.2, 15.0, lead + X.shape)
    yield smooth + rng.normal(0.0, 0.01, lead + X.shape)


@pytest.mark.parametrize("uniform", [True, False])
@pytest.mark.parametrize("lead", [(), (5,), (2, 3)])
def test_planes_and_block_bounds_are_numpys_to_the_bit(uniform, lead):
    rng = np.random.default_rng(11)
    for x, y in _grids(rng, uniform):
        for z in _surfaces(rng, x, y, lead):
            got, want = heightfield_planes(x, y, z), reference_planes(x, y, z)
            for g, w in zip(got, want):
                assert g.shape == w.shape and g.flags.c_contiguous and np.array_equal(g, w)
            for g, w in zip(block_bounds(got[1], got[2]), reference_blocks(want[1], want[2])):
                assert g.shape == w.shape and np.array_equal(g, w)


@pytest.mark.parametrize("uniform", [True, False])
def test_slope_and_curvature_are_numpys(uniform):
    rng = np.random.default_rng(12)
    compared = 0
    for x, y in _grids(rng, uniform):
        for z in _surfaces(rng, x, y, (4,)):
            assert np.array_equal(max_slope(z, x, y), reference_slope(z, x, y))
            # the lower bound as a height, as heights per node, as a height per grid
            for lower in (3.0, rng.uniform(0.0, 6.0, z.shape[1:]), rng.uniform(0.0, 6.0, (4, 1, 1))):
                got = max_curvature(z, x, y, lower, 13.0)
                want = reference_curvature(z, x, y, lower, 13.0)
                # numpy's power may be a vector routine an ulp away from libm's
                np.testing.assert_allclose(got, want, rtol=1e-13, atol=0.0)
                compared += int((want > 0).sum())
    assert compared > 50


def test_curvature_is_not_the_largest_second_difference_on_a_slope():
    """A steep step has the larger z'' but, divided by (1 + z'^2)^1.5, the smaller
    curvature: the loop's shortcut (the power skipped where |z''| cannot beat
    the maximum so far) must not stand |z''| in for the curvature."""
    x = np.linspace(0.0, 40.0, 41)
    y = np.linspace(0.0, 4.0, 5)
    step = 20.0 * np.tanh((x - 10.0) / 3.0)                       # |z''| up to 1.7 where z' ~ 4
    bump = 0.15 * np.maximum(0.0, 1.0 - np.abs(x - 32.0))         # z'' = -0.3 where z' ~ 0
    z = np.broadcast_to(step + bump, (5, 41))[None].copy()
    second = np.abs(np.diff(z[0, 0], 2))                          # [k]: node k + 1
    assert second.max() > 1.5 and second[31] == pytest.approx(0.3, rel=1e-3)
    got = max_curvature(z, x, y, -100.0, 100.0)
    assert got == pytest.approx(reference_curvature(z, x, y, -100.0, 100.0), rel=1e-13)
    assert got[0] == pytest.approx(0.3, rel=1e-3)


@pytest.mark.parametrize("uniform", [True, False])
def test_the_skirt_blend_is_numpys_soft_max_to_the_bit(uniform):
    rng = np.random.default_rng(13)
    for x, y in _grids(rng, uniform):
        if x.size < 3 or y.size < 3:
            continue
        X, Y = np.meshgrid(x, y)
        skirts = np.stack([12.0 - 0.5 * np.hypot(X - 10.0, Y), 9.0 - 0.3 * np.abs(Y - 30.0)])
        limits = FabricationLimits(x, y, 1.0, skirts, 14.0, np.tan(np.radians(50.0)), 4.0)
        for z in _surfaces(rng, x, y, (3,)):
            want = z
            for skirt in skirts:
                want = soft_max(want, skirt, blend_width(want, skirt, x, y, limits.min_radius))
            want = np.clip(want, limits.floor, limits.height)
            got = limits.project(z)
            assert got.shape == z.shape and np.array_equal(got, want)
            assert np.array_equal(limits.project(z[0]), want[0])
            # somewhere the blend is at work (not the plain maximum)
            assert (np.abs(got - np.clip(np.maximum(np.maximum(z, skirts[0]), skirts[1]), 1.0, 14.0))
                    > 1e-6).any()
