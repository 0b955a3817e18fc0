"""Run reports: `build_report(design, run_dir) -> Path` writes report.md and its PNGs."""

from pipeline.report.build import build_report

__all__ = ["build_report"]
