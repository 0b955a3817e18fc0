"""Re-trace an exported part with the mesh engine (Embree), in the box frame."""

from __future__ import annotations

import numpy as np

from pipeline.trace.result import TraceResult


def retrace(design, mesh, photons: int, seed: int, progress=None) -> TraceResult:
    """Efficiency of the trap whose reflector is `mesh` (any triangles, box frame, mm).

    The whole part is traced (flange, lip and all); the walls and window are
    the analytic planes of the design's box, as in every trace.
    """
    from pipeline.trace.mesh import MeshScene, trace_mesh
    from pipeline.trace.scene import Scene

    scene = Scene.from_design(design)
    ms = MeshScene(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64))
    try:
        return trace_mesh(scene, ms, int(photons), int(seed), progress=progress)
    finally:
        ms.close()
