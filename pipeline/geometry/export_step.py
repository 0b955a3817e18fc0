"""The STEP part: B-spline optical face, straight extrusions, OCP booleans.

The same set as the mesh (`features`): (Above ∩ Keep) − Holes.  The optical
face and the offset back are already bicubic splines (scipy); each becomes a
`Geom_BSplineSurface` with the same knots and coefficients, so the STEP
surface *is* the smoothed surface (no second fit, hence none of the
overshoot a re-interpolation shows near kinks).  Each is made solid by a
straight extrusion along z (robust, unlike `Solid.thicken`).  The holes are
true cylinders here.  Volumes use adaptive `BRepGProp` integration: the
default one behind build123d's `Solid.volume` errs by ~0.7 % on these faces.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from pipeline.errors import CheckFailed
from pipeline.geometry.features import Layout

log = logging.getLogger(__name__)

#: How far below the floor (and above the wall top, where the face reaches it) the
#: STEP's clip planes sit (mm): far above OCC's 1e-7 mm tolerance, far below any
#: printer's or mill's resolution.
CLIP_GAP = 1e-3
#: Fuzzy values (mm) a boolean is built again with where OCC's exact one does not give
#: one solid: where a clip plane cuts the face's spline at a shallow angle, OCC's exact
#: common of prism and box came out empty (seed 33's perfect-mirror parallel-wall-1, its
#: fit 0.065 mm below the floor: "0 solids", and the part fell back to the 5 um fit),
#: and with 1e-5 mm it is the one solid, of the volume the exact common gives with the
#: plane 1 um lower (1e-6 mm left seed 31's resonance empty).
#: Far below CLIP_GAP, the fits' 0.5 um and any printer's resolution.
FUZZY_RETRIES = (1e-5, 1e-4)
#: OCP booleans may use every core (they are the slow part of the STEP export).
_PARALLEL = True


def above_wall_bottom(wall_top: float, z_hi: float, face_heights: np.ndarray) -> float:
    """Height of the bottom face of the STEP's region above the wall top, mm.

    The wall top itself, unless the fit reaches that plane (a plateau on the
    top clip: its rim aimed beyond it, its inside free), where a box face on a
    spline that touches it made the last common come out empty ("0 solids";
    a zoo surface, a third of it on the top): then CLIP_GAP above, as the
    floor's clip sits below.
    """
    if float(np.max(face_heights)) >= z_hi - CLIP_GAP:
        return wall_top + CLIP_GAP
    return wall_top


def spline_to_geom(spline, dz: float = 0.0):
    """The scipy bicubic spline z(x, y) as an exact Geom_BSplineSurface (u = x, v = y).

    Poles sit at the Greville abscissae of each knot vector, where a B-spline
    of degree k reproduces the linear function u exactly; their z are the
    spline's own coefficients.
    """
    from OCP.collections import Array1_double, Array1_int, Array2_gp_Pnt
    from OCP.Geom import Geom_BSplineSurface
    from OCP.gp import gp_Pnt

    tx, ty, c = spline.tck
    kx, ky = spline.degrees
    nxc, nyc = len(tx) - kx - 1, len(ty) - ky - 1
    coef = np.asarray(c, np.float64).reshape(nxc, nyc)
    gx = np.array([tx[i + 1:i + kx + 1].mean() for i in range(nxc)])
    gy = np.array([ty[j + 1:j + ky + 1].mean() for j in range(nyc)])
    poles = Array2_gp_Pnt(1, nxc, 1, nyc)
    for i in range(nxc):
        for j in range(nyc):
            poles.SetValue(i + 1, j + 1, gp_Pnt(float(gx[i]), float(gy[j]), float(coef[i, j] + dz)))

    def knots(t):
        u, m = np.unique(np.asarray(t, np.float64), return_counts=True)
        ku, km = Array1_double(1, len(u)), Array1_int(1, len(u))
        for a, (val, mult) in enumerate(zip(u, m)):
            ku.SetValue(a + 1, float(val))
            km.SetValue(a + 1, int(mult))
        return ku, km

    (ux, mx), (uy, my) = knots(tx), knots(ty)
    return Geom_BSplineSurface(poles, ux, uy, mx, my, kx, ky)


def surface_departure(surface, f, x0, x1, y0, y1, n: int) -> float:
    """Largest |B-spline z - f| at the centres of an n x n sampling grid, mm."""
    xs = np.linspace(x0, x1, n + 1)
    ys = np.linspace(y0, y1, n + 1)
    xc, yc = 0.5 * (xs[1:] + xs[:-1]), 0.5 * (ys[1:] + ys[:-1])
    X, Y = np.meshgrid(xc, yc, indexing="ij")
    zb = np.array([[surface.Value(float(u), float(v)).Z() for v in yc] for u in xc])
    return float(np.abs(zb - f(X, Y)).max())


def _box(x0, x1, y0, y1, z0, z1):
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox
    from OCP.gp import gp_Pnt

    return BRepPrimAPI_MakeBox(gp_Pnt(x0, y0, z0), gp_Pnt(x1, y1, z1)).Shape()


def _prism(surface, x0, x1, y0, y1, dz):
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace
    from OCP.BRepPrimAPI import BRepPrimAPI_MakePrism
    from OCP.gp import gp_Vec

    face = BRepBuilderAPI_MakeFace(surface, x0, x1, y0, y1, 1e-7).Face()
    return BRepPrimAPI_MakePrism(face, gp_Vec(0.0, 0.0, dz)).Shape()


def _op(kind: str, a, b, label: str):
    """The boolean `kind` of a with b (a shape or a list of shapes), meant to give one solid.

    Where OCC's exact boolean does not give one solid, it is built again with
    each of FUZZY_RETRIES in turn, and the first single solid is kept (else
    the last result, for the caller's check to name).
    """
    shape = _boolean(kind, a, b, label, 0.0)
    for fuzzy in FUZZY_RETRIES:
        if len(_solids(shape)) == 1:
            break
        log.info("STEP: the %s at %s gave %d solids; built again with a fuzzy value of %g mm",
                 kind, label, len(_solids(shape)), fuzzy)
        shape = _boolean(kind, a, b, label, fuzzy)
    return shape


def _boolean(kind: str, a, b, label: str, fuzzy: float):
    """OCC's boolean `kind` of a with b; `fuzzy` > 0: entities that close (mm) count as touching."""
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Common, BRepAlgoAPI_Cut, BRepAlgoAPI_Fuse

    cls = {"fuse": BRepAlgoAPI_Fuse, "common": BRepAlgoAPI_Common, "cut": BRepAlgoAPI_Cut}[kind]
    from OCP.collections import List_TopoDS_Shape as TopTools_ListOfShape

    args, tools = TopTools_ListOfShape(), TopTools_ListOfShape()
    args.Append(a)
    for tool in (b if isinstance(b, list) else [b]):
        tools.Append(tool)
    op = cls()
    op.SetArguments(args)
    op.SetTools(tools)
    op.SetRunParallel(_PARALLEL)
    op.SetUseOBB(True)
    if fuzzy > 0.0:
        op.SetFuzzyValue(fuzzy)
    op.Build()
    if not op.IsDone():
        raise CheckFailed(f"geometry: STEP: boolean {kind} failed at {label}")
    return op.Shape()


def build_step_solid(layout: Layout, face, back):
    """The part as an OCP TopoDS_Solid plus a summary of its B-spline surfaces.

    Parameters
    ----------
    layout : Layout
    face : SmoothSurface
        The smoothed optical face: its spline becomes the B-spline face exactly;
        its clip to the wall top is the same union with the region above
        z = H as in the mesh, its clip below by one more intersection.
    back : shell.OffsetBack or None (flat back)
        Its spline becomes the back B-spline exactly.
    """
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2, gp_Dir, gp_Pnt

    L = layout
    W, D = L.width, L.depth
    z_big = L.z_top + 1.0
    # the face's prism must reach above the part from the spline's lowest point: where the
    # fit passes below the floor clip (censored nodes) it can dive far below z_low, and a
    # shorter prism left a gap under the flange (a robust arapuca-parallel surface, a quarter
    # of it on the floor: STEP -1.07 % against the STL). A B-spline lies above its lowest
    # coefficient (convex hull), so that bounds it.
    z_min = min(L.z_low, float(np.min(face.spline.tck[2])))
    depth = z_big - z_min + 2.0
    s_face = spline_to_geom(face.spline)
    fits = {"optical_face": {
        "construction": "the smoothing spline's own knots and coefficients (exact, bicubic)",
        "poles": [s_face.NbUPoles(), s_face.NbVPoles()],
        "departure_max_mm": surface_departure(s_face, face.spline.ev, 0.0, W, 0.0, D, 64)}}
    column = _prism(s_face, 0.0, W, 0.0, D, depth)
    sampled = face.spline(np.linspace(0, W, 257), np.linspace(0, D, 257))
    if sampled.min() < face.z_lo:
        # the clip plane sits CLIP_GAP below z_lo: where the fit lies *on* the floor plane
        # (a plane result, its skirts raised) a box face coplanar with the spline made the
        # boolean drop a third of the part (xarapuca-cell, plane at 6.97 mm: -32.8 %)
        clipped = _op("common", column, _box(-1, W + 1, -1, D + 1, face.z_lo - CLIP_GAP, z_big + 2),
                      "clip below")
        if len(_solids(clipped)) != 1:
            # should OCC's common, exact and fuzzy (`_op`), still not be one solid where the
            # plane cuts the spline at a shallow angle: cutting away the regions below and
            # above is the same set (seed 31's resonance, dipping 0.07 mm below the floor,
            # was built so before the fuzzy retry; the prism lies below its highest
            # coefficient plus depth)
            z_max = max(z_big, float(np.max(face.spline.tck[2]))) + depth
            clipped = _op("cut", column, [_box(-2, W + 2, -2, D + 2, z_min - 3.0, face.z_lo - CLIP_GAP),
                                          _box(-2, W + 2, -2, D + 2, z_big + 2, z_max + 3.0)],
                          "clip below, as a cut")
            log.info("STEP: OCC's common at the floor clip came out empty; built as a cut")
        column = clipped
    above = _op("fuse", column, _box(L.outline[0] - 1, L.outline[1] + 1, L.outline[2] - 1,
                                      L.outline[3] + 1, above_wall_bottom(L.flange_bottom, face.z_hi, sampled),
                                      z_big + 1), "above")
    if L.back == "flat":
        keep = _box(*L.outline, L.z_low - 1, L.z_top)
    else:
        rim = _op("cut", _box(*L.outline, L.z_low - 2, L.flange_top),
                  _box(*L.inset(L.lip_width), L.z_low - 3, L.flange_top + 1), "rim")
        bx0, bx1, by0, by1 = L.inset(L.lip_width / 2)
        s_back = spline_to_geom(back.spline, back.lift)
        fits["back"] = {"construction": "the offset back's interpolating spline (exact, bicubic)",
                        "poles": [s_back.NbUPoles(), s_back.NbVPoles()],
                        "departure_max_mm": surface_departure(s_back, back, bx0, bx1, by0, by1, 64)}
        keep = _op("fuse", rim, _prism(s_back, bx0, bx1, by0, by1, -depth), "keep")
    part = _op("common", above, keep, "part")
    h = L.flange_top - L.flange_bottom + 2.0
    cylinders = [BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(hx, hy, L.flange_bottom - 1.0), gp_Dir(0, 0, 1)),
                                          L.hole_diameter / 2, h).Shape() for hx, hy in L.holes]
    if cylinders:
        part = _op("cut", part, cylinders, "holes")
    solids = _solids(part)
    if len(solids) != 1:
        raise CheckFailed(f"geometry: STEP: {len(solids)} solids, expected one")
    if not _valid(solids[0]):
        raise CheckFailed("geometry: STEP: the solid is not valid (BRepCheck)")
    return solids[0], fits


def _solids(shape) -> list:
    from OCP.TopAbs import TopAbs_SOLID
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    out, exp = [], TopExp_Explorer(shape, TopAbs_SOLID)
    while exp.More():
        out.append(TopoDS.Solid(exp.Current()))
        exp.Next()
    return out


def _valid(shape) -> bool:
    from OCP.BRepCheck import BRepCheck_Analyzer

    return bool(BRepCheck_Analyzer(shape).IsValid())


def step_volume(shape, eps: float = 1e-3) -> float:
    """Volume of an OCP shape, mm^3 (adaptive integration, relative eps)."""
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    props = GProp_GProps()
    BRepGProp.VolumeProperties_s(getattr(shape, "wrapped", shape), props, eps, False, False)
    return float(props.Mass())


def _quiet() -> None:
    """OCP's translators print statistics to stdout; the CLI owns the terminal."""
    from OCP.Message import Message, Message_Gravity

    for printer in Message.DefaultMessenger_s().Printers():
        printer.SetTraceLevel(Message_Gravity.Message_Fail)


def step_time_stamp() -> str | None:
    """The STEP header's time stamp from ``SOURCE_DATE_EPOCH``, or None (OCC's: the time of writing).

    The header's FILE_NAME carries when the file was made (ISO 10303-21); it is
    the only field of the STEP that differs between two runs of the same design
    and surface.  The reproducible-builds variable fixes it, so that the part's
    files are byte-identical run to run (geometry.json's sha256 included).
    """
    from pipeline.source_date import source_date

    moment = source_date()
    return None if moment is None else moment.strftime("%Y-%m-%dT%H:%M:%S")


def write_step(solid, path: Path) -> None:
    """Export `solid` to STEP AP214 in mm; raise CheckFailed when the writer fails."""
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.Interface import Interface_Static
    from OCP.STEPControl import STEPControl_AsIs, STEPControl_Writer

    _quiet()
    writer = STEPControl_Writer()
    Interface_Static.SetCVal_s("write.step.unit", "MM")
    Interface_Static.SetCVal_s("write.step.schema", "AP214IS")
    if writer.Transfer(solid, STEPControl_AsIs) != IFSelect_RetDone:
        raise CheckFailed("geometry: STEP: the solid could not be translated to STEP")
    stamp = step_time_stamp()
    if stamp is not None:
        from OCP.APIHeaderSection import APIHeaderSection_MakeHeader
        from OCP.TCollection import TCollection_HAsciiString

        APIHeaderSection_MakeHeader(writer.Model()).SetTimeStamp(TCollection_HAsciiString(stamp))
    if writer.Write(str(path)) != IFSelect_RetDone or Path(path).stat().st_size == 0:
        from pipeline.atomic import target_of, why_write_failed
        from pipeline.errors import MachineError, os_cause

        refusal = why_write_failed(Path(path).parent)  # OCP says only that it failed
        if refusal is not None:
            raise MachineError(target_of(path), os_cause(refusal), errno_=refusal.errno)
        raise CheckFailed(f"geometry: STEP: writing {path} failed")


def read_step_check(path: Path) -> dict:
    """Re-import a STEP file: one valid solid; its volume (mm^3)."""
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.STEPControl import STEPControl_Reader

    _quiet()
    reader = STEPControl_Reader()
    if reader.ReadFile(str(path)) != IFSelect_RetDone or reader.TransferRoots() == 0:
        raise CheckFailed(f"geometry: STEP: {path} cannot be read back")
    solids = _solids(reader.OneShape())
    if len(solids) != 1:
        raise CheckFailed(f"geometry: STEP: re-import gives {len(solids)} solids, expected one")
    if not _valid(solids[0]):
        raise CheckFailed("geometry: STEP: re-imported solid is not valid")
    return {"solids": 1, "valid": True, "volume_mm3": step_volume(solids[0])}
