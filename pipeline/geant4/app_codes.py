"""Codes the Geant4 worker writes per photon (no Geant4 import: the caller reads them too)."""

#: Outcome codes, as the kernel's and the mesh engine's (pipeline.trace.result.outcome_counts).
OUT_DETECTED, OUT_ABSORBED, OUT_LIMIT, OUT_ESCAPED = 0, 1, 2, 3
#: Where a photon ended, for the fates: the kind of volume (or "escaped", "limit").
END_NAMES = ("reflector", "walls", "window", "sensor", "escaped", "limit", "guide")
END_CODES = {name: k for k, name in enumerate(END_NAMES)}
