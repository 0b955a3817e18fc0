"""Shared pieces of the Geant4 tests: the skip marker, GDML inspection, paired comparisons."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from pipeline.geant4 import runtime

#: Skip (saying what to install) where geant4-pybind is not installed.
needs_geant4 = pytest.mark.skipif(
    runtime.missing() is not None,
    reason=f"Geant4 not available ({runtime.missing()}): {runtime.INSTALL_HINT}")


def g4_inspect(path) -> dict:
    """What Geant4's G4GDMLParser reads from `path` (in a subprocess: Geant4 keeps global state)."""
    out = subprocess.run([sys.executable, "-m", "pipeline.geant4.inspect", str(path)],
                         capture_output=True, text=True, env=runtime.worker_environment(path), timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def paired(g4_outcome: np.ndarray, other_detected_by_block: np.ndarray, block: int) -> tuple[int, float]:
    """(D, se): Geant4's detections minus the other engine's, on the same photons, in blocks.

    The photons are the same in both engines, so the difference of the two
    counts is the sum of the blocks' differences; its standard error comes
    from their spread (blocks are independent), and is 0 when they agree
    photon for photon in every block.
    """
    g4_blocks = (g4_outcome.reshape(-1, block) == 0).sum(axis=1)
    d = g4_blocks - np.asarray(other_detected_by_block)
    se = float(np.sqrt(len(d)) * d.std(ddof=1)) if len(d) > 1 else 0.0
    return int(d.sum()), se


def assert_agree_sharply(g4_result, g4_per_photon, other_result, other_blocks, block):
    """Geant4 agrees with the other engine, and the test would see a 2 % bias.

    - the contract: |difference| <= 3 combined binomial standard errors;
    - paired on the same photons: |D| <= 3 standard errors of D;
    - sharp: a Geant4 that detected 2 % fewer photons would break the paired bound.
    """
    diff = g4_result.efficiency - other_result.efficiency
    assert abs(diff) <= 3 * np.hypot(g4_result.stderr, other_result.stderr) + 1e-12, (g4_result, other_result)
    D, se = paired(g4_per_photon["outcome"], other_blocks, block)
    assert D == g4_result.detected - other_result.detected
    assert abs(D) <= 3 * se + 1e-9, (D, se)
    bias = 0.02 * g4_result.detected
    assert abs(D - bias) > 3 * se, f"not sharp: a 2 % bias ({bias:.1f} photons) is within 3 se ({se:.1f})"
    assert g4_result.extra["irregular"] == 0


def blocks_of(trace, photons: int, block: int) -> np.ndarray:
    """Detections per block of `block` photons, from trace(n, first_photon) -> TraceResult."""
    return np.array([trace(block, lo).detected for lo in range(0, photons, block)])


def cpu_workers() -> int:
    return max(1, min(2, len(os.sched_getaffinity(0))))
