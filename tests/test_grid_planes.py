"""The kernel's triangle planes (pipeline.trace.grid.heightfield_planes)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.trace.grid import heightfield_planes


def _grid(rng, nx, ny, lead=()):
    x = np.sort(rng.uniform(0.0, 90.0, nx))
    y = np.sort(rng.uniform(0.0, 60.0, ny))
    return x, y, rng.uniform(0.2, 15.0, lead + (ny, nx))


@pytest.mark.parametrize("lead", [(), (5,), (2, 3)])
def test_each_triangle_plane_passes_through_its_three_nodes(lead):
    x, y, z = _grid(np.random.default_rng(3), 11, 7, lead)
    planes, cmin, cmax = heightfield_planes(x, y, z)
    assert planes.shape == lead + (6, 10, 2, 4) and cmin.shape == lead + (6, 10)
    X, Y = np.meshgrid(x, y)

    def at(k, xs, ys):
        p = planes[..., k, :]
        return p[..., 0] * xs + p[..., 1] * ys + p[..., 2]

    c00 = (X[:-1, :-1], Y[:-1, :-1], z[..., :-1, :-1])
    c10 = (X[:-1, 1:], Y[:-1, 1:], z[..., :-1, 1:])
    c01 = (X[1:, :-1], Y[1:, :-1], z[..., 1:, :-1])
    c11 = (X[1:, 1:], Y[1:, 1:], z[..., 1:, 1:])
    for k, corners in ((0, (c00, c10, c11)), (1, (c00, c11, c01))):
        for xs, ys, zs in corners:
            np.testing.assert_allclose(at(k, xs, ys), zs, rtol=0, atol=1e-9)
        a, b, n = planes[..., k, 0], planes[..., k, 1], planes[..., k, 3]
        np.testing.assert_allclose(n * np.sqrt(a * a + b * b + 1.0), 1.0, rtol=1e-14)
    corners = np.stack([z[..., :-1, :-1], z[..., :-1, 1:], z[..., 1:, :-1], z[..., 1:, 1:]])
    assert np.array_equal(cmin, corners.min(axis=0)) and np.array_equal(cmax, corners.max(axis=0))
