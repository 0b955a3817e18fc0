"""What smoothing cost: the kernel's efficiency on the optimised and the smoothed face.

Both are traced with the fast heightfield tracer (`pipeline.trace.kernel`),
same photons, same seed.  The smoothed face is traced as the exact
triangulation that the STL carries (the mesh grid, the tracers' diagonal
convention).  Without the tracer installed the comparison is skipped and
says so.
"""

from __future__ import annotations

import logging

log = logging.getLogger(__name__)


def compare_efficiency(design, optimised, smoothed, photons: int, seed: int) -> dict:
    """{"photons", "seed", "optimised": {...}, "smoothed": {...}, "difference"} or {"skipped": why}.

    Each of "optimised" and "smoothed" holds efficiency, stderr, photons and
    fates (where every photon went, `pipeline.trace.result.Fates.to_dict`).

    optimised, smoothed : Heightfield
    """
    if photons <= 0:
        return {"skipped": "geometry.efficiency_photons = 0"}
    try:
        from pipeline.trace.kernel import trace_heightfield
        from pipeline.trace.scene import Scene
    except ImportError as exc:
        log.warning("efficiency comparison skipped: %s", exc)
        return {"skipped": f"the heightfield tracer is not available ({exc})"}
    scene = Scene.from_design(design)
    out = {"photons": int(photons), "seed": int(seed), "tracer": "pipeline.trace.kernel.trace_heightfield"}
    for name, hf in (("optimised", optimised), ("smoothed", smoothed)):
        r = trace_heightfield(scene, hf, photons=photons, seed=seed)
        out[name] = {"efficiency": float(r.efficiency), "stderr": float(r.stderr), "photons": int(r.photons),
                     "fates": r.fates.to_dict()}
    a, b = out["optimised"], out["smoothed"]
    diff = b["efficiency"] - a["efficiency"]
    sigma = (a["stderr"] ** 2 + b["stderr"] ** 2) ** 0.5
    out["difference"] = {"smoothed_minus_optimised": diff,
                         "in_standard_errors": diff / sigma if sigma > 0 else 0.0}
    return out
