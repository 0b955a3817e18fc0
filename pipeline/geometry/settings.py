"""Design-file sections of the geometry stage: `[geometry]` and `[export]`."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.schema import at_least, positive, setting


@dataclass(frozen=True)
class GeometrySettings:
    thickness: float = setting(2.0, positive, "shell thickness behind the optical face, along the normal, mm")


@dataclass(frozen=True)
class ExportSettings:
    stl: bool = setting(True, None, "write reflector.stl (binary)")
