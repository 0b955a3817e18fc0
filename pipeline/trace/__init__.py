"""The two photon tracers of the trap and what they share.

- `kernel`: the fast numba heightfield tracer the optimiser uses.
- `mesh`: the general Embree triangle-mesh engine the verification stage uses.

Both take a `Scene` (the box, the sensor and the optics as numbers), draw their
photons with `sources` (a counter-based stream keyed on (seed, photon)), and
follow the physics of DESIGN.md; they share no intersection code.
"""
