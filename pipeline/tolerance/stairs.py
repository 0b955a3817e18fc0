"""Layer stair-stepping of a triangle mesh along a print direction.

A layer printer builds the part from slabs of height ``layer`` stacked along
its build axis, each slab the part's cross-section at the slab's mid-height
(what slicers take), so every surface becomes terraces: flat treads at
the layer boundaries joined by risers parallel to the build axis.  With
the build height ``s`` of a point (its z in the print frame) and layer
boundaries at ``s = k * layer`` (the bed at ``s = 0``), the surface between
the slicing planes ``s = (k - 1/2) layer`` and ``(k + 1/2) layer`` becomes
the tread at ``s = k * layer`` (a point's build height rounded to the nearest
boundary, for up- and down-facing surfaces alike), and where the surface
crosses a slicing plane a riser of one layer joins the two treads.

`terraces` builds exactly that mesh: every triangle is cut along the
slicing planes, every piece is moved along the build axis onto its tread,
and each cut segment gets its riser (two triangles).  Cut points are
computed from the unordered edge, so neighbouring triangles cut an edge at
the very same point and the result has no cracks; coincident vertices are
merged, so the mesh engine's exact refinement sees the neighbours.
"""

from __future__ import annotations

import numpy as np

#: A piece or riser with less area than this (mm^2) is dropped (the pieces of
#: faces parallel to the build axis collapse to lines; their risers replace them).
MIN_AREA_MM2 = 1e-12


def build_heights(vertices: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """Height of each point above the bed in the print frame, ``(n,)`` mm.

    Parameters
    ----------
    vertices : (n, 3) float, mm, box frame
    transform : (4, 4) float
        Box frame -> print frame (column vectors), as geometry.json's
        ``print_copy.transform``; the bed is the print frame's ``z = 0``.
    """
    T = np.asarray(transform, dtype=np.float64)
    return np.asarray(vertices, dtype=np.float64) @ T[2, :3] + T[2, 3]


def build_axis(transform: np.ndarray) -> np.ndarray:
    """The print frame's +z (the build direction) in the box frame, unit ``(3,)``."""
    T = np.asarray(transform, dtype=np.float64)
    axis = T[2, :3]
    return axis / np.linalg.norm(axis)


def _edge_point(a, sa, b, sb, c):
    """Where the edges a-b (heights sa, sb on either side of c) meet ``s = c``.

    Computed from the edge's lower end, so that both triangles sharing an
    edge get the same point to the last bit; an end on the plane is itself.
    """
    swap = sb < sa
    lo = np.where(swap[:, None], b, a)
    hi = np.where(swap[:, None], a, b)
    slo = np.where(swap, sb, sa)
    shi = np.where(swap, sa, sb)
    with np.errstate(divide="ignore", invalid="ignore"):   # edges that do not cross: masked by the callers
        t = (c - slo) / (shi - slo)
        p = lo + t[:, None] * (hi - lo)
    p = np.where((t <= 0.0)[:, None], lo, p)
    return np.where((t >= 1.0)[:, None], hi, p)


def _snap(points: np.ndarray, heights: np.ndarray, level: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Points moved along the build axis onto the build height `level`."""
    return points + (level - heights)[..., None] * axis


def _area(tri: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def _slab_polygons(tri: np.ndarray, s: np.ndarray, c_lo: np.ndarray, c_hi: np.ndarray):
    """Each triangle clipped to its slab ``c_lo <= s <= c_hi``: up to 9 points in order, with a mask.

    Walking the edges A->B, B->C, C->A, each edge gives its start corner when
    it lies in the slab, then its crossings of the slab's planes in the order
    the edge meets them: the clipped polygon's corners, in order.
    """
    m = len(tri)
    pts = np.zeros((m, 9, 3))
    ok = np.zeros((m, 9), dtype=bool)
    for e in range(3):
        a, b = tri[:, e], tri[:, (e + 1) % 3]
        sa, sb = s[:, e], s[:, (e + 1) % 3]
        pts[:, 3 * e] = a
        ok[:, 3 * e] = (sa >= c_lo) & (sa <= c_hi)
        rising = sb > sa
        first = np.where(rising, c_lo, c_hi)     # the plane met first along a -> b
        second = np.where(rising, c_hi, c_lo)
        for j, c in ((1, first), (2, second)):
            crosses = (np.minimum(sa, sb) < c) & (c < np.maximum(sa, sb))
            pts[:, 3 * e + j] = _edge_point(a, sa, b, sb, c)
            ok[:, 3 * e + j] = crosses
    return pts, ok


def _fan(pts: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Fan triangles ``(t, 3, 3)`` of polygons given as padded points with a validity mask."""
    order = np.argsort(~ok, axis=1, kind="stable")          # valid points first, in order
    pts = np.take_along_axis(pts, order[:, :, None], axis=1)
    n = ok.sum(axis=1)
    out = []
    for i in range(1, pts.shape[1] - 1):
        use = n >= i + 2
        out.append(np.stack([pts[use, 0], pts[use, i], pts[use, i + 1]], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 3, 3))


def _plane_segments(tri: np.ndarray, s: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Where each triangle crosses its plane ``s = c`` (it has corners strictly on both sides): ``(m, 2, 3)``."""
    ends = []
    hits = []
    for e in range(3):
        a, b = tri[:, e], tri[:, (e + 1) % 3]
        sa, sb = s[:, e], s[:, (e + 1) % 3]
        hits.append((np.minimum(sa, sb) < c) & (c <= np.maximum(sa, sb)) & (sa != sb))
        ends.append(_edge_point(a, sa, b, sb, c))
    hits = np.stack(hits, axis=1)
    ends = np.stack(ends, axis=1)
    order = np.argsort(~hits, axis=1, kind="stable")[:, :2]
    return np.take_along_axis(ends, order[:, :, None], axis=1)


def terraces(vertices: np.ndarray, faces: np.ndarray, transform: np.ndarray, layer: float):
    """The mesh as printed in layers of `layer` mm along the print direction of `transform`.

    Parameters
    ----------
    vertices : (n, 3) float, mm, box frame
    faces : (m, 3) int
    transform : (4, 4) float
        Box frame -> print frame (geometry.json ``print_copy.transform``).
    layer : float, mm
        Layer height (> 0).

    Returns
    -------
    vertices : (n', 3) float64, mm, box frame
    faces : (m', 3) int64
        Treads and risers; orientation is not kept consistent (the tracers do
        not need it) and the mesh is not meant for export.
    """
    if not layer > 0:
        raise ValueError(f"expected layer > 0, got {layer}")
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    axis = build_axis(transform)
    s_all = build_heights(v, transform)
    tri, s = v[f], s_all[f]
    # slab k spans the slicing planes (k - 1/2) layer .. (k + 1/2) layer; its tread is at k layer
    k_min = np.floor(s.min(axis=1) / layer + 0.5).astype(np.int64)
    k_max = np.floor(s.max(axis=1) / layer + 0.5).astype(np.int64)
    span = k_max - k_min + 1
    owner = np.repeat(np.arange(len(tri)), span)
    k = k_min[owner] + (np.arange(owner.size) - np.repeat(np.cumsum(span) - span, span))
    pts, ok = _slab_polygons(tri[owner], s[owner], (k - 0.5) * layer, (k + 0.5) * layer)
    level = np.repeat(k * layer, 9).reshape(-1, 9)
    treads = _fan(_snap(pts, build_heights(pts.reshape(-1, 3), transform).reshape(-1, 9), level, axis), ok)
    # a riser wherever a triangle crosses a slicing plane: from the tread below to the one above
    cross = k < k_max[owner]
    c = (k[cross] + 0.5) * layer
    seg = _plane_segments(tri[owner[cross]], s[owner[cross]], c)
    cs = np.repeat(c, 2).reshape(-1, 2)
    low = _snap(seg, cs, cs - 0.5 * layer, axis)
    high = _snap(seg, cs, cs + 0.5 * layer, axis)
    risers = np.concatenate([np.stack([low[:, 0], low[:, 1], high[:, 1]], axis=1),
                             np.stack([low[:, 0], high[:, 1], high[:, 0]], axis=1)])
    out = np.concatenate([treads, risers])
    out = out[_area(out) > MIN_AREA_MM2]
    unique, inverse = np.unique(out.reshape(-1, 3), axis=0, return_inverse=True)
    return unique, inverse.reshape(-1, 3).astype(np.int64)
