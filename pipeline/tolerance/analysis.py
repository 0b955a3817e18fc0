"""The tolerance analysis of a part: its efficiency as printed and mounted, case by case.

    doc = analyse(design, mesh, transform)        # the tolerance.json document
    doc["nominal"], doc["cases"], doc["p5"], doc["median"], doc["worst"]

Every case is a real mesh -- the part (`mesh`, box frame) terraced along
its build axis, warped, tilted and offset as the tolerance model says
(`pipeline.tolerance.model`) -- traced by the mesh engine, the one
`pipeline verify` uses, on the very photons the nominal part is traced on,
so each case's difference from the nominal is paired (and its error is the
paired one, `pipeline.tolerance.paired`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np

from pipeline.tolerance import model as tm
from pipeline.tolerance.paired import paired_difference, trace_outcomes
from pipeline.tolerance.settings import ToleranceSettings

log = logging.getLogger(__name__)

PAIRING = ("every part is traced on the same photons as the nominal (ids 0 .. photons-1 of `seed`): "
           "`difference` is the mean per-photon difference and `difference_stderr` its paired "
           "standard error")


def settings_of(design) -> ToleranceSettings:
    """The design's `[tolerance]`, or the defaults when it has none."""
    return design.tolerance if getattr(design, "tolerance", None) is not None else ToleranceSettings()


class _Parts:
    """Builds perturbed meshes of one part, caching its terraces and the warp fields."""

    def __init__(self, design, settings, mesh, transform, seed: int):
        self.design, self.settings, self.transform, self.seed = design, settings, transform, seed
        self.vertices = np.asarray(mesh.vertices, dtype=np.float64)
        self.faces = np.asarray(mesh.faces, dtype=np.int64)
        self._terraces, self._warps = {}, {}

    def warp(self, index: int):
        if index not in self._warps:
            self._warps[index] = tm.warp_field(self.settings, self.design, index, self.seed)
        return self._warps[index]

    def mesh(self, p: tm.Perturbation):
        """(vertices, faces, dip_mm) of the part perturbed by `p`."""
        v, f = self.vertices, self.faces
        if p.layer > 0:
            if p.layer not in self._terraces:
                from pipeline.tolerance.stairs import terraces

                self._terraces[p.layer] = terraces(v, f, self.transform, p.layer)
            v, f = self._terraces[p.layer]
        v, dip = tm.mount_mesh(v, p, self.design, self.warp(p.warp_index) if p.warp else None)
        return v, f, dip


def _record(outcome, nominal) -> dict:
    diff, diff_err = paired_difference(outcome.detected, nominal.detected)
    eff0 = nominal.efficiency
    return {"efficiency": outcome.efficiency, "stderr": outcome.stderr, "difference": diff,
            "difference_stderr": diff_err, "relative_change": diff / eff0 if eff0 > 0 else None}


def analyse(design, mesh, transform, *, transform_source: str = "", settings: ToleranceSettings | None = None,
            photons: int | None = None, samples: int | None = None, seed: int | None = None,
            progress=None) -> dict:
    """The efficiency of `mesh` under every tolerance of `settings`, on common photons.

    Parameters
    ----------
    design : Design
    mesh : trimesh.Trimesh
        The part in the box frame (mm), as `pipeline verify` loads it.
    transform : (4, 4) float
        Box frame -> print frame of its print copy (geometry.json
        ``print_copy.transform``): the build axis of the layer terraces.
    transform_source : str
        Where `transform` came from (recorded).
    settings : ToleranceSettings, optional
        Default: the design's `[tolerance]` (or the defaults).
    photons, samples, seed : int, optional
        Override the settings' photons per case, random parts and seed.
    progress : callable, optional
        Called as ``progress(done, total)`` after each traced part.

    Returns
    -------
    dict
        The tolerance.json document: ``nominal``, ``cases`` (``kind``, ``value``,
        ``unit``, ``efficiency``, ``stderr``, paired ``difference`` and its
        ``difference_stderr``), ``samples`` (the random parts), ``p5``,
        ``median``, ``worst`` over them.
    """
    from pipeline.trace.scene import Scene

    s = settings or settings_of(design)
    photons = s.photons if photons is None else int(photons)
    samples = s.samples if samples is None else int(samples)
    seed = s.seed if seed is None else int(seed)
    if photons < 1:
        raise ValueError(f"expected photons >= 1, got {photons}")
    t_start = time.perf_counter()
    scene = Scene.from_design(design)
    parts = _Parts(design, s, mesh, np.asarray(transform, dtype=np.float64), seed)
    cases = tm.one_at_a_time(s, design)
    randoms = tm.random_parts(s, samples, seed)
    total, done = 1 + len(cases) + len(randoms), 0

    def trace(p: tm.Perturbation):
        nonlocal done
        v, f, dip = parts.mesh(p)
        out = trace_outcomes(tm.as_built(scene, p), v, f, photons, seed)
        done += 1
        if progress is not None:
            progress(done, total)
        return out, dip, len(f)

    nominal, _, _ = trace(tm.Perturbation())
    case_docs = []
    for c in cases:
        out, dip, tris = trace(c.perturbation)
        doc = {"kind": c.kind, "value": c.value, "unit": c.unit} | _record(out, nominal)
        doc["triangles"] = tris
        if dip:
            doc["dipped_mm"] = dip
            doc["note"] = (f"the part would reach {dip:.3g} mm below the window or guide: kept just above "
                           "it (it rests there)")
        case_docs.append(doc)
    sample_docs = []
    for k, p in enumerate(randoms):
        out, dip, _ = trace(p)
        sample_docs.append({"index": k} | p.to_dict() | _record(out, nominal) | ({"dipped_mm": dip} if dip else {}))
    effs = np.array([d["efficiency"] for d in sample_docs])
    doc = {
        "design": design.name,
        "engine": "mesh (Embree)",
        "photons": photons,
        "seed": seed,
        "paired": PAIRING,
        "units": {"length": "mm", "angle": "degrees"},
        "print_direction": {"transform": np.asarray(transform, dtype=np.float64).tolist(),
                            "build_axis": (np.asarray(transform, dtype=np.float64)[2, :3]).tolist(),
                            "source": transform_source},
        "settings": dataclasses.asdict(s) | {"photons": photons, "samples": samples, "seed": seed},
        "nominal": {"efficiency": nominal.efficiency, "stderr": nominal.stderr, "photons": photons,
                    "fates": nominal.fates.to_dict(), "triangles": int(len(parts.faces))},
        "cases": case_docs,
        "samples": sample_docs,
        "p5": float(np.percentile(effs, 5)) if effs.size else None,
        "median": float(np.median(effs)) if effs.size else None,
        "worst": float(effs.min()) if effs.size else None,
        "worst_sample": int(np.argmin(effs)) if effs.size else None,
    }
    doc["timings_s"] = {"total": time.perf_counter() - t_start}
    return doc


def case_name(case: dict) -> str:
    """A case's name for messages: ``offset -0.3 mm``, ``tilt_x +0.2 degrees``, ``layer 0.2 mm``."""
    v = case["value"]
    signed = case["kind"] in ("offset", "tilt_x", "tilt_y", "warp")
    return f"{case['kind']} {v:+.3g} {case['unit']}" if signed else f"{case['kind']} {v:.3g} {case['unit']}"


def check(doc: dict, settings: ToleranceSettings, sigma: float) -> dict | None:
    """The `tolerance` check of an analysis, or None when `settings` set no threshold.

    Every one-at-a-time case, the nominal (for `min_efficiency`) and the p5
    of the random parts are held to the thresholds: an efficiency may fall
    short of ``min_efficiency`` by at most `sigma` of its standard errors, a
    loss may exceed ``max_loss`` of the nominal by at most `sigma` paired
    standard errors.  The check names each item that fails.
    """
    if not settings.checked:
        return None
    nominal = doc["nominal"]["efficiency"]
    items = [("nominal", nominal, doc["nominal"]["stderr"], 0.0, 0.0)]
    items += [(case_name(c), c["efficiency"], c["stderr"], -c["difference"], c["difference_stderr"])
              for c in doc["cases"]]
    if doc.get("p5") is not None and doc["samples"]:
        near = min(doc["samples"], key=lambda d: abs(d["efficiency"] - doc["p5"]))
        items.append((f"p5 of {len(doc['samples'])} random parts", doc["p5"], near["stderr"],
                      nominal - doc["p5"], near["difference_stderr"]))
    failing = []
    for name, eff, err, loss, loss_err in items:
        short = settings.min_efficiency > 0 and eff + sigma * err < settings.min_efficiency
        lossy = settings.max_loss < 1 and loss > settings.max_loss * nominal + sigma * loss_err
        if short or lossy:
            failing.append({"case": name, "efficiency": eff, "stderr": err,
                            "loss": loss / nominal if nominal > 0 else None})
    floor = max(settings.min_efficiency, (1.0 - settings.max_loss) * nominal if settings.max_loss < 1 else 0.0)
    lowest = min(items, key=lambda it: it[1])
    rules = []
    if settings.min_efficiency > 0:
        rules.append(f"efficiency >= min_efficiency {settings.min_efficiency:g} within {sigma:g} standard errors")
    if settings.max_loss < 1:
        rules.append(f"loss <= max_loss {settings.max_loss:g} of the nominal within {sigma:g} paired "
                     "standard errors")
    record = {"value": lowest[1], "limit": floor, "pass": not failing, "unit": "efficiency",
              "rule": "every case, the nominal and the p5 of the random parts: " + "; ".join(rules),
              "lowest": lowest[0], "failing": failing,
              "min_efficiency": settings.min_efficiency, "max_loss": settings.max_loss, "sigma": sigma}
    if failing:
        shown = ", ".join(f"{f['case']} ({f['efficiency']:.4f})" for f in failing[:4])
        record["note"] = f"failing: {shown}" + (f" and {len(failing) - 4} more" if len(failing) > 4 else "")
    return record


def headline(doc: dict) -> str:
    """One line: the worst one-at-a-time case and the random parts' p5 / median."""
    parts = []
    if doc["cases"]:
        c = min(doc["cases"], key=lambda c: c["efficiency"])
        parts.append(f"worst case {case_name(c)}: {c['efficiency']:.4f} ({c['difference']:+.4f} +- "
                     f"{c['difference_stderr']:.4f} paired)")
    if doc["samples"]:
        parts.append(f"{len(doc['samples'])} random parts: p5 {doc['p5']:.4f}, median {doc['median']:.4f}")
    return (f"nominal {doc['nominal']['efficiency']:.4f} ({doc['photons']} photons); "
            + "; ".join(parts))


def summary_lines(doc: dict) -> list[str]:
    """A readable table of the analysis (efficiency, paired difference, per case)."""
    n = doc["nominal"]
    lines = [f"  nominal       {n['efficiency']:.5f} +- {n['stderr']:.5f}  ({doc['photons']} photons, seed "
             f"{doc['seed']}, mesh engine; every case on the same photons)"]
    for c in doc["cases"]:
        lines.append(f"  {case_name(c):24s} {c['efficiency']:.5f} +- {c['stderr']:.5f}   "
                     f"{c['difference']:+.5f} +- {c['difference_stderr']:.5f} paired"
                     + (f"  ({c['note']})" if c.get("note") else ""))
    if doc["samples"]:
        lines.append(f"  {len(doc['samples'])} random parts (every tolerance at once): p5 {doc['p5']:.5f}, "
                     f"median {doc['median']:.5f}, worst {doc['worst']:.5f} (part {doc['worst_sample']})")
    return lines


def finite(x):
    """JSON-safe: inf / nan to None, numpy scalars to Python (recursively)."""
    if isinstance(x, dict):
        return {k: finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x
