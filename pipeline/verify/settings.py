"""Design-file section of the verification stage: `[verify]`."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.schema import at_least, setting


@dataclass(frozen=True)
class VerifySettings:
    photons: int = setting(1_000_000, at_least(1), "photons for the re-trace of the exported part")
