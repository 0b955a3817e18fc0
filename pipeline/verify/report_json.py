"""verify.json: the efficiency checks, the document, and its readable summary."""

from __future__ import annotations

import dataclasses
import math

from pipeline import verdict as rule
from pipeline.verify.claims import pooled_z, z_score

#: Every check verify makes, in the order verify.json lists them (`--skip` takes these names).
CHECKS = ("efficiency", "engines_agree", "watertight", "volume", "one_body", "genus", "min_wall",
          "inside_box", "covers_window", "holes", "overhang", "printer_volume", "tolerance")
#: verify.json's `engine`, by TraceResult.engine.
ENGINE_NAMES = {"mesh": "mesh (Embree)", "geant4": "geant4"}


def allowed_shortfall(settings, claimed: float, claimed_err: float, err: float) -> float:
    """How far a part may fall short of its claim: `max_loss` of it plus `tolerance` combined errors.

    `settings`: VerifySettings.  `pipeline shape` applies the same rule to its own two traces.
    """
    return settings.tolerance * math.hypot(err, claimed_err) + settings.max_loss * claimed


def efficiency_checks(result, claims: dict, settings, pair: dict | None = None) -> dict:
    """The re-traced efficiency against the claims, as checks.

    ``efficiency``: against the optimiser's claim, one-sided -- the part may
    not fall short by more than ``tolerance`` combined standard errors plus
    ``max_loss`` times the claim (a relative loss).  ``engines_agree``: the
    kernel on the very face the part carries.  With `pair` holding the
    kernel's trace of that face on the same photons (`paired.kernel_pair`),
    the two are compared on their shared photons (`paired.paired_check`); else,
    against geometry.json's smoothed efficiency, two-sided -- the engines
    (and the export) agree within ``tolerance`` combined standard errors,
    and ``pairing`` says why the photons could not be paired.
    """
    eff, err = result.efficiency, result.stderr
    tol = settings.tolerance
    out = {}
    c = claims.get("optimiser")
    if c is None:
        out["efficiency"] = {"value": None, "limit": None, "pass": None, "unit": "fraction of the claim",
                             "rule": "", "skipped": "no claim found (surface.json / geometry.json next to the mesh)"}
    else:
        z = z_score(eff, err, c["efficiency"], c["stderr"])
        claimed = c["efficiency"]
        allowed = allowed_shortfall(settings, claimed, c["stderr"], err)
        # value and limit as relative changes, so that "value >= limit" is the rule
        change = (eff - claimed) / claimed if claimed > 0 else 0.0
        limit = -allowed / claimed if claimed > 0 else -allowed
        out["efficiency"] = {
            "value": change, "limit": limit, "pass": bool(claimed - eff <= allowed),
            "unit": "fraction of the claim",
            "rule": "(re-traced - claimed) / claimed >= -(max_loss + tolerance combined "
                    "standard errors / claimed)",
            "z": z, "claim": c, "shortfall": claimed - eff, "max_loss": settings.max_loss}
    s = claims.get("smoothed")
    if pair is not None and "kernel" in pair:
        from pipeline.verify.paired import paired_check

        out["engines_agree"] = paired_check(result, pair, tol)
    elif s is None:
        out["engines_agree"] = {"value": None, "limit": tol, "pass": None, "unit": "standard errors",
                                "rule": "", "skipped": "geometry.json has no smoothed-face efficiency"}
    else:
        # two independent binomial traces: their difference in the pooled standard error
        # (each one's own error vanishes near an efficiency of 1)
        if s.get("photons") and result.photons:
            z = pooled_z(eff, int(result.photons), s["efficiency"], int(s["photons"]))
        else:
            z = z_score(eff, err, s["efficiency"], s["stderr"])
        out["engines_agree"] = {
            "value": z, "limit": tol, "pass": bool(abs(z) <= tol), "unit": "standard errors",
            "rule": f"|{result.engine} engine on the part - kernel on its optical face| in pooled "
                    "binomial standard errors <= limit",
            "paired": False, "claim": s}
        if pair is not None and "reason" in pair:
            out["engines_agree"]["pairing"] = pair["reason"]
    return out


def with_states(checks: dict, skip=()) -> dict:
    """Every check with its ``status`` (pass, fail, not run, skipped); the names in
    `skip` marked as skipped on request (`pipeline.verdict`)."""
    out = {}
    for name, ch in checks.items():
        ch = rule.skipped_record(ch) if name in skip else dict(ch)
        ch["status"] = rule.state_of(ch)
        out[name] = ch
    return out


def verify_document(design, path, fmt: str, mesh, result, claims: dict, checks: dict,
                    timings: dict) -> dict:
    """The verify.json document (plain JSON types only).

    `checks` carry their ``status`` (`with_states`); the document's ``verdict``
    follows the one rule of `pipeline.verdict`, and ``pass`` is true only for
    the verdict "pass".
    """
    c = claims.get("optimiser") or {}
    states = rule.summarise(checks)
    z = checks["efficiency"].get("z")
    return {
        "design": design.name,
        "mesh": str(path),
        "format": fmt,
        "units": "mm",
        "efficiency": result.efficiency,
        "stderr": result.stderr,
        "photons": int(result.photons),
        "seed": int(result.seed),
        "engine": ENGINE_NAMES.get(result.engine, result.engine),
        "detected": int(result.detected),
        "absorbed": int(result.absorbed),
        "lost_limit": int(result.lost_limit),
        "escaped": int(result.escaped),
        "fates": result.fates.to_dict() if result.fates is not None else None,
        "histogram": [int(h) for h in result.histogram],
        "claimed_efficiency": c.get("efficiency"),
        "claimed_stderr": c.get("stderr"),
        "claimed_photons": c.get("photons"),
        "claim_source": c.get("source"),
        "z": z,
        "checks": _plain(checks),
        "verdict": states["verdict"],
        "failures": states["failures"],
        "not_run": states["not_run"],
        "skipped": states["skipped"],
        "pass": states["verdict"] == rule.PASS,
        "part": {"triangles": int(len(mesh.faces)), "vertices": int(len(mesh.vertices)),
                 "bounds_mm": mesh.bounds.tolist()},
        "settings": dataclasses.asdict(design.verify),
        "timings_s": timings | {"trace_s": result.seconds},
    }


def _plain(x):
    """numpy scalars/arrays and inf/nan to JSON-safe values."""
    import numpy as np

    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    return x


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(e) for e in v) + "]"
    return str(v)


def failure_lines(doc: dict) -> list[str]:
    """One line per failed check (name, value, limit, rule) and per check that did not run (why)."""
    lines = []
    for name in doc["failures"]:
        ch = doc["checks"][name]
        extra = f" ({ch['note']})" if ch.get("note") else ""
        lines.append(f"FAILED {name}: {_fmt(ch['value'])} {ch['unit']}, limit {_fmt(ch['limit'])}"
                     f" -- {ch['rule']}{extra}")
    for name in doc.get("not_run", []):
        lines.append(f"NOT RUN {name}: {doc['checks'][name].get('skipped', '')} "
                     f"(--skip {name} to leave it out on purpose)")
    return lines


STATE_LABELS = {rule.PASS: "ok     ", rule.FAIL: "FAIL   ", rule.NOT_RUN: "NOT RUN", rule.SKIPPED: "skipped"}


def summary(doc: dict) -> str:
    """A readable multi-line summary of a verify.json document."""
    lines = [f"{doc['design']}: verify {doc['mesh']} ({doc['format']}, {doc['part']['triangles']} triangles)"]
    lines.append(f"  efficiency  {doc['efficiency']:.5f} +- {doc['stderr']:.5f}  "
                 f"({doc['photons']} photons, seed {doc['seed']}, engine {doc['engine']})")
    if doc["claimed_efficiency"] is not None:
        lines.append(f"  claimed     {doc['claimed_efficiency']:.5f} +- {doc['claimed_stderr']:.5f}  "
                     f"({doc['claimed_photons']} photons, {doc['claim_source']});  z = {doc['z']:+.2f}")
    else:
        lines.append("  claimed     - (no surface.json / geometry.json next to the mesh)")
    if doc.get("tolerance"):   # issue 12: the part as printed and mounted
        from pipeline.tolerance.analysis import headline

        lines.append("  tolerance   " + headline(doc["tolerance"]))
    for name, ch in doc["checks"].items():
        state = STATE_LABELS[rule.state_of(ch)]
        what = ch.get("skipped") or f"{_fmt(ch['value'])} {ch['unit']} (limit {_fmt(ch['limit'])})"
        lines.append(f"  {state} {name:15s} {what}")
    lines.append("  " + rule.describe(doc))
    return "\n".join(lines)
