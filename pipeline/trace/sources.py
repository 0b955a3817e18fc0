"""Photon sources and the counter-based random stream both tracers share.

Every random number is a pure function of (seed, photon index, draw index):
``uniform(key, photon, draw)`` hashes the three with SplitMix64's finaliser.
So a photon's history does not depend on which thread traced it, on how many
threads there are, or on which engine traced it: the kernel and the mesh
engine start the very same photons and make the very same survival draws.

Draw indices (per photon):
- ``DRAW_POSITION + 2*k, +1``: the k-th try of the start point (k < 32); a try
  that lands on a window sensor is rejected, so photons start outside it.
- ``DRAW_DIRECTION, +1``: the start direction.
- ``DRAW_SENSOR``: the sensor's detection-efficiency draw.
- ``DRAW_SURVIVAL + n``: survival of reflection n (1-based), only when R < 1.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pipeline.trace.scene import (
    P_DEPTH, P_FACE, P_SOURCE, P_U0, P_U1, P_V0, P_V1, P_WIDTH, WINDOW,
)

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
MIX1 = np.uint64(0xBF58476D1CE4E5B9)
MIX2 = np.uint64(0x94D049BB133111EB)
TWO_POW_M53 = 1.0 / 9007199254740992.0

DRAW_POSITION = 0
POSITION_TRIES = 32
DRAW_DIRECTION = 64
DRAW_SENSOR = 66
DRAW_SURVIVAL = 67

#: Start height above the window (mm): a hair above z = 0 so that no engine
#: reports the window the photon sits on.
START_Z = 1e-4


@njit(cache=True, inline="always")
def _mix64(z):
    z = (z ^ (z >> np.uint64(30))) * MIX1
    z = (z ^ (z >> np.uint64(27))) * MIX2
    return z ^ (z >> np.uint64(31))


@njit(cache=True)
def stream_key(seed):
    """The 64-bit key of a run's stream, from its integer seed (>= 0)."""
    return _mix64(np.uint64(seed) * GOLDEN + MIX2)


@njit(cache=True, inline="always")
def uniform(key, photon, draw):
    """A uniform float64 in [0, 1) for (key, photon, draw)."""
    z = _mix64(key ^ (np.uint64(photon) * GOLDEN))
    z = _mix64(z + np.uint64(draw) * MIX1 + GOLDEN)
    return np.float64(z >> np.uint64(11)) * TWO_POW_M53


@njit(cache=True, inline="always")
def start_photon(width, depth, source, window_sensor, u0, u1, v0, v1, key, photon):
    """Start point and direction of one photon (scalar arguments only).

    Scalars rather than the params array: numba reference-counts every array
    passed into an inlined call, and on this machine those atomic counts cost
    more than the tracing itself.

    Parameters
    ----------
    source : int
        0 parallel, 1 isotropic, 2 lambertian.
    window_sensor : bool
        True when the sensor rectangle [u0, u1] x [v0, v1] is on the window:
        start points inside it are redrawn.

    Returns
    -------
    (ox, oy, oz, dx, dy, dz) : floats; origin in mm on the window, unit direction.
    """
    x = 0.0
    y = 0.0
    for k in range(POSITION_TRIES):
        x = uniform(key, photon, DRAW_POSITION + 2 * k) * width
        y = uniform(key, photon, DRAW_POSITION + 2 * k + 1) * depth
        if not (window_sensor and u0 <= x <= u1 and v0 <= y <= v1):
            break
    if source == 0:  # parallel beam along +z
        return x, y, START_Z, 0.0, 0.0, 1.0
    u = uniform(key, photon, DRAW_DIRECTION)
    v = uniform(key, photon, DRAW_DIRECTION + 1)
    # 1 - u lies in (0, 1]: no photon starts parallel to the window.
    if source == 1:   # isotropic: uniform in solid angle, cos(theta) uniform
        cos_t = 1.0 - u
    else:             # lambertian: cosine-weighted, cos^2(theta) uniform
        cos_t = np.sqrt(1.0 - u)
    sin_t = np.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    phi = 2.0 * np.pi * v
    return x, y, START_Z, sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t


@njit(cache=True)
def sample_photons(params, key, first, n):
    """Origins (n, 3) and unit directions (n, 3) of photons first .. first+n-1."""
    origins = np.empty((n, 3))
    dirs = np.empty((n, 3))
    width, depth, source = params[P_WIDTH], params[P_DEPTH], int(params[P_SOURCE])
    window_sensor = int(params[P_FACE]) == WINDOW
    u0, u1, v0, v1 = params[P_U0], params[P_U1], params[P_V0], params[P_V1]
    for i in range(n):
        ox, oy, oz, dx, dy, dz = start_photon(width, depth, source, window_sensor,
                                              u0, u1, v0, v1, key, first + i)
        origins[i, 0], origins[i, 1], origins[i, 2] = ox, oy, oz
        dirs[i, 0], dirs[i, 1], dirs[i, 2] = dx, dy, dz
    return origins, dirs
