"""`pipeline shape DESIGN --surface S --out DIR`: smooth, build and export the part.

Writes reflector.stl (binary), reflector.3mf, reflector.step,
reflector-print.stl and geometry.json under DIR (settings: the design's
[geometry] and [export] sections).  Exit 2 on bad input (nothing written),
1 when a geometry check fails (nothing written).
"""

from __future__ import annotations


def add_args(parser) -> None:
    parser.add_argument("design", help="design file (TOML)")
    parser.add_argument("--surface", required=True, help="surface.npz from `pipeline optimize`")
    parser.add_argument("--out", required=True, help="output folder")


def run(args) -> int:
    from pipeline.design import load_design
    from pipeline.geometry.stage import shape
    from pipeline.surface_io import load_surface

    from pathlib import Path

    from pipeline.errors import InputError

    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise InputError(args.out, None, "--out exists and is not a folder")
    design = load_design(args.design)
    from pipeline import resources

    resources.check_geometry(resources.surface_nodes(args.surface), args.surface)
    box = design.box
    hf = load_surface(args.surface, box.width, box.depth, box.height)
    info = shape(design, hf, args.out, source=args.surface)
    dep = info["smoothing"]
    print(f"{args.out}: {', '.join(sorted(f['file'] for f in info['files'].values()))}, geometry.json")
    print(f"volume {info['volume_mm3']:.1f} mm^3, {info['triangles']} triangles, genus {info['genus']}; "
          f"smoothing departs max {dep['departure_max_mm']:.3g} / rms {dep['departure_rms_mm']:.3g} mm "
          f"(bounds rms {dep['tolerance_mm']:g} / max {dep['max_allowed_mm']:g} mm"
          f"{'' if dep['bounds_met'] else ', not met: see geometry.json smoothing.limited_by'})")
    eff = info.get("efficiency", {})
    if "difference" in eff:
        print(f"efficiency optimised {eff['optimised']['efficiency']:.4f} +- {eff['optimised']['stderr']:.4f}, "
              f"smoothed {eff['smoothed']['efficiency']:.4f} +- {eff['smoothed']['stderr']:.4f}")
    return 0
