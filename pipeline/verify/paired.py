"""`engines_agree` on the same photons: the kernel on the part's own face beside the mesh engine.

Both engines draw the same photons from one seed (the counter-based stream
of `pipeline.trace.sources`) through the same physics.  Where verify can
rebuild the face that the part carries -- the file is the STL or 3MF
geometry.json vouches for (its sha256), and geometry.json names the nodes
of the face its kernel traced -- the kernel traces that face on verify's
own photons and on geometry.json's, and each pair of traces is compared on
its shared photons (`paired_z`).

The two-sample rule it replaces (the mesh engine against geometry.json's
own 20,000-photon kernel trace, still the fallback in
`report_json.efficiency_checks`) carried that trace's luck: at 3 standard
errors it fails about 1 good part in 400, and it resolved only what 20,000
photons resolve.  On shared photons the luck cancels and the resolution is
that of verify's own photon count.  The face is read from the part itself
(`part_face`): at each node the hit of a vertical ray up through the window,
snapped to the part's vertex there where it has one (the STL carries the
face's nodes exactly, in float32; a refined cell or a plateau the solid's
boolean cut has nodes that are no vertex).
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np

from pipeline.surface_io import Heightfield

#: A mesh vertex this close (mm, in x and y) to a node is the face's node
#: (the STL stores float32: 1e-5 mm at 100 mm).
NODE_MM = 1e-4
#: Vertices looked at per node: the face's, and above it those of the lip, the flange and
#: the back that share its x, y.
VERTICES_PER_NODE = 8
#: A vertex this close (mm, in z) to a node's ray hit is the face's node.
SNAP_MM = 1e-3


def traced_nodes(geometry: dict | None):
    """(x, y) of the grid geometry.json's kernel traced the smoothed face on, or None."""
    try:
        grid = geometry["efficiency"]["smoothed"]["grid"]
        x = np.asarray(grid["x_mm"], dtype=np.float64)
        y = np.asarray(grid["y_mm"], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        return None
    if x.ndim != 1 or y.ndim != 1 or x.size < 2 or y.size < 2:
        return None
    if not (np.all(np.diff(x) > 0) and np.all(np.diff(y) > 0)):
        return None
    return x, y


#: geometry.json's `files` entries whose triangles are the meshed face itself (the STEP
#: carries a B-spline, tessellated afresh on reading; the print copy is turned over).
FACE_MESHES = ("stl", "threemf")


def vouched_for(geometry: dict | None, path: Path) -> bool:
    """Whether `path` is byte for byte the STL or 3MF geometry.json lists (by its sha256)."""
    files = (geometry or {}).get("files")
    if not isinstance(files, dict):
        return False
    sums = {files[k].get("sha256") for k in FACE_MESHES if isinstance(files.get(k), dict)}
    return hashlib.sha256(Path(path).read_bytes()).hexdigest() in sums


def part_face(mesh, x: np.ndarray, y: np.ndarray) -> tuple[Heightfield, int]:
    """The part's optical face at the nodes (x, y), and how many nodes came from rays alone.

    Each node's height is the lowest hit of a vertical ray up through the
    window, snapped to the mesh vertex at that node when one lies within
    SNAP_MM of the hit (the ray's float32 distance is coarser than the
    vertex; a ray on a wall plane is moved NODE_MM inside, where it hits the
    face a slope times NODE_MM off the node).  Vertices elsewhere on the
    node's vertical line (the lip's, the back's) are not the face's and are
    not taken.

    Raises
    ------
    ValueError
        A ray up through the window misses the part.
    """
    from scipy.spatial import cKDTree

    from pipeline.verify.face import heights_up

    X, Y = np.meshgrid(x, y)
    nodes = np.column_stack([X.ravel(), Y.ravel()])
    v = np.asarray(mesh.vertices, dtype=np.float64)
    hit = heights_up(mesh, x, y, inset=NODE_MM, start=float(v[:, 2].min()) - 1.0).ravel()
    # the few nearest vertices of each node: on a wall the lip's share the face's x, y
    dist, idx = cKDTree(v[:, :2]).query(nodes, k=VERTICES_PER_NODE, distance_upper_bound=NODE_MM)
    heights = np.where(np.isfinite(dist), v[np.minimum(idx, len(v) - 1), 2], np.inf)
    off = np.abs(heights - hit[:, None])
    best = np.argmin(off, axis=1)
    snapped = off[np.arange(len(hit)), best] <= SNAP_MM
    z = np.where(snapped, heights[np.arange(len(hit)), best], hit)
    return (Heightfield(np.asarray(x, np.float64), np.asarray(y, np.float64), z.reshape(X.shape)),
            int(np.sum(~snapped)))


def kernel_pair(design, mesh, path: Path, geometry: dict | None, result) -> dict:
    """The kernel's traces of the part's face, or why there are none.

    Returns ``{"kernel": TraceResult on `result`'s photons, "claim": the claim's
    detected count or None, "face_claim": TraceResult on the claim's photons
    or None, "face": {...}}``, or ``{"reason": str}`` when the face cannot be
    rebuilt exactly (the check then falls back to the two-sample rule).
    """
    if result.engine != "mesh":
        return {"reason": f"the {result.engine} engine draws its own photons"}
    nodes = traced_nodes(geometry)
    if nodes is None:
        return {"reason": "geometry.json names no grid of its smoothed face (written by an older "
                          "pipeline shape)"}
    if not vouched_for(geometry, path):
        return {"reason": f"{Path(path).name} is not the STL or 3MF geometry.json lists (sha256), so "
                          "its triangles need not be the face on geometry.json's grid"}
    try:
        face, from_rays = part_face(mesh, *nodes)
    except ValueError as exc:
        return {"reason": f"the part's face could not be read at geometry.json's nodes: {exc}"}
    from pipeline.trace.kernel import trace_heightfield
    from pipeline.trace.scene import Scene

    scene = Scene.from_design(design)
    claim = _claimed_trace(geometry)
    try:
        kernel = trace_heightfield(scene, face, result.photons, result.seed)
        face_claim = (trace_heightfield(scene, face, claim["photons"], claim["seed"])
                      if claim is not None else None)
    except ValueError as exc:      # a face dipping into the guide: the kernel cannot trace it
        return {"reason": f"the kernel cannot trace the part's face: {exc}"}
    return {"kernel": kernel, "claim": claim, "face_claim": face_claim,
            "face": {"nodes": [int(face.x.size), int(face.y.size)],
                     "from_vertices": int(face.z.size - from_rays), "from_rays": from_rays}}


def _claimed_trace(geometry: dict) -> dict | None:
    """geometry.json's kernel trace of the smoothed face: photons, seed, detected (or None)."""
    try:
        eff = geometry["efficiency"]
        return {"photons": int(eff["photons"]), "seed": int(eff["seed"]),
                "detected": int(eff["smoothed"]["fates"]["detected"]["total"])}
    except (KeyError, TypeError, ValueError):
        return None


def paired_z(a: int, b: int, photons: int) -> float:
    """Net detections a - b of the same photons, in standard errors of an independent re-trace.

    The scale is sqrt(2 p (1 - p) n), p the mean efficiency: the spread of the
    difference of two independent traces of n photons each.  On the same
    photons most of that spread cancels (a photon that both geometries detect
    or both lose adds nothing), so the rule is at least as strict as the
    two-sample one at the same photon count, and no luck of either trace is
    left in it to fail a good part.
    """
    p = (a + b) / (2.0 * photons)
    scale = math.sqrt(2.0 * p * (1.0 - p) * photons)
    if scale == 0:
        return 0.0 if a == b else math.copysign(math.inf, a - b)
    return (a - b) / scale


def paired_check(result, pair: dict, tolerance: float) -> dict:
    """The `engines_agree` record of the paired traces (before its status).

    Two pairs, each within `tolerance` (`paired_z`): the mesh engine on the
    part against the kernel on the part's face, on verify's photons (the
    engines); and the kernel on that face against geometry.json's trace of the
    face it claims, on geometry.json's photons (the export: the part carries
    that face).  Neither is compared with the rounding bounds of
    `pipeline.tolerances.PAIRED`: where a clip plane creases the face the
    kernel's grid holds the crease only to within its cells (docs/geometry.md),
    and on a resonance that and a float32 STL change a few paths in 10^3, half each way.
    """
    kernel = pair["kernel"]
    n = int(result.photons)
    z = paired_z(int(result.detected), int(kernel.detected), n)
    record = {
        "value": z, "limit": tolerance, "pass": bool(abs(z) <= tolerance),
        "unit": "standard errors of an independent re-trace, on the same photons",
        "rule": (f"the same {n} photons through the part (mesh engine) and through its face read back "
                 "from the part (kernel): |net detections| / sqrt(2 p (1 - p) photons) <= limit; and the "
                 "same for the kernel on that face against geometry.json's smoothed face, on "
                 "geometry.json's photons (export)"),
        "paired": True,
        "net_detected": int(result.detected) - int(kernel.detected),
        "kernel": {"efficiency": float(kernel.efficiency), "stderr": float(kernel.stderr),
                   "detected": int(kernel.detected), "photons": int(kernel.photons),
                   "seed": int(kernel.seed), "fates": kernel.fates.to_dict()},
        "face": pair["face"],
    }
    claim, face_claim = pair.get("claim"), pair.get("face_claim")
    if claim is None or face_claim is None:
        record["export"] = {"skipped": "geometry.json's smoothed trace has no photons, seed or fates"}
        return record
    m = claim["photons"]
    ze = paired_z(int(face_claim.detected), claim["detected"], m)
    record["export"] = {"photons": m, "seed": claim["seed"], "claimed_detected": claim["detected"],
                        "face_detected": int(face_claim.detected), "value": ze,
                        "pass": bool(abs(ze) <= tolerance)}
    record["pass"] = bool(record["pass"] and record["export"]["pass"])
    if not record["export"]["pass"]:
        # the one line names the pair that failed: `value` is the engines' pair, which may pass
        record["note"] = (f"the export pair failed: on geometry.json's {m} photons the part's face "
                          f"catches {int(face_claim.detected)}, geometry.json's face {claim['detected']}: "
                          f"{ze:+.4g} standard errors; is geometry.json beside the part its own?")
    return record
