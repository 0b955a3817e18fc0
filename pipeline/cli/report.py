"""`pipeline report DIR [--design FILE]`: rebuild DIR/report.md and its PNGs from the run's files.

The design is --design, else DIR/design.toml, else the one *.toml in DIR,
else designs/NAME.toml where NAME is surface.json's design name.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", help="the run folder (surface.npz, surface.json, history.csv, geometry.json, verify.json)")
    p.add_argument("--design", metavar="FILE", help="the design file (default: DIR/design.toml)")
    p.add_argument("--repeats", type=int, default=200, metavar="N",
                   help="repeated measurements in the efficiency histogram (default 200)")
    p.add_argument("--photons", type=int, metavar="N",
                   help="photons per repeated measurement (default: the design's ga.photons)")


def find_design(folder: Path, given: str | None) -> Path:
    from pipeline.errors import InputError

    if given:
        return Path(given)
    if (folder / "design.toml").is_file():
        return folder / "design.toml"
    found = sorted(folder.glob("*.toml")) if folder.is_dir() else []
    if len(found) == 1:
        return found[0]
    from pipeline.verify.claims import read_json

    doc = read_json(folder / "surface.json") or {}
    name = doc.get("design")
    if isinstance(name, str) and name and (Path("designs") / f"{name}.toml").is_file():
        return Path("designs") / f"{name}.toml"
    raise InputError(str(folder), None, "no design.toml in the run folder: pass --design FILE")


def run(args) -> int:
    from pipeline.design import load_design
    from pipeline.errors import InputError
    from pipeline.report import build_report
    from pipeline.report.build import ReportSettings

    folder = Path(args.dir)
    if not folder.is_dir():
        raise InputError(str(folder), None, "no such run folder")
    if args.repeats < 2:
        raise InputError("command line", "--repeats", f"must be >= 2, got {args.repeats}")
    if args.photons is not None and args.photons < 1:
        raise InputError("command line", "--photons", f"must be >= 1, got {args.photons}")
    design = load_design(find_design(folder, args.design))
    path = build_report(design, folder, ReportSettings(repeats=args.repeats, repeat_photons=args.photons))
    pngs = sorted(p.name for p in folder.glob("*.png"))
    print(f"{path}: {len(pngs)} figures ({', '.join(pngs)})")
    return 0
