"""`build_report(design, run_dir) -> Path`: report.md and its PNGs, from the run folder's files.

Everything is recomputed from the files (and the design) with fixed seeds,
so the report rebuilds identically.  A missing optional input skips its
figure with a note in the report, never an error.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.atomic import write_text
from pipeline.report import figures
from pipeline.report.inputs import RunFiles, read_run

log = logging.getLogger(__name__)

REPORT = "report.md"


@dataclass(frozen=True)
class ReportSettings:
    """How much tracing the report does (defaults: a few seconds for a 64 x 64 committed design).

    repeats, repeat_photons : the efficiency histogram: `repeats` traces of
        the same surface, `repeat_photons` each (None: the design's
        ``ga.photons``, what one GA evaluation sees), seeds seed, seed+1, ...
    reflections_photons : photons of the reflection-count histogram.
    paths : photon paths drawn.
    seed : first seed of every trace the report makes.
    """

    repeats: int = 200
    repeat_photons: int | None = None
    reflections_photons: int = 100_000
    paths: int = 12
    seed: int = 1000


def sensor_rect(design):
    """(face, (u0, u1, v0, v1)) of the design's first sensor."""
    return design.sensor.face, design.sensor.rect


def sensor_rects(design) -> list:
    """(face, (u0, u1, v0, v1)) of every sensor of the design."""
    return [(s.face, s.rect) for s in design.sensors]


def sensor_corners(design) -> np.ndarray:
    """(k, 4, 3) corners of the k sensor rectangles in the box frame, mm."""
    W, D = design.box.width, design.box.depth
    place = {"window": lambda u, v: (u, v, 0.0), "x0": lambda u, v: (0.0, u, v),
             "x1": lambda u, v: (W, u, v), "y0": lambda u, v: (u, 0.0, v),
             "y1": lambda u, v: (u, D, v)}
    out = []
    for face, (u0, u1, v0, v1) in sensor_rects(design):
        out.append([place[face](u, v) for u, v in ((u0, v0), (u1, v0), (u1, v1), (u0, v1))])
    return np.array(out, dtype=np.float64)


def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}g}" if abs(v) < 1e4 else f"{v:.4g}"
    return str(v)


def build_report(design, run_dir, settings: ReportSettings | None = None) -> Path:
    """Write run_dir/report.md and its PNGs; return the report's path.

    Parameters
    ----------
    design : Design
        The design the run was made with.
    run_dir : path
        The run folder (surface.npz, surface.json, history.csv, geometry.json,
        verify.json; each optional).
    settings : ReportSettings, optional

    Raises
    ------
    InputError
        The folder is missing, holds none of the artifacts, or one is unreadable.
    """
    from pipeline.trace.interaction import DETECTED
    from pipeline.trace.kernel import trace_heightfield, trace_paths
    from pipeline.trace.scene import Scene

    s = settings or ReportSettings()
    run = read_run(design, Path(run_dir))
    folder = run.folder
    scene = Scene.from_design(design)
    made: dict[str, str] = {}
    notes = list(run.notes)
    stats = {}

    if run.history is not None and run.history["generation"].size:
        figures.convergence(run.history, folder / "convergence.png", run.surface_json)
        made["convergence"] = "convergence.png"
    elif run.history is not None:
        notes.append("history.csv has no generations: no convergence curve")

    hf = run.surface
    if hf is not None:
        figures.height_map(hf, folder / "surface-map.png", sensor=sensor_rects(design))
        figures.surface_3d(hf, folder / "surface-3d.png", design.box.height)
        made["surface-map"], made["surface-3d"] = "surface-map.png", "surface-3d.png"

        initial = run.initial
        first = (run.surface_json or {}).get("initial") or {}
        initial_note = "initial.npz, saved by the run"
        if isinstance(first.get("efficiency"), (int, float)):
            initial_note += (f": {first['efficiency']:.4f} +- {first.get('stderr', 0):.4f} on the "
                             "re-trace's fresh photons")
        if initial is None:
            notes.append("initial.npz missing: no before/after figure")
        elif np.isclose(initial.x[-1], hf.x[-1]) and np.isclose(initial.y[-1], hf.y[-1]):
            # each map on its own grid: a directed beam's result is written finer than its
            # initial best, which stays on the optimiser's grid
            figures.before_after(initial, hf, folder / "before-after.png")
            made["before-after"] = "before-after.png"
            stats["initial"] = initial_note
        else:
            notes.append("initial best spans another window than surface.npz: no before/after figure")

        n_rep = s.repeat_photons or design.ga.photons
        eff = np.array([trace_heightfield(scene, hf, n_rep, s.seed + i).efficiency
                        for i in range(s.repeats)])
        stats["histoefficiency"] = figures.efficiency_histogram(eff, n_rep, folder / "histoefficiency.png")
        made["histoefficiency"] = "histoefficiency.png"

        r = trace_heightfield(scene, hf, s.reflections_photons, s.seed + s.repeats)
        mesh_hist = run.verify.get("histogram") if run.verify else None
        figures.reflections_histogram(r.histogram, folder / "reflections.png", mesh_hist)
        made["reflections"] = "reflections.png"
        stats["reflections"] = {"photons": r.photons, "efficiency": r.efficiency, "stderr": r.stderr,
                                "mean_reflections": float(np.average(np.arange(r.histogram.size),
                                                                     weights=r.histogram))
                                if r.histogram.sum() else None}

        series = {f"kernel, optimised surface ({r.photons} photons)": r.fates.to_dict()}
        if run.verify and isinstance(run.verify.get("fates"), dict):
            series[f"mesh engine, exported part ({run.verify.get('photons')} photons)"] = run.verify["fates"]
        figures.where_the_light_goes(series, folder / "fates.png")
        made["fates"] = "fates.png"
        stats["fates"] = r.fates.to_dict()

        paths = trace_paths(scene, hf, s.paths, s.seed + s.repeats + 1)
        paths = [(pts, code >= DETECTED) for pts, code in paths]
        figures.photon_paths(paths, hf, design.box, sensor_corners(design), folder / "paths.png")
        made["paths"] = "paths.png"

    if run.tolerance and run.tolerance.get("cases"):   # issue 12: efficiency against each tolerance
        limit = (design.tolerance.min_efficiency if design.tolerance is not None else 0.0)
        figures.tolerance_curves(run.tolerance, folder / "tolerance.png", limit)
        made["tolerance"] = "tolerance.png"

    text = render(design, run, made, stats, notes)
    write_text(folder / REPORT, text)
    log.info("wrote %s (%d figures)", folder / REPORT, len(made))
    return folder / REPORT


def render(design, run: RunFiles, made: dict, stats: dict, notes: list) -> str:
    """report.md's text."""
    sensors = ", ".join(f"`{s.face}` ({s.size[0]:g} x {s.size[1]:g} mm)" for s in design.sensors)
    L = [f"# Run report: {design.name}", "",
         f"Design `{design.path}`: box {design.box.width:g} x {design.box.depth:g} x {design.box.height:g} mm, "
         f"{'sensors' if len(design.sensors) > 1 else 'sensor'} on {sensors}, "
         f"{design.source.kind} source, up to {design.optics.max_reflections} reflections.", ""]
    L += ["## Results", "", "| quantity | value |", "|---|---|"]
    sj = run.surface_json
    if sj:
        L.append(f"| optimised efficiency (surface.json) | {_fmt(sj.get('efficiency'))} +- "
                 f"{_fmt(sj.get('stderr'), 2)} ({sj.get('photons', '-')} photons) |")
        L.append(f"| generations / evaluations | {sj.get('generation', '-')} / {sj.get('evaluations', '-')} |")
        plane = sj.get("versus_best_plane") or {}
        if plane.get("verdict"):
            # the isotropic question: did anything curved beat the best flat plane?
            L.append(f"| against the best flat plane ({_fmt(plane.get('height'), 3)} mm: "
                     f"{_fmt(plane.get('efficiency'))}, same photons) | {plane['verdict']} |")
    if run.history is not None and run.history["generation"].size:
        h = run.history
        L.append(f"| best fitness, generation 0 -> {int(h['generation'][-1])} | "
                 f"{_fmt(float(h['best'][0]))} -> {_fmt(float(h['best'][-1]))} |")
    if "initial" in stats:
        L.append(f"| initial best (before/after figure) | {stats['initial']} |")
    g = run.geometry
    if g:
        L.append(f"| part | {_fmt(g.get('volume_mm3'))} mm^3, {g.get('triangles', '-')} triangles, "
                 f"genus {g.get('genus', '-')} |")
        sm = g.get("smoothing") or {}
        if "departure_max_mm" in sm:
            L.append(f"| smoothing departure | max {_fmt(sm['departure_max_mm'], 3)} mm, "
                     f"rms {_fmt(sm.get('departure_rms_mm'), 3)} mm |")
        lim = g.get("optical_face_limits") or {}
        if "within_limits" in lim:
            # a surface from elsewhere is smoothed only to its departure bounds: say if the part
            # is steeper or tighter than the printer or the mill the design declares
            radius = lim.get("min_radius_mm")
            L.append(f"| optical face against the fabrication limits | "
                     f"{'within' if lim['within_limits'] else '**outside**'}: steepest "
                     f"{_fmt(lim['max_slope_deg'], 3)} deg (max_slope {_fmt(lim['max_slope_limit_deg'])}), "
                     f"tightest radius {_fmt(radius, 3)} mm (min_radius {_fmt(lim['min_radius_limit_mm'])}) |")
    v = run.verify
    if v:
        from pipeline.verdict import describe, summarise

        # verify.json of before the one verdict rule has no "verdict": derive it from its checks
        verdict = describe(v if "verdict" in v else summarise(v.get("checks", {})))
        L.append(f"| exported part, mesh engine (verify.json) | {_fmt(v.get('efficiency'))} +- "
                 f"{_fmt(v.get('stderr'), 2)} ({v.get('photons')} photons), z = {_fmt(v.get('z'), 3)} |")
        L.append(f"| verification | {verdict} |")
    if "histoefficiency" in stats:
        st = stats["histoefficiency"]
        L.append(f"| repeated measurement ({st['repeats']} x {st['photons']} photons) | mean "
                 f"{st['mean']:.4f}, std {st['std']:.4f} (binomial {st['binomial_std']:.4f}) |")
    if "reflections" in stats and stats["reflections"]["mean_reflections"] is not None:
        st = stats["reflections"]
        L.append(f"| mean reflections before detection ({st['photons']} photons) | "
                 f"{st['mean_reflections']:.2f} |")
    if "fates" in stats:
        f = stats["fates"]
        n = max(f["photons"], 1)
        pct = lambda x: f"{100.0 * x / n:.2f} %"
        by = ", ".join(pct(x) for x in f["detected"]["by_sensor"])
        L.append(f"| where the light goes (kernel, {f['photons']} photons) | detected {pct(f['detected']['total'])}"
                 f" (by sensor: {by}); escaped window {pct(f['escaped']['window'])}, gaps "
                 f"{pct(f['escaped']['gap'])}; absorbed reflector {pct(f['absorbed']['reflector'])}, walls "
                 f"{pct(f['absorbed']['walls'])}, window {pct(f['absorbed']['window'])}, sensors "
                 f"{pct(f['absorbed']['sensors'])}, guide {pct(f['absorbed']['guide'])}; lost at the cap "
                 f"{pct(f['lost_at_cap'])} |")
    if v and v.get("checks"):
        from pipeline.verdict import state_of

        L += ["", "## Verification checks", "", "| check | value | limit | result |", "|---|---|---|---|"]
        for name, ch in v["checks"].items():
            res = {"pass": "pass", "fail": "**FAIL**", "not run": "**not run**",
                   "skipped": "skipped on request"}[state_of(ch)]
            L.append(f"| {name} | {_fmt(ch.get('value'))} {ch.get('unit', '')} | {_fmt(ch.get('limit'))} | {res} |")
    if run.tolerance:
        L += tolerance_section(run.tolerance)
    captions = {
        "convergence": "Convergence: best and mean (+- std) selection fitness per generation.",
        "surface-map": "The optimised heightfield, height map (sensor in red when on the window).",
        "surface-3d": "The optimised heightfield in 3D, seen from below (the optical side).",
        "before-after": "Before / after: the initial best and the optimised surface, and a profile.",
        "histoefficiency": "Efficiency of the same surface over repeated measurements with different "
                           "seeds, against the binomial expectation.",
        "reflections": "Reflections before detection.",
        "fates": "Where the light goes: the fate of every photon (detected, escaped, absorbed where, lost at "
                 "the reflection cap), on the optimised surface and, when verified, on the exported part.",
        "paths": "A few photon paths in the box.",
        "tolerance": "Efficiency against each tolerance, one at a time (error bars: paired standard errors "
                     "against the nominal part), and the band from p5 to the median of the random parts "
                     "(every tolerance at once).",
    }
    L += ["", "## Figures", ""]
    for key, file in made.items():
        L += [f"![{key}]({file})", "", captions[key], ""]
    if notes:
        L += ["## Skipped", ""] + [f"- {n}" for n in notes] + [""]
    L += ["Rebuild with `pipeline report DIR` (the figures are recomputed from the files with fixed seeds).", ""]
    return "\n".join(L)


def tolerance_section(t: dict) -> list[str]:
    """report.md's table of the tolerance analysis (tolerance.json or verify.json's `tolerance`)."""
    from pipeline.tolerance.analysis import case_name

    n = t["nominal"]
    L = ["", "## Tolerances (the part as printed and mounted)", "",
         f"Mesh engine, {t['photons']} photons per part, every part on the nominal's photons (paired); "
         "docs/tolerance.md.", "",
         "| case | efficiency | paired difference |", "|---|---|---|",
         f"| nominal | {n['efficiency']:.4f} +- {n['stderr']:.4f} | -- |"]
    for c in t["cases"]:
        L.append(f"| {case_name(c)} | {c['efficiency']:.4f} +- {c['stderr']:.4f} | "
                 f"{c['difference']:+.4f} +- {c['difference_stderr']:.4f} |")
    if t.get("samples"):
        L.append(f"| {len(t['samples'])} random parts, every tolerance at once | p5 {t['p5']:.4f}, "
                 f"median {t['median']:.4f}, worst {t['worst']:.4f} | -- |")
    ch = t.get("check")
    if ch:
        L += ["", "Check: " + ("pass" if ch["pass"] else f"**FAIL** ({ch.get('note', '')})") + f" -- {ch['rule']}."]
    return L
