"""`pipeline trace DESIGN (--surface S | --mesh M | --flat Z)`: trace photons, print the result.

The kernel traces heightfields (`--surface`, `--flat`); the Embree mesh engine
traces any mesh (`--mesh`) and, with `--engine mesh`, a heightfield turned
into its triangle mesh, so the two engines can be compared on one surface.
`--engine geant4` traces the same photons in Geant4, through a trap.gdml
written from the design and the reflector (a closed mesh, or the heightfield
closed by a lid), exactly as `pipeline shape` writes it.
"""

from __future__ import annotations

import argparse
import json

DEFAULT_PHOTONS = 100_000
DEFAULT_SEED = 1


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("design", help="the design file (TOML)")
    top = p.add_mutually_exclusive_group(required=True)
    top.add_argument("--surface", metavar="NPZ", help="a surface.npz heightfield (x, y, z)")
    top.add_argument("--mesh", metavar="FILE", help="a reflector mesh in the box frame (STL, 3MF, OBJ, PLY...)")
    top.add_argument("--flat", type=float, metavar="Z", help="a flat reflector at height Z mm")
    p.add_argument("--photons", type=int, default=DEFAULT_PHOTONS, metavar="N",
                   help=f"photons to generate (default {DEFAULT_PHOTONS})")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, metavar="S",
                   help=f"the photon stream's seed (default {DEFAULT_SEED})")
    p.add_argument("--engine", choices=("kernel", "mesh", "geant4"),
                   help="kernel (heightfields, default), mesh (Embree; the default for --mesh) or "
                        "geant4 (needs the geant4 extra; a closed --mesh)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")


def run(args) -> int:
    from pipeline.cli.progress import trace_progress
    from pipeline.design import check_reflector_clear, load_design
    from pipeline.errors import InputError
    from pipeline.surface_io import Heightfield, load_surface

    design = load_design(args.design)
    box = design.box
    if args.photons < 1:
        raise InputError("command line", "--photons", f"must be >= 1, got {args.photons}")
    if args.seed < 0:
        raise InputError("command line", "--seed", f"must be >= 0, got {args.seed}")
    engine = args.engine or ("mesh" if args.mesh else "kernel")
    if args.mesh and engine == "kernel":
        raise InputError("command line", "--engine", "the kernel traces heightfields only; use --engine mesh with --mesh")
    if engine == "geant4":
        from pipeline.geant4 import engine as geant4_engine, runtime

        runtime.require()
        geant4_engine.require_modelled(design)
    from pipeline import resources

    resources.check_trace(engine, args.photons, resources.surface_nodes(args.surface) if args.surface else 0)

    from pipeline.trace.scene import Scene

    scene = Scene.from_design(design)
    if args.mesh:
        from pipeline.trace.mesh_io import load_reflector_mesh

        mesh = load_reflector_mesh(args.mesh)
        source = args.mesh
        check_reflector_clear(design, float(mesh.vertices[:, 2].min()), args.mesh)
        hf = None
    else:
        if args.surface:
            hf = load_surface(args.surface, box.width, box.depth, box.height)
            source = args.surface
            check_reflector_clear(design, float(hf.z.min()), args.surface, "z")
        else:
            if not 0.0 < args.flat <= box.height:
                raise InputError("command line", "--flat",
                                 f"must lie in (0, {box.height:g}] mm (box.height), got {args.flat:g}")
            check_reflector_clear(design, args.flat, "command line", "--flat")
            hf = Heightfield.flat(box.width, box.depth, args.flat)
            source = f"flat z = {args.flat:g} mm"
        mesh = None

    if engine == "kernel":
        from pipeline.trace.kernel import BATCH, trace_heightfield

        with trace_progress(args.photons, f"{design.name} (kernel)", BATCH) as progress:
            result = trace_heightfield(scene, hf, args.photons, args.seed, progress=progress)
    elif engine == "geant4":
        result = _trace_geant4(design, mesh if mesh is not None else hf, source, args)
    else:
        from pipeline.trace.mesh import BATCH, MeshScene, trace_mesh
        from pipeline.trace.surface_mesh import heightfield_triangles

        mesh_scene = (MeshScene.from_trimesh(mesh) if mesh is not None
                      else MeshScene(*heightfield_triangles(hf)))
        try:
            with trace_progress(args.photons, f"{design.name} (mesh)", BATCH) as progress:
                result = trace_mesh(scene, mesh_scene, args.photons, args.seed, progress=progress)
        finally:
            mesh_scene.close()

    out = result.to_dict()
    out = {"design": design.name, "reflector": source, **out}
    if args.json:
        print(json.dumps(out))
    else:
        print(summary(out, design))
    return 0


def _trace_geant4(design, reflector, source: str, args):
    import tempfile
    from pathlib import Path

    from pipeline.errors import InputError
    from pipeline.geant4.engine import trace_gdml, write_trap

    with tempfile.TemporaryDirectory(prefix="pipeline-trap-") as tmp:
        try:
            gdml = write_trap(design, reflector, Path(tmp) / "trap.gdml")
        except ValueError as exc:    # a G4TessellatedSolid must be a closed solid
            raise InputError(source, None, f"geant4 traces closed solids only: {exc}") from None
        result = trace_gdml(design, gdml, args.photons, args.seed)
    result.extra["gdml"] = None      # a temporary: `pipeline shape` writes the one to keep
    return result


def summary(r: dict, design) -> str:
    """A human-readable summary of a trace result dict."""
    n = r["photons"]
    pct = lambda v: f"{100.0 * v / n:.2f} %"
    faces = ", ".join(sorted({s.face for s in design.sensors}))
    count = f"{len(design.sensors)} sensors" if len(design.sensors) > 1 else "sensor"
    lines = [
        f"{design.name}: {design.source.kind} source, {count} on {faces}, reflector {r['reflector']}",
        f"  efficiency  {r['efficiency']:.5f} +- {r['stderr']:.5f}  ({r['detected']} of {n} photons, engine {r['engine']}, seed {r['seed']})",
    ]
    f = r.get("fates")
    if f:
        by = f["detected"]["by_sensor"]
        if len(by) > 1:
            lines.append("  by sensor   " + ", ".join(f"[{k}] {pct(v)}" for k, v in enumerate(by)))
        esc, ab = f["escaped"], f["absorbed"]
        lines.append(f"  escaped     window {pct(esc['window'])}, gaps {pct(esc['gap'])}")
        lines.append(f"  absorbed    reflector {pct(ab['reflector'])}, walls {pct(ab['walls'])}, window "
                     f"{pct(ab['window'])}, sensors {pct(ab['sensors'])}, guide {pct(ab['guide'])}")
        lines.append(f"  lost        at the cap of {design.optics.max_reflections} reflections "
                     f"{pct(f['lost_at_cap'])}")
    lines.append(f"  traced      {r['segments']} segments in {r['seconds']:.2f} s "
                 f"({r['segments'] / max(r['seconds'], 1e-9) / 1e6:.1f} M segments/s)")
    return "\n".join(lines)
