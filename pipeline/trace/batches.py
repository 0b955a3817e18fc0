"""Photon batches: long traces in pieces whose counts are summed.

Every engine traces a long run as consecutive photon-id ranges of a fixed
size, so its memory is that of one batch whatever the photon count, and the
result is the same as one call would give (the photons are a pure function
of (seed, id): `pipeline.trace.sources`).
"""

from __future__ import annotations


def batch_ranges(first: int, photons: int, batch: int):
    """(first id, count) of each batch covering ids first .. first+photons-1."""
    if batch < 1:
        raise ValueError(f"expected batch >= 1, got {batch}")
    lo, end = int(first), int(first) + int(photons)
    while lo < end:
        n = min(batch, end - lo)
        yield lo, n
        lo += n
