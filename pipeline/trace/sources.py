"""Photon sources and the counter-based random stream every engine shares.

Every random number is a pure function of (seed, photon index, draw index):
``uniform(key, photon, draw)`` hashes the three with SplitMix64's finaliser.
So a photon's history does not depend on which thread traced it, on how many
threads there are, or on which engine traced it: the kernel and the mesh
engine start the very same photons and make the very same draws.

Draw indices (per photon).  An index keeps its meaning for ever; new draws
get new indices:
- ``DRAW_POSITION + 2*k, +1``: the k-th try of the start point (k < 32); a try
  that lands on a window sensor is rejected, so photons start outside them.
  The guide source uses the first try for its (x, y).
- ``DRAW_DIRECTION, +1``: the start direction.
- ``DRAW_SENSOR``: the detection draw of the photon's first sensor hit.
- ``DRAW_SURVIVAL + n``: survival of reflection n (1-based), only when R < 1
  (the sensor's reflectivity included).
- ``DRAW_START_Z``: the guide source's height inside the guide.
- ``DRAW_EVENT + EVENT_STRIDE * m + j``: the draws of the interaction that
  ends the photon's segment m (1-based), j one of `pipeline.trace.interaction`'s
  ``J_*`` (transmission or Fresnel choice, diffuse choice, Lambertian
  direction, bulk absorption, detection at a later sensor hit).  Far above
  every survival index (reflections are capped long before 2^32).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from pipeline.trace.scene import (
    GUIDE, LOW, P_DEPTH, P_G_BOTTOM, P_G_TOP, P_N_SENSORS, P_SENSORS, P_SOURCE, P_START_Z, P_WIDTH,
    S_FACE, S_U0, S_U1, S_V0, S_V1, SENSOR_STRIDE, WINDOW,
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
DRAW_START_Z = 1 << 31
DRAW_EVENT = 1 << 32
EVENT_STRIDE = 8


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
def _on_window_sensor(params, x, y):
    """Is the window point (x, y) on a window sensor?"""
    for k in range(int(params[P_N_SENSORS])):
        b = P_SENSORS + SENSOR_STRIDE * k
        if (params[b + S_FACE] == WINDOW and params[b + S_U0] <= x <= params[b + S_U1]
                and params[b + S_V0] <= y <= params[b + S_V1]):
            return True
    return False


@njit(cache=True, inline="always")
def start_photon(params, key, photon):
    """Start point, direction and region of one photon.

    Sources 0 parallel (+z), 1 isotropic (upper hemisphere), 2 lambertian
    start uniformly on the window, `params[P_START_Z]` above it, outside every
    window sensor (up to 32 tries), in region LOW.  Source 3 (guide) starts
    uniformly inside the guide, isotropic over the full sphere, in region GUIDE.

    Returns
    -------
    (ox, oy, oz, dx, dy, dz, region) : origin in mm, unit direction, region.
    """
    width, depth, source = params[P_WIDTH], params[P_DEPTH], int(params[P_SOURCE])
    x = 0.0
    y = 0.0
    if source == 3:   # inside the guide, isotropic over the full sphere
        x = uniform(key, photon, DRAW_POSITION) * width
        y = uniform(key, photon, DRAW_POSITION + 1) * depth
        bottom, top = params[P_G_BOTTOM], params[P_G_TOP]
        eps = 1e-9 * (top - bottom)
        z = bottom + (top - bottom) * uniform(key, photon, DRAW_START_Z)
        z = min(max(z, bottom + eps), top - eps)
        cos_t = 1.0 - 2.0 * uniform(key, photon, DRAW_DIRECTION)
        phi = 2.0 * np.pi * uniform(key, photon, DRAW_DIRECTION + 1)
        sin_t = np.sqrt(max(0.0, 1.0 - cos_t * cos_t))
        return x, y, z, sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t, GUIDE
    for k in range(POSITION_TRIES):
        x = uniform(key, photon, DRAW_POSITION + 2 * k) * width
        y = uniform(key, photon, DRAW_POSITION + 2 * k + 1) * depth
        if not _on_window_sensor(params, x, y):
            break
    z0 = params[P_START_Z]
    if source == 0:  # parallel beam along +z
        return x, y, z0, 0.0, 0.0, 1.0, LOW
    u = uniform(key, photon, DRAW_DIRECTION)
    v = uniform(key, photon, DRAW_DIRECTION + 1)
    # 1 - u lies in (0, 1]: no photon starts parallel to the window.
    if source == 1:   # isotropic: uniform in solid angle, cos(theta) uniform
        cos_t = 1.0 - u
    else:             # lambertian: cosine-weighted, cos^2(theta) uniform
        cos_t = np.sqrt(1.0 - u)
    sin_t = np.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    phi = 2.0 * np.pi * v
    return x, y, z0, sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t, LOW


@njit(cache=True)
def sample_photons(params, key, first, n):
    """Origins (n, 3), unit directions (n, 3) and regions (n,) of photons first .. first+n-1."""
    origins = np.empty((n, 3))
    dirs = np.empty((n, 3))
    regions = np.empty(n, dtype=np.int8)
    for i in range(n):
        ox, oy, oz, dx, dy, dz, region = start_photon(params, key, first + i)
        origins[i, 0], origins[i, 1], origins[i, 2] = ox, oy, oz
        dirs[i, 0], dirs[i, 1], dirs[i, 2] = dx, dy, dz
        regions[i] = region
    return origins, dirs, regions
