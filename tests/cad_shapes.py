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
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2, gp_Dir, gp_Pnt
    from OCP.TopoDS import TopoDS_Compound

    p = {**CAR, **overrides}
    builder = BRep_Builder()
    compound = TopoDS_Compound()
    builder.MakeCompound(compound)
    builder.Add(compound, _body(p))
    half_w = p["width"] / 2
    for x in (-p["wheel_x"], p["wheel_x"]):
        # each wheel stands 10 mm proud of its side and reaches w - 10 into the body
        for y0 in (-half_w - 10.0, half_w + 10.0 - p["wheel_w"]):
            axis = gp_Ax2(gp_Pnt(x, y0, p["wheel_r"]), gp_Dir(0.0, 1.0, 0.0))
            builder.Add(
                compound, BRepPrimAPI_MakeCylinder(axis, p["wheel_r"], p["wheel_w"]).Shape()
            )
    return compound


#: the instance names of :func:`named_car_step`'s wheels, front left first; the last
#: instance has none (its product's name, ``wheel``, stands in)
WHEEL_INSTANCES = ("wheel-FL", "wheel-FR", "wheel-RL", None)


def _body(p: dict[str, Any]) -> Any:
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Fuse

    body = _fillet_all(_prism(p["body"], p["width"]), p["fillet"])
    cabin = _fillet_all(_prism(p["cabin"], p["cabin_width"]), p["fillet"])
    return BRepAlgoAPI_Fuse(body, cabin).Shape()


def _wheel_places(p: dict[str, Any]) -> list[tuple[float, float, float]]:
    """Where each wheel's axis starts, front left, front right, rear left, rear right:
    each wheel stands 10 mm proud of its side and reaches w - 10 into the body."""
    half_w = p["width"] / 2
    return [(x, y0, p["wheel_r"]) for x in (p["wheel_x"], -p["wheel_x"])
            for y0 in (-half_w - 10.0, half_w + 10.0 - p["wheel_w"])]


def named_car_step(unnamed_part: bool = False,
                   instances: tuple[str | None, ...] = WHEEL_INSTANCES) -> bytes:
    """:func:`car` as a STEP assembly with names, written by OCCT's XCAF writer
    (``STEPCAFControl_Writer``), as a CAD system exports one: the product
    ``body-in-white`` placed once, the product ``wheel`` (one cylinder) placed four
    times, the instances named ``instances`` (None: no name); with ``unnamed_part`` also a
    roof box whose product and instance have no name."""
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox, BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2, gp_Dir, gp_Pnt, gp_Trsf, gp_Vec
    from OCP.STEPCAFControl import STEPCAFControl_Writer
    from OCP.STEPControl import STEPControl_AsIs
    from OCP.TCollection import TCollection_ExtendedString as Text
    from OCP.TDataStd import TDataStd_Name
    from OCP.TDocStd import TDocStd_Document
    from OCP.TopLoc import TopLoc_Location
    from OCP.XCAFDoc import XCAFDoc_DocumentTool

    _quiet()
    p = dict(CAR)
    doc = TDocStd_Document(Text("XmlXCAF"))
    tool = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    assembly = tool.NewShape()
    TDataStd_Name.Set_s(assembly, Text("car"))
    body = tool.AddShape(_body(p), False)
    TDataStd_Name.Set_s(body, Text("body-in-white"))
    tool.AddComponent(assembly, body, TopLoc_Location())
    wheel = tool.AddShape(BRepPrimAPI_MakeCylinder(
        gp_Ax2(gp_Pnt(0.0, 0.0, 0.0), gp_Dir(0.0, 1.0, 0.0)), p["wheel_r"], p["wheel_w"]
    ).Shape(), False)
    TDataStd_Name.Set_s(wheel, Text("wheel"))
    for name, place in zip(instances, _wheel_places(p), strict=True):
        move = gp_Trsf()
        move.SetTranslation(gp_Vec(*place))
        instance = tool.AddComponent(assembly, wheel, TopLoc_Location(move))
        if name is not None:
            TDataStd_Name.Set_s(instance, Text(name))
    if unnamed_part:
        box_ = tool.AddShape(BRepPrimAPI_MakeBox(gp_Pnt(-600.0, -400.0, 1430.0),
                                                 1000.0, 800.0, 80.0).Shape(), False)
        tool.AddComponent(assembly, box_, TopLoc_Location())
    tool.UpdateAssemblies()
    writer = STEPCAFControl_Writer()
    writer.SetNameMode(True)
    writer.Transfer(doc, STEPControl_AsIs)
    return _written(writer.Write, ".step")


def named_car_iges() -> bytes:
    """:func:`named_car_step` read by OCCT's XCAF STEP reader and written by its XCAF
    IGES writer (a STEP assembly converted to IGES): one root group ``car`` of a group
    per instance, each named (406) by its instance's name, an unnamed one by its label
    entry (``=>[0:1:1:2]``). Through STEP, because an IGES of :func:`car`'s own shapes
    reads back with two side faces untrimmed (no edges: infinite planes), whose
    bounding box makes the tessellation fail (a reader problem, not a naming one)."""
    from OCP.IGESCAFControl import IGESCAFControl_Writer
    from OCP.STEPCAFControl import STEPCAFControl_Reader
    from OCP.TCollection import TCollection_ExtendedString as Text
    from OCP.TDocStd import TDocStd_Document

    _quiet()
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "car.step")
        with open(path, "wb") as fh:
            fh.write(named_car_step())
        reader = STEPCAFControl_Reader()
        reader.ReadFile(path)
    doc = TDocStd_Document(Text("XmlXCAF"))
    reader.Transfer(doc)
    writer = IGESCAFControl_Writer()
    writer.SetNameMode(True)
    writer.Transfer(doc)
    return _written(writer.Write, ".igs")


def named_iges(shapes: dict[str, Any]) -> bytes:
    """Each named shape a root entity of an IGES file (XCAF writer: names as 406)."""
    from OCP.IGESCAFControl import IGESCAFControl_Writer
    from OCP.TCollection import TCollection_ExtendedString as Text
    from OCP.TDataStd import TDataStd_Name
    from OCP.TDocStd import TDocStd_Document
    from OCP.XCAFDoc import XCAFDoc_DocumentTool

    _quiet()
    doc = TDocStd_Document(Text("XmlXCAF"))
    tool = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    for name, shape in shapes.items():
        TDataStd_Name.Set_s(tool.AddShape(shape, False), Text(name))
    writer = IGESCAFControl_Writer()
    writer.SetNameMode(True)
    writer.Transfer(doc)
    return _written(writer.Write, ".igs")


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


#: :func:`panels_and_wheels`: the box (mm), the wheels' radius and width
PANEL_BOX, WHEEL_R, WHEEL_W = (1000.0, 500.0, 400.0), 100.0, 50.0
#: :func:`labelled_iges` labels of the 144 entities of :func:`panels_and_wheels`
#: written by :func:`iges_bytes` (OCCT's face order: the box's x0, x1, y0, y1, z0, z1
#: panels, then the wheels' 12 faces): the two end panels one name property
#: ``end-panel``, the doors a label and subscript each, the floor and the roof one
#: name ``FLOOR`` (a label with subscript 0, and a name property), the wheels unnamed
#: on level 7
PANEL_LABELS: list[dict[str, Any] | None] = [
    {"name": "end-panel"}, {"name": "end-panel"},
    {"label": "DOOR", "subscript": 1}, {"label": "DOOR", "subscript": 2},
    {"label": "FLOOR", "subscript": 0}, {"name": "FLOOR"}, *[{"level": 7}] * 12]


def panels_and_wheels() -> Any:
    """One compound, as a flattened CAD export holds it: a 1000 x 500 x 400 box (six
    planar panels) and four wheels, cylinders of radius 100 and width 50 on axes along
    y that stick out of its sides."""
    from OCP.BRep import BRep_Builder
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2, gp_Dir, gp_Pnt
    from OCP.TopoDS import TopoDS_Compound

    builder, compound = BRep_Builder(), TopoDS_Compound()
    builder.MakeCompound(compound)
    builder.Add(compound, box(*PANEL_BOX))
    for x in (200.0, 800.0):
        for y in (-WHEEL_W, PANEL_BOX[1]):
            axis = gp_Ax2(gp_Pnt(x, y, 0.0), gp_Dir(0.0, 1.0, 0.0))
            builder.Add(compound, BRepPrimAPI_MakeCylinder(axis, WHEEL_R, WHEEL_W).Shape())
    return compound


def labelled_iges(data: bytes, entity_type: int, labels: list[dict[str, Any] | None]) -> bytes:
    """``data``, an IGES file, with its k-th entity of type ``entity_type`` labelled as
    ``labels[k]`` says (None: left alone), as CAD systems label what OCCT's writer
    leaves bare: ``level`` (Directory Entry field 5), ``label`` (field 18, 8 columns)
    and ``subscript`` (field 19), ``name`` (a Name property, type 406 form 15, added at
    the end and pointed to from the entity's second group of additional pointers).

    The fixed-column form of IGES 5.3 (section 2): 80-column records, the section
    letter in column 73; a Directory Entry is two records of ten 8-column fields; an
    entity's parameter data fills columns 1-64 of its Parameter records, its Directory
    Entry's sequence number in 65-72. The Parameter section is written anew (its line
    pointers, field 2, and line counts, field 14, follow) and the Terminate record
    counts the sections.
    """
    lines = [ln.ljust(80) for ln in data.decode("ascii").splitlines() if ln.strip()]
    section = {c: [ln for ln in lines if ln[72] == c] for c in "SGDPT"}
    d = section["D"]
    entries = [[list(d[i][:72]), list(d[i + 1][:72])] for i in range(0, len(d), 2)]
    params: dict[int, str] = {}
    for ln in section["P"]:
        de = int(ln[64:72])
        params[de] = params.get(de, "") + ln[:64].rstrip()

    def put(entry: list[list[str]], record: int, field: int, text: str) -> None:
        entry[record][8 * field:8 * field + 8] = list(text.rjust(8)[:8])

    of_type = [k for k, e in enumerate(entries) if int("".join(e[0][:8])) == entity_type]
    for k, label in zip(of_type, labels, strict=False):
        if not label:
            continue
        entry = entries[k]
        if "level" in label:
            put(entry, 0, 4, str(label["level"]))
        if "label" in label:
            put(entry, 1, 7, label["label"])
        if "subscript" in label:
            put(entry, 1, 8, str(label["subscript"]))
        if "name" in label:
            name_de = 2 * len(entries) + 1
            text = params[2 * k + 1]
            assert text.endswith(";") and text.count(",") < 40, "no extra pointers yet"
            params[2 * k + 1] = f"{text[:-1]},0,1,{name_de};"
            params[name_de] = f"406,1,{len(label['name'])}H{label['name']};"
            entries.append([list(f"{406:8d}{0:8d}" + f"{0:8d}" * 5 + "        00000000"),
                            list(f"{406:8d}{0:8d}{0:8d}{1:8d}{15:8d}" + " " * 24 + f"{0:8d}")])
    p_lines: list[str] = []
    for k, entry in enumerate(entries):
        chunks = _chunks(params[2 * k + 1], 64)
        put(entry, 0, 1, str(len(p_lines) + 1))
        put(entry, 1, 3, str(len(chunks)))
        p_lines += [f"{c:<64}{2 * k + 1:8d}P{len(p_lines) + i + 1:7d}"
                    for i, c in enumerate(chunks)]
    d_lines = [f"{''.join(r):<72}D{2 * k + i + 1:7d}"
               for k, e in enumerate(entries) for i, r in enumerate(e)]
    counts = (f"S{len(section['S']):7d}G{len(section['G']):7d}D{len(d_lines):7d}"
              f"P{len(p_lines):7d}")
    out = section["S"] + section["G"] + d_lines + p_lines + [f"{counts:<72}T{1:7d}"]
    return ("\n".join(ln[:80] for ln in out) + "\n").encode("ascii")


def _chunks(text: str, width: int) -> list[str]:
    """Free-format parameter data cut into records of at most ``width`` columns, at
    the delimiters (a number is never cut)."""
    out, line = [], ""
    for token in text.replace(",", ",\0").replace(";", ";\0").split("\0"):
        if line and len(line) + len(token) > width:
            out.append(line)
            line = ""
        line += token
    return [*out, line] if line else out
