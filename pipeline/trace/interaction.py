"""The physics of one interaction, written once and called by every engine.

An engine answers only "where does this photon's straight segment end": the
surface id it hits (or none), the hit point, the surface's unit normal, and
which sensor (if any) holds the point.  Then it calls `interact`, which
applies the physics -- escape, bulk absorption in the guide, detection,
absorption, Fresnel refraction or reflection, dichroic transmission,
specular or Lambertian reflection, the reflection cap -- and returns the
photon's fate (or ALIVE), its new direction and region.  The heightfield
kernel (`pipeline.trace.kernel`) and the Embree mesh engine
(`pipeline.trace.mesh`) both call it, so they cannot disagree on physics;
only on geometry.

`interact` and the helpers it calls take scalars only -- the scene's
constants arrive as one tuple of floats, `physics(params)`, built once per
block of photons -- because numba reference-counts (atomically) every array
an inlined function touches, and per hit that cost more than the physics
(measured: a first `interact` that read the params vector made the kernel
21 % slower on arapuca-isotropic, 7 ns a segment).  The two lookups that need the
scene's tables, `sensor_at` (which sensor holds a point) and
`window_transmission` (the dichroic's T at an angle), take the params vector
and are called only for hits that need them (`face_has_sensor`,
`is_dichroic_window`).  Everything draws its random numbers from the shared
counter-based stream (`pipeline.trace.sources`), so two engines that find the
same hits make the same draws.

Conventions: directions are unit vectors; a normal passed in faces the
incoming photon (``d . n < 0``), i.e. it points back into the medium the
photon comes from.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pipeline.trace.scene import (
    GUIDE, GUIDE_BOTTOM, GUIDE_TOP, HIGH, LOW, P_D_REFLECTOR, P_D_WALLS, P_D_WINDOW, P_G_ATTENUATION,
    P_G_INDEX, P_HEIGHT, P_MAXREF, P_MEDIUM_INDEX, P_N_SENSORS, P_R_REFLECTOR, P_R_WALLS,
    P_R_WINDOW, P_SENSORS, P_TABLE, P_TABLE_N, P_WINDOW_KIND, REFLECTOR, S_EFFICIENCY, S_FACE,
    S_REFLECTIVITY, S_U0, S_U1, S_V0, S_V1, SENSOR_STRIDE, WINDOW, X0, X1, Y0, Y1,
)
from pipeline.trace.sources import DRAW_EVENT, DRAW_SENSOR, DRAW_SURVIVAL, EVENT_STRIDE, uniform

# ---- fates: how a photon ends (one code per photon) --------------------------
#: Not ended: the photon goes on.
ALIVE = -1
LOST_AT_CAP = 0        # it would have made reflection max_reflections + 1
ESCAPED_WINDOW = 1     # transmitted out through a dichroic window
ESCAPED_GAP = 2        # left the box elsewhere: a gap in the reflector, over the walls
ABSORBED_REFLECTOR = 3
ABSORBED_WALLS = 4
ABSORBED_WINDOW = 5
ABSORBED_SENSORS = 6   # reached a sensor and was neither detected nor reflected
ABSORBED_GUIDE = 7     # bulk absorption inside the light guide
#: Detected by sensor k: fate DETECTED + k.
DETECTED = 8
FATE_NAMES = ("lost_at_cap", "escaped_window", "escaped_gap", "absorbed_reflector", "absorbed_walls",
              "absorbed_window", "absorbed_sensors", "absorbed_guide")

# ---- the draws of one interaction: DRAW_EVENT + EVENT_STRIDE * segment + J_* -
J_CHOICE = 0    # dichroic transmission, or Fresnel reflection against refraction
J_DIFFUSE = 1   # diffuse against specular
J_LAMBERT_U = 2  # the Lambertian direction: cos^2(theta)
J_LAMBERT_V = 3  # and the azimuth
J_BULK = 4      # bulk absorption along the segment inside the guide
J_SENSOR = 5    # detection at a sensor hit after the photon's first

#: A wall hit this far (mm) above the wall height is outside the box.
WALL_TOP_SLACK = 1e-6
RAD_TO_DEG = 180.0 / np.pi

# ---- the scene's scalar constants, as the tuple `physics(params)` ------------
PH_HEIGHT, PH_MAXREF = 0, 1
PH_R_REFLECTOR, PH_R_WALLS, PH_R_WINDOW = 2, 3, 4
PH_D_REFLECTOR, PH_D_WALLS, PH_D_WINDOW = 5, 6, 7
PH_MEDIUM_INDEX, PH_G_INDEX, PH_G_ATTENUATION = 8, 9, 10
PH_DICHROIC, PH_SENSOR_FACES = 11, 12


@njit(cache=True, inline="always")
def physics(params):
    """The scalars `interact` reads, as a tuple of floats (no reference counts to pay).

    ``PH_SENSOR_FACES`` is a bit mask: bit s set when face s carries a sensor.
    """
    mask = 0
    for k in range(int(params[P_N_SENSORS])):
        mask |= 1 << int(params[P_SENSORS + SENSOR_STRIDE * k + S_FACE])
    return (params[P_HEIGHT], params[P_MAXREF],
            params[P_R_REFLECTOR], params[P_R_WALLS], params[P_R_WINDOW],
            params[P_D_REFLECTOR], params[P_D_WALLS], params[P_D_WINDOW],
            params[P_MEDIUM_INDEX], params[P_G_INDEX], params[P_G_ATTENUATION],
            params[P_WINDOW_KIND], float(mask))


@njit(cache=True, inline="always")
def face_has_sensor(phys, s):
    """Does surface s carry a sensor (so `sensor_at` must be asked)?"""
    return WINDOW <= s <= Y1 and (int(phys[PH_SENSOR_FACES]) >> s) & 1 == 1


@njit(cache=True, inline="always")
def is_dichroic_window(phys, s):
    """Is surface s a dichroic window (so `window_transmission` must be asked)?"""
    return s == WINDOW and phys[PH_DICHROIC] == 1.0


@njit(cache=True, inline="always")
def event_draw(segment, j):
    """Draw index of slot j of the interaction ending segment `segment` (1-based)."""
    return DRAW_EVENT + EVENT_STRIDE * segment + j


@njit(cache=True, inline="always")
def plane_normal(s, dz):
    """Unit normal of an analytic plane (window, wall, guide face) facing a photon moving dz."""
    if s == WINDOW:
        return 0.0, 0.0, 1.0
    if s == X0:
        return 1.0, 0.0, 0.0
    if s == X1:
        return -1.0, 0.0, 0.0
    if s == Y0:
        return 0.0, 1.0, 0.0
    if s == GUIDE_BOTTOM or s == GUIDE_TOP:
        return 0.0, 0.0, (-1.0 if dz > 0.0 else 1.0)
    return 0.0, -1.0, 0.0  # Y1


@njit(cache=True, inline="always")
def face_uv(s, x, y, z):
    """A point on face s in that face's (u, v): window (x, y); x0/x1 (y, z); y0/y1 (x, z)."""
    if s == WINDOW:
        return x, y
    if s == X0 or s == X1:
        return y, z
    return x, z


@njit(cache=True, inline="always")
def sensor_at(params, s, x, y, z):
    """The sensor holding the point (x, y, z) of surface s: (index, PDE, reflectivity), or (-1, 0, 0).

    Sensors on one face do not overlap (the design refuses it), so the first
    match is the only one.
    """
    if s < WINDOW or s > Y1:  # the reflector and the guide's faces carry no sensor
        return -1, 0.0, 0.0
    fu, fv = face_uv(s, x, y, z)
    for k in range(int(params[P_N_SENSORS])):
        b = P_SENSORS + SENSOR_STRIDE * k
        if (params[b + S_FACE] == s and params[b + S_U0] <= fu <= params[b + S_U1]
                and params[b + S_V0] <= fv <= params[b + S_V1]):
            return k, params[b + S_EFFICIENCY], params[b + S_REFLECTIVITY]
    return -1, 0.0, 0.0


@njit(cache=True, inline="always")
def fresnel_unpolarised(cos_i, n1, n2):
    """Reflectance of unpolarised light and the cosine of the refraction angle.

    cos_i : cosine of the angle of incidence, in [0, 1]; n1 the index the
    photon is in, n2 the one beyond.  Returns (R, cos_t); R = 1 and cos_t = 0
    beyond the critical angle (total internal reflection).  R is the mean of
    the s and p reflectances (Fresnel's equations).
    """
    eta = n1 / n2
    sin2_t = eta * eta * max(0.0, 1.0 - cos_i * cos_i)
    if sin2_t >= 1.0:
        return 1.0, 0.0
    cos_t = np.sqrt(1.0 - sin2_t)
    rs = (n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t)
    rp = (n1 * cos_t - n2 * cos_i) / (n1 * cos_t + n2 * cos_i)
    return 0.5 * (rs * rs + rp * rp), cos_t


@njit(cache=True, inline="always")
def specular(dx, dy, dz, nx, ny, nz):
    """Mirror reflection of d about the plane of normal n (|d| kept to rounding)."""
    dn = 2.0 * (dx * nx + dy * ny + dz * nz)
    return dx - dn * nx, dy - dn * ny, dz - dn * nz


@njit(cache=True, inline="always")
def lambertian(nx, ny, nz, u, v):
    """A cosine-weighted direction about the unit normal n (cos^2 theta = 1 - u, phi = 2 pi v).

    The tangent frame is Duff et al.'s branch-free orthonormal basis
    ("Building an orthonormal basis, revisited", JCGT 2017).
    """
    sign = 1.0 if nz >= 0.0 else -1.0
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    t1x, t1y, t1z = 1.0 + sign * nx * nx * a, sign * b, -sign * nx
    t2x, t2y, t2z = b, sign + ny * ny * a, -ny
    cos_t = np.sqrt(1.0 - u)
    sin_t = np.sqrt(u)
    phi = 2.0 * np.pi * v
    c = sin_t * np.cos(phi)
    s = sin_t * np.sin(phi)
    return (c * t1x + s * t2x + cos_t * nx, c * t1y + s * t2y + cos_t * ny,
            c * t1z + s * t2z + cos_t * nz)


@njit(cache=True, inline="always")
def window_transmission(params, dx, dy, dz, nx, ny, nz):
    """The dichroic's transmission for direction d on the window of normal n (facing d).

    The table's T, linear in the angle of incidence acos(-d . n) in degrees.
    """
    return transmission(params, -(dx * nx + dy * ny + dz * nz))


@njit(cache=True, inline="always")
def transmission(params, cos_i):
    """The dichroic's transmission at incidence acos(cos_i), linear in the angle (degrees)."""
    base = int(params[P_TABLE])
    n = int(params[P_TABLE_N])
    angle = np.arccos(min(1.0, max(0.0, cos_i))) * RAD_TO_DEG
    k = 0
    while k < n - 2 and params[base + k + 1] < angle:
        k += 1
    a0, a1 = params[base + k], params[base + k + 1]
    w = (angle - a0) / (a1 - a0)
    w = min(1.0, max(0.0, w))
    return params[base + n + k] * (1.0 - w) + params[base + n + k + 1] * w


@njit(cache=True, inline="always")
def interact(phys, key, photon, s, sensor, sensor_eff, sensor_refl, t_window, region, hz, seg_len,
             dx, dy, dz, nx, ny, nz, nref, nseg, nsens):
    """What happens where photon `photon`'s segment number `nseg` ends.

    Parameters
    ----------
    phys : tuple of floats
        `physics(params)`, the scene's constants.
    key, photon : the stream key and the photon id.
    s : int
        Surface hit (`pipeline.trace.scene` ids), or -1: nothing ahead.
    sensor, sensor_eff, sensor_refl
        The sensor holding the hit point, its PDE and reflectivity
        (`sensor_at`), or -1 (then the others are ignored).
    t_window : float
        For a dichroic window hit, its transmission at this photon's angle
        (`window_transmission`); ignored elsewhere.
    region : int
        LOW, GUIDE or HIGH: where the segment ran.
    hz : float
        Height of the hit, mm (a wall hit above the walls leaves the box).
    seg_len : float
        Length of the segment, mm (bulk absorption in the guide).
    dx, dy, dz : the photon's unit direction.
    nx, ny, nz : the surface's unit normal facing the photon.
    nref : reflections made so far.
    nseg : this segment's number (1-based): indexes the interaction's draws.
    nsens : sensor hits so far.

    Returns
    -------
    (fate, dx, dy, dz, region, nref, nsens)
        fate ALIVE with the new direction and region, or the photon's fate
        code (nref then the reflections it made).
    """
    if s < 0:
        return ESCAPED_GAP, dx, dy, dz, region, nref, nsens
    if region == GUIDE:
        att = phys[PH_G_ATTENUATION]
        if att < np.inf and uniform(key, photon, event_draw(nseg, J_BULK)) >= np.exp(-seg_len / att):
            return ABSORBED_GUIDE, dx, dy, dz, region, nref, nsens
    # out over the walls (the height test first: it is almost never true, so the
    # branch predicts well; the surface kind is random from hit to hit)
    if hz > phys[PH_HEIGHT] + WALL_TOP_SLACK and WINDOW < s < REFLECTOR:
        return ESCAPED_GAP, dx, dy, dz, region, nref, nsens
    max_ref = int(phys[PH_MAXREF])

    if sensor >= 0:
        draw = DRAW_SENSOR if nsens == 0 else event_draw(nseg, J_SENSOR)
        nsens += 1
        if sensor_eff >= 1.0 or uniform(key, photon, draw) < sensor_eff:
            return DETECTED + sensor, dx, dy, dz, region, nref, nsens
        if sensor_refl <= 0.0:
            return ABSORBED_SENSORS, dx, dy, dz, region, nref, nsens
        nref += 1
        if nref > max_ref:
            return LOST_AT_CAP, dx, dy, dz, region, nref - 1, nsens
        if sensor_refl < 1.0 and uniform(key, photon, DRAW_SURVIVAL + nref) >= sensor_refl:
            return ABSORBED_SENSORS, dx, dy, dz, region, nref, nsens
        dx, dy, dz = specular(dx, dy, dz, nx, ny, nz)
        return ALIVE, dx, dy, dz, region, nref, nsens

    if s == GUIDE_BOTTOM or s == GUIDE_TOP:
        # Fresnel: reflect (lossless; counts) or refract into the other medium (does not count)
        cos_i = -(dx * nx + dy * ny + dz * nz)
        n_guide, n_medium = phys[PH_G_INDEX], phys[PH_MEDIUM_INDEX]
        n1 = n_guide if region == GUIDE else n_medium
        n2 = n_medium if region == GUIDE else n_guide
        r, cos_t = fresnel_unpolarised(cos_i, n1, n2)
        if r <= 0.0 or (r < 1.0 and uniform(key, photon, event_draw(nseg, J_CHOICE)) >= r):
            eta = n1 / n2
            k = eta * cos_i - cos_t
            dx, dy, dz = eta * dx + k * nx, eta * dy + k * ny, eta * dz + k * nz
            if region == GUIDE:
                region = LOW if s == GUIDE_BOTTOM else HIGH
            else:
                region = GUIDE
            return ALIVE, dx, dy, dz, region, nref, nsens
        nref += 1
        if nref > max_ref:
            return LOST_AT_CAP, dx, dy, dz, region, nref - 1, nsens
        dx, dy, dz = specular(dx, dy, dz, nx, ny, nz)
        return ALIVE, dx, dy, dz, region, nref, nsens

    if s == REFLECTOR:
        r, f, absorbed = phys[PH_R_REFLECTOR], phys[PH_D_REFLECTOR], ABSORBED_REFLECTOR
    elif s == WINDOW:
        if phys[PH_DICHROIC] == 1.0 and t_window > 0.0 and (
                t_window >= 1.0 or uniform(key, photon, event_draw(nseg, J_CHOICE)) < t_window):
            return ESCAPED_WINDOW, dx, dy, dz, region, nref, nsens  # transmitted: leaves the trap
        r, f, absorbed = phys[PH_R_WINDOW], phys[PH_D_WINDOW], ABSORBED_WINDOW
    else:
        r, f, absorbed = phys[PH_R_WALLS], phys[PH_D_WALLS], ABSORBED_WALLS
    nref += 1
    if nref > max_ref:
        return LOST_AT_CAP, dx, dy, dz, region, nref - 1, nsens
    if r < 1.0 and uniform(key, photon, DRAW_SURVIVAL + nref) >= r:
        return absorbed, dx, dy, dz, region, nref, nsens
    if f > 0.0 and (f >= 1.0 or uniform(key, photon, event_draw(nseg, J_DIFFUSE)) < f):
        dx, dy, dz = lambertian(nx, ny, nz, uniform(key, photon, event_draw(nseg, J_LAMBERT_U)),
                                uniform(key, photon, event_draw(nseg, J_LAMBERT_V)))
    else:
        dx, dy, dz = specular(dx, dy, dz, nx, ny, nz)
    return ALIVE, dx, dy, dz, region, nref, nsens


@njit(cache=True, inline="always")
def region_planes(has_guide, bottom, top, region):
    """The horizontal planes bounding `region`: (z_below, id_below, z_above, id_above).

    ``id_above = -1`` (``z_above = inf``): the region reaches up to the
    reflector, the top region (LOW without a guide, HIGH with one).
    """
    if not has_guide:
        return 0.0, WINDOW, np.inf, -1
    if region == LOW:
        return 0.0, WINDOW, bottom, GUIDE_BOTTOM
    if region == GUIDE:
        return bottom, GUIDE_BOTTOM, top, GUIDE_TOP
    return top, GUIDE_TOP, np.inf, -1
