"""B-rep models built with OpenCASCADE for the CAD-in tests (no STEP file ships here).

Each builder returns a ``TopoDS_Shape`` in millimetres; :func:`step_bytes` and
:func:`iges_bytes` write it as the PLM exchange formats do. Callers skip without the
``cad`` extra (``pytest.importorskip("OCP")``).
"""

from __future__ import annotations

import os
import tempfile
from typing import Any

#: The parametric car: a Z-up, X-forward sedan in millimetres with the built-in family's
#: proportions (4.6 x 1.8 x 1.43 m): side profiles (x, z) of the lower body and of the
#: greenhouse, extruded across the car and filleted; wheels at x = +-wheel_x.
CAR: dict[str, Any] = {
    "body": (
        (-2300, 380),
        (-1900, 200),
        (1900, 200),
        (2300, 360),
        (2300, 640),
        (1500, 840),
        (900, 960),
        (-1100, 990),
        (-1900, 990),
        (-2300, 880),
    ),
    "cabin": ((-1200, 700), (1000, 700), (1000, 960), (400, 1430), (-650, 1430), (-1200, 990)),
    "width": 1800.0,
    "cabin_width": 1600.0,
    "fillet": 150.0,
    "wheel_x": 1400.0,
    "wheel_r": 330.0,
    "wheel_w": 230.0,
}


def _quiet() -> None:
    from OCP.Message import Message, Message_Gravity

    for printer in Message.DefaultMessenger_s().Printers():
        printer.SetTraceLevel(Message_Gravity.Message_Fail)


def box(dx: float = 1.0, dy: float = 2.0, dz: float = 3.0) -> Any:
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox

    return BRepPrimAPI_MakeBox(dx, dy, dz).Shape()


def cylinder(r: float = 10.0, h: float = 30.0) -> Any:
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeCylinder

    return BRepPrimAPI_MakeCylinder(r, h).Shape()


def _fillet_all(shape: Any, radius: float) -> Any:
    from OCP.BRepFilletAPI import BRepFilletAPI_MakeFillet
    from OCP.TopAbs import TopAbs_EDGE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    fillet = BRepFilletAPI_MakeFillet(shape)
    explorer = TopExp_Explorer(shape, TopAbs_EDGE)
    while explorer.More():
        fillet.Add(radius, TopoDS.Edge(explorer.Current()))
        explorer.Next()
    return fillet.Shape()


def _prism(profile: Any, width: float) -> Any:
    """The closed polygon ``profile`` of (x, z) points extruded over y in +-width/2."""
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace, BRepBuilderAPI_MakePolygon
    from OCP.BRepPrimAPI import BRepPrimAPI_MakePrism
    from OCP.gp import gp_Pnt, gp_Vec

    poly = BRepBuilderAPI_MakePolygon()
    for x, z in profile:
        poly.Add(gp_Pnt(float(x), -width / 2, float(z)))
    poly.Close()
    face = BRepBuilderAPI_MakeFace(poly.Wire()).Face()
    return BRepPrimAPI_MakePrism(face, gp_Vec(0.0, width, 0.0)).Shape()


def car(**overrides: Any) -> Any:
    """A parametric car body: the filleted lower body fused with the filleted
    greenhouse (one solid), and four cylinder wheels as separate solids of the same
    compound (as CAD assemblies export them): five solids in all."""
    from OCP.BRep import BRep_Builder
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Fuse
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2, gp_Dir, gp_Pnt
    from OCP.TopoDS import TopoDS_Compound

    p = {**CAR, **overrides}
    body = _fillet_all(_prism(p["body"], p["width"]), p["fillet"])
    cabin = _fillet_all(_prism(p["cabin"], p["cabin_width"]), p["fillet"])
    builder = BRep_Builder()
    compound = TopoDS_Compound()
    builder.MakeCompound(compound)
    builder.Add(compound, BRepAlgoAPI_Fuse(body, cabin).Shape())
    half_w = p["width"] / 2
    for x in (-p["wheel_x"], p["wheel_x"]):
        # each wheel stands 10 mm proud of its side and reaches w - 10 into the body
        for y0 in (-half_w - 10.0, half_w + 10.0 - p["wheel_w"]):
            axis = gp_Ax2(gp_Pnt(x, y0, p["wheel_r"]), gp_Dir(0.0, 1.0, 0.0))
            builder.Add(
                compound, BRepPrimAPI_MakeCylinder(axis, p["wheel_r"], p["wheel_w"]).Shape()
            )
    return compound


def step_bytes(shape: Any, unit: str = "MM") -> bytes:
    """``shape`` (in mm) written as STEP AP214 with lengths in ``unit`` (MM, M, INCH)."""
    from OCP.Interface import Interface_Static
    from OCP.STEPControl import STEPControl_AsIs, STEPControl_Writer

    _quiet()
    before = Interface_Static.CVal_s("write.step.unit")
    Interface_Static.SetCVal_s("write.step.unit", unit)
    try:
        writer = STEPControl_Writer()
        writer.Transfer(shape, STEPControl_AsIs)
        return _written(writer.Write, ".step")
    finally:  # a process-wide setting: leave it as found
        Interface_Static.SetCVal_s("write.step.unit", before)


def iges_bytes(shape: Any, unit: str = "MM") -> bytes:
    """``shape`` written as IGES 5.3 (trimmed surfaces, BRep mode 0)."""
    from OCP.IGESControl import IGESControl_Writer

    _quiet()
    writer = IGESControl_Writer(unit, 0)
    writer.AddShape(shape)
    writer.ComputeModel()
    return _written(writer.Write, ".igs")


def _written(write: Any, suffix: str) -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "model" + suffix)
        write(path)
        with open(path, "rb") as fh:
            return fh.read()
