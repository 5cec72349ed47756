"""STEP and IGES in: B-rep models tessellated with OpenCASCADE (``cadquery-ocp``).

What PLM systems exchange is not a mesh but a boundary representation: trimmed
surfaces bounded by curves. :func:`tessellate` turns one into a single connected
triangle mesh that goes on like any other upload (the fit, the line-up):

1. **Read** with OCCT's XCAF readers ``STEPCAFControl_Reader`` /
   ``IGESCAFControl_Reader`` (they want a file: the bytes go to a temporary one): the
   plain translators plus a document with the assembly tree and the names. OCCT
   converts lengths to millimetres (``xstep.cascade.unit``), whatever the file's unit;
   the report names both, and the fit's unit detection (:mod:`lineup.fit.frame`) sees
   a car in millimetres. The model is the document's parts (:func:`_parts`), each
   placed by its path through the assembly; each part names its triangles' body (the
   report's ``bodies``): its instance's name, else its product's, else its solid's
   number (:func:`named_faces`, :func:`solid_runs`). An IGES face below the roots is
   named by the nearest named entity it came from, else by its level
   (:func:`iges_bodies`).
2. **Sew** when some faces lie in no closed shell (IGES carries loose trimmed
   surfaces; a STEP surface model may too): ``BRepBuilderAPI_Sewing`` with a
   tolerance of :data:`SEW_RELATIVE_TOLERANCE` of the diagonal makes neighbouring
   faces share their edges, so that step 4 can join them.
3. **Mesh** with ``BRepMesh_IncrementalMesh`` under two tolerances:

   * chordal (linear deflection) ``d``: the largest distance between a triangle and
     the surface. Default :data:`DEFAULT_RELATIVE_TOLERANCE` x the bounding-box
     diagonal ``D`` (4.5 mm on a 4.5 m car): half the fit's own Chamfer budget
     (0.2 % of ``D``, issue 10), so the tessellation never decides a fit's verdict.
     A chord of length ``l`` on a circle of radius ``R`` has sagitta ``l^2 / (8 R)``,
     so ``d`` gives ``l = sqrt(8 R d)``: doubly curved faces get about ``1 / d``
     triangles, cylinders about ``1 / sqrt(d)``, planes a fixed number.
   * angular ``a`` (radians): the largest angle between the normals at the two ends
     of an edge. Default 0.5 rad (OCCT's own default), at least ``2 pi / a`` = 13
     segments round any circle however small: a 5 mm fillet stays round even where
     the chordal tolerance alone would cut it to a chamfer.

   Tolerances finer than :data:`MIN_RELATIVE_TOLERANCE` x ``D`` are refused
   (``cad-tolerance-too-fine``), and so is one that makes (or, by the probe, would
   make) more triangles than the file's :func:`triangle_budget` (the amplification
   bound: a 2 KB sphere cannot ask for 145k vertices); one finer than the default is
   first meshed 4 x coarser to estimate the count (:func:`_probe_estimate`: a request
   far over the cap is refused early, ``mesh-too-large``); and after meshing the
   triangles are counted against the caps *before* any array is built
   (``mesh-too-large``, 413).
4. **Gather** every face's triangulation with the face's ``TopLoc_Location``
   applied; a face whose orientation is ``REVERSED`` (or whose location mirrors)
   has its triangles' winding flipped, so the normals of a solid point outwards. The
   faces of one body name are gathered together (:func:`grouped_runs`).
5. **Merge** coincident vertices: OCCT triangulates each face on its own, and the
   faces on both sides of an edge (and the two sides of a periodic face's seam) carry
   copies of the edge's nodes at the same positions. Vertices closer than
   :data:`MERGE_RELATIVE_TOLERANCE` x ``D`` become one (a k-d tree's pairs, joined by
   connected components), in order of first appearance; triangles that collapse to a
   repeated vertex are dropped and counted.

Errors are :class:`~lineup.errors.MeshError` codes: ``cad-support-missing`` (415: the
``cad`` extra is not installed), ``cad-unreadable`` (not STEP / IGES, truncated,
OCCT could not read it), ``cad-empty`` (no shape or no face), ``cad-mesh-failed``
(no face could be triangulated, or OCCT raised), ``cad-tolerance-too-fine`` /
``invalid-cad-tolerance`` and ``mesh-too-large``. In the service the whole of it runs
in the memory-capped child of :func:`lineup.meshio.isolation.parse_isolated`: a crash or a
runaway in OCCT ends that child, never the API.

References
----------
OCCT 7.8 user guide, "Mesh" (BRepMesh: linear and angular deflection) and "STEP
translator" / "IGES translator" (unit conversion, shape healing).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import numpy as np

from .errors import MeshError, MeshTooLargeError

_log = logging.getLogger(__name__)

#: File extensions read as CAD, and the format each names.
CAD_EXTENSIONS: dict[str, str] = {"step": "step", "stp": "step", "iges": "iges", "igs": "iges"}
#: Default chordal tolerance, a fraction of the bounding-box diagonal.
DEFAULT_RELATIVE_TOLERANCE = 1e-3
#: Default angular tolerance in radians (OCCT's BRepMesh default).
DEFAULT_ANGULAR_TOLERANCE = 0.5
#: Finer chordal tolerances are refused: on a doubly curved body the triangle count
#: grows as 1 / d, and 1e-5 D already means millions of triangles for a car.
MIN_RELATIVE_TOLERANCE = 1e-5
#: Coarsest chordal tolerance accepted (a tenth of the model's size).
MAX_RELATIVE_TOLERANCE = 0.1
#: Angular tolerances accepted, radians: 0.02 rad is 314 segments round a circle;
#: beyond pi / 2 a circle could become a line.
ANGULAR_RANGE = (0.02, math.pi / 2)
#: Sewing tolerance, a fraction of the diagonal (45 um on a 4.5 m car).
SEW_RELATIVE_TOLERANCE = 1e-5
#: Vertices closer than this fraction of the diagonal are one vertex.
MERGE_RELATIVE_TOLERANCE = 1e-9

#: A STEP file (ISO 10303-21) begins with this; an IGES file has 80-column records
#: with the section letter in column 73 ('S' first).
STEP_MAGIC = b"ISO-10303-21;"
_STEP_TRAILER = b"END-ISO-10303-21;"


@dataclass(frozen=True)
class CadParams:
    """Tessellation tolerances.

    Attributes
    ----------
    tolerance
        Chordal tolerance (linear deflection) in the output unit, millimetres; ``None``:
        ``relative_tolerance`` x the bounding-box diagonal.
    relative_tolerance
        Chordal tolerance as a fraction of the diagonal, used when ``tolerance`` is None.
    angular_tolerance
        Angular deflection in radians.
    """

    tolerance: float | None = None
    relative_tolerance: float = DEFAULT_RELATIVE_TOLERANCE
    angular_tolerance: float = DEFAULT_ANGULAR_TOLERANCE

    def __post_init__(self) -> None:
        if self.tolerance is not None and not (
            math.isfinite(self.tolerance) and self.tolerance > 0
        ):
            raise MeshError(
                f"the CAD chordal tolerance must be a positive length in mm, got {self.tolerance}",
                code="invalid-cad-tolerance",
            )
        lo, hi = MIN_RELATIVE_TOLERANCE, MAX_RELATIVE_TOLERANCE
        if not (math.isfinite(self.relative_tolerance) and lo <= self.relative_tolerance <= hi):
            raise MeshError(
                f"the relative CAD tolerance must be in [{lo:g}, {hi:g}] of the "
                f"bounding-box diagonal, got {self.relative_tolerance}",
                code="invalid-cad-tolerance",
            )
        a_lo, a_hi = ANGULAR_RANGE
        if not (math.isfinite(self.angular_tolerance) and a_lo <= self.angular_tolerance <= a_hi):
            raise MeshError(
                f"the CAD angular tolerance must be in [{a_lo:g}, {a_hi:.4f}] "
                f"radians, got {self.angular_tolerance}",
                code="invalid-cad-tolerance",
            )


DEFAULT_CAD = CadParams()


# --------------------------------------------------------------------------- sniffing


def sniff_cad(data: bytes) -> str | None:
    """``"step"`` or ``"iges"`` when the bytes look like one, else None (no OCCT needed).

    STEP: the ``ISO-10303-21;`` header (after an optional UTF-8 BOM and white space).
    IGES: the first record is 72 columns of text, ``S`` in column 73 and a sequence
    number in 74-80 (the Start section of the fixed 80-column ASCII form).
    """
    head = data[:4096]
    if head.startswith(b"\xef\xbb\xbf"):
        head = head[3:]
    if head.lstrip().startswith(STEP_MAGIC):
        return "step"
    first = head.split(b"\n", 1)[0].rstrip(b"\r")
    if len(first) >= 80 and first[72:73] == b"S" and first[73:80].strip().isdigit():
        return "iges"
    return None


def cad_format(data: bytes, declared: str) -> str:
    """The CAD format of ``data``: its content wins over the declared one (a STEP named
    .igs is read as STEP); neither STEP nor IGES content -> ``cad-unreadable``."""
    found = sniff_cad(data)
    if found is not None:
        return found
    if not data:
        raise MeshError("the file is empty", code="cad-unreadable")
    fmt = CAD_EXTENSIONS.get(declared, declared)
    what = (
        "begin with ISO-10303-21;"
        if fmt == "step"
        else "have 80-column records with 'S' in column 73"
    )
    raise MeshError(f"not a {fmt.upper()} file: it does not {what}", code="cad-unreadable")


def _check_complete(data: bytes, fmt: str) -> None:
    """A truncated file is refused before OCCT reads half of it."""
    tail = data[-4096:]
    if fmt == "step" and _STEP_TRAILER not in tail:
        raise MeshError(
            "truncated STEP file: no END-ISO-10303-21; at the end", code="cad-unreadable"
        )
    if fmt == "iges":
        lines = [ln.rstrip(b"\r") for ln in tail.splitlines() if ln.strip()]
        if not lines or len(lines[-1]) < 73 or lines[-1][72:73] != b"T":
            raise MeshError(
                "truncated IGES file: no Terminate ('T') record at the end", code="cad-unreadable"
            )


# --------------------------------------------------------------------------- OCCT


class CadSupportMissingError(MeshError):
    """STEP / IGES without the ``cad`` extra: the server cannot take this media type."""

    code = "cad-support-missing"
    status = 415


def _occt() -> Any:
    """The ``OCP`` package, or ``cad-support-missing`` (415) naming the extra."""
    try:
        import OCP  # lazy: OCCT is an optional extra (and ~1 s to import)
    except ImportError:
        raise CadSupportMissingError(
            "this installation cannot read STEP or IGES: install the 'cad' extra "
            "(pip install 'lineup[cad]', which brings cadquery-ocp)"
        ) from None
    return OCP


#: every OCCT module the tessellation imports (:func:`preload`)
_OCCT_MODULES = (
    "BRep", "BRepAdaptor", "BRepBndLib", "BRepBuilderAPI", "BRepMesh", "BRepTools", "Bnd",
    "GeomAbs", "IFSelect", "IGESCAFControl", "IGESControl", "IGESData", "IGESToBRep",
    "Interface", "Message",
    "STEPCAFControl", "STEPControl", "TCollection", "TDF", "TDataStd", "TDocStd", "TopAbs",
    "TopExp", "TopLoc", "TopoDS", "XCAFDoc", "collections",
)


def preload() -> None:
    """Import OCCT's modules now, if the extra is installed (a no-op otherwise).

    The memory-capped child of :mod:`lineup.meshio` calls it *before* it caps its
    address space: mapping OCCT's ~40 shared libraries is a fixed cost of the reader,
    not of the file, and an import that failed under the cap would read as
    ``cad-support-missing``.
    """
    import importlib

    with contextlib.suppress(ImportError):
        for name in _OCCT_MODULES:
            importlib.import_module(f"OCP.{name}")


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """OCCT's translators print to the C++ ``cout``; a CLI's stdout (a JSON report) and
    the isolated child's stdout (its pickled result) must not get it."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no fd 1 (embedded interpreters): nothing to protect
        yield
        return
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


@contextlib.contextmanager
def _occt_failures(fmt: str) -> Iterator[None]:
    """OCCT's own exceptions (``Standard_Failure`` and kin, surfaced by pybind11) are a
    property of the model, not our fault: ``cad-mesh-failed``, 422, never a 500."""
    try:
        yield
    except (MeshError, MemoryError):
        raise
    except Exception as exc:
        _log.info("OCCT failed on a %s model: %s: %s", fmt, type(exc).__name__, str(exc)[:300])
        raise MeshError(
            f"OpenCASCADE failed on this {fmt.upper()} model ({type(exc).__name__}): check "
            "that it opens in a CAD tool and re-export it",
            code="cad-mesh-failed",
        ) from exc


def _quiet_messenger() -> None:
    from OCP.Message import Message, Message_Gravity

    for printer in Message.DefaultMessenger_s().Printers():
        printer.SetTraceLevel(Message_Gravity.Message_Fail)


def _read_shape(data: bytes, fmt: str
                ) -> tuple[Any, str | None, list[tuple[Any, str | None]], IgesBodies | None]:
    """The file's shape (one compound of its parts), its length unit's name, its
    parts: ``(placed shape, name or None)`` in the compound's order (:func:`_parts`),
    and for IGES the bodies its entities name below the roots (:func:`iges_bodies`)."""
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.Interface import Interface_Static
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDocStd import TDocStd_Document

    # OCCT's unit of the transferred shape is a process-wide setting: millimetres here,
    # whatever else in this process (a STEP writer) set it to
    Interface_Static.SetCVal_s("xstep.cascade.unit", "MM")
    # the XCAF readers (the plain translators plus the document: product and instance
    # names, the assembly tree); their translator is the plain one (units, roots)
    with tempfile.TemporaryDirectory(prefix="lineup-cad-") as tmp:
        path = os.path.join(tmp, "model." + ("step" if fmt == "step" else "igs"))
        with open(path, "wb") as fh:
            fh.write(data)
        if fmt == "step":
            from OCP.STEPCAFControl import STEPCAFControl_Reader

            caf = STEPCAFControl_Reader()
            status = caf.ReadFile(path)
            reader = caf.ChangeReader()
        else:
            from OCP.IGESCAFControl import IGESCAFControl_Reader

            caf = reader = IGESCAFControl_Reader()
            status = caf.ReadFile(path)
    if status != IFSelect_RetDone:
        raise MeshError(
            f"OpenCASCADE could not read this {fmt.upper()} file "
            f"({str(status).rsplit('_', 1)[-1]}): it is malformed",
            code="cad-unreadable",
        )
    if reader.NbRootsForTransfer() == 0:
        raise MeshError(f"the {fmt.upper()} file holds no shape", code="cad-empty")
    doc = TDocStd_Document(TCollection_ExtendedString("XmlXCAF"))
    caf.SetNameMode(True)
    caf.Transfer(doc)
    parts = _parts(doc)
    if not parts:
        raise MeshError(f"no shape of the {fmt.upper()} file could be translated", code="cad-empty")
    return _compound(parts), _file_unit(reader, fmt), parts, _bodies_below(reader, fmt, parts)


def _bodies_below(reader: Any, fmt: str, parts: list[tuple[Any, str | None]]
                  ) -> IgesBodies | None:
    """:func:`iges_bodies` for an IGES file, None for STEP, and None where OCCT fails
    on the look-up: the names are the report's, no reason to refuse a model that
    translated."""
    if fmt != "iges":
        return None
    try:
        return iges_bodies(reader, parts)
    except Exception as exc:  # OCCT's Standard_Failure and kin, surfaced by pybind11
        _log.info("IGES body names unavailable: %s: %s", type(exc).__name__, str(exc)[:300])
        return None


def _file_unit(reader: Any, fmt: str) -> str | None:
    """The name of the file's length unit (lower case), None where OCCT cannot say."""
    try:
        if fmt == "step":
            from OCP.collections import Sequence_TCollection_AsciiString as Names

            lengths, angles, solid = Names(), Names(), Names()
            reader.FileUnits(lengths, angles, solid)
            names = sorted({lengths.Value(i).ToCString() for i in range(1, lengths.Length() + 1)})
            unit = ", ".join(names) or None
        else:
            unit = reader.IGESModel().GlobalSection().UnitName().ToCString() or None
    except Exception:  # a unit we cannot name is no reason to refuse the model
        unit = None
    return unit.lower() if unit else None


#: Names OCCT makes up where a file gives none: an instance's label entry
#: (``=>[0:1:1:2]``), the products of a plain ``STEPControl_Writer`` (``Open CASCADE
#: STEP translator 8.0 1.2``) and of an unnamed XCAF label (its shape type, ``SOLID``).
#: They name nothing: such a part is numbered.
_MADE_UP_NAMES = ("=>[", "Open CASCADE STEP translator")
_SHAPE_TYPE_NAMES = frozenset({"COMPOUND", "COMPSOLID", "SOLID", "SHELL", "FACE"})


def _label_name(label: Any, instance: bool = False) -> str | None:
    """The ``TDataStd_Name`` of an XCAF label, None where it has none or a made-up one;
    for an ``instance`` also a bare number (an unnamed NEXT_ASSEMBLY_USAGE_OCCURRENCE is
    read as its id, ``'1'``, ``'2'``: a count, not a name)."""
    from OCP.TDataStd import TDataStd_Name

    attr = TDataStd_Name()
    if not label.FindAttribute(TDataStd_Name.GetID_s(), attr):
        return None
    name = attr.Get().ToExtString().strip()
    if not name or name.startswith(_MADE_UP_NAMES) or name in _SHAPE_TYPE_NAMES or (
            instance and name.isdigit()):
        return None
    return name


def _parts(doc: Any) -> list[tuple[Any, str | None]]:
    """Every part of an XCAF document, ``(shape placed in the model, name)``, depth
    first through the assembly tree in the file's order. A part's name is the name of
    the instance that places it (STEP's NEXT_ASSEMBLY_USAGE_OCCURRENCE: "wheel-FL"),
    else its product's ("wheel"), else None; a name used twice gets `` (2)``, ...
    (four instances of one unnamed-instance wheel: ``wheel``, ``wheel (2)``, ...)."""
    from OCP.collections import Sequence_TDF_Label as Labels
    from OCP.TDF import TDF_Label
    from OCP.TopLoc import TopLoc_Location
    from OCP.XCAFDoc import XCAFDoc_DocumentTool
    from OCP.XCAFDoc import XCAFDoc_ShapeTool as Tool

    out: list[tuple[Any, str | None]] = []

    def walk(label: Any, place: Any, instance: str | None, depth: int) -> None:
        if Tool.IsAssembly_s(label) and depth < 64:  # depth: a cyclic file ends here
            comps = Labels()
            Tool.GetComponents_s(label, comps, False)
            for i in range(1, comps.Length() + 1):
                comp, ref = comps.Value(i), TDF_Label()
                if Tool.GetReferredShape_s(comp, ref):
                    walk(ref, place.Multiplied(Tool.GetLocation_s(comp)),
                         _label_name(comp, instance=True), depth + 1)
            return
        shape = Tool.GetShape_s(label)
        if not shape.IsNull():
            out.append((shape.Moved(place), instance or _label_name(label)))

    free = Labels()
    XCAFDoc_DocumentTool.ShapeTool_s(doc.Main()).GetFreeShapes(free)
    for i in range(1, free.Length() + 1):
        walk(free.Value(i), TopLoc_Location(), None, 0)
    seen: dict[str, int] = {}
    named = []
    for shape, name in out:
        if name is not None:
            seen[name] = seen.get(name, 0) + 1
            name = name if seen[name] == 1 else f"{name} ({seen[name]})"
        named.append((shape, name))
    return named


class IgesBodies(NamedTuple):
    """The bodies an IGES file names below its roots (:func:`iges_bodies`), each a list
    of ``(body name, B-rep faces of the model)`` in the file's order.

    Attributes
    ----------
    names
        Faces whose nearest named entity is not a part of the document (a trimmed
        surface, a face, a shell, an MSBO, a subfigure, a group below a root, or a
        root that is a single face): grouped by that entity's name.
    levels
        Every face the entities reach, grouped by the level of its nearest entity on a
        level other than 0 (``level 7``; ``level 0`` for the rest); empty where no
        entity of the file is on another level than 0.
    """

    names: list[tuple[str, list[Any]]]
    levels: list[tuple[str, list[Any]]]


def _entity_name(ent: Any) -> str | None:
    """An IGES entity's name: its name property (406 form 15) if it has one, else its
    Directory Entry label (field 18) with its subscript (field 19) as ``label(n)``
    (OCCT's ``NameValue``, less a subscript of 0: the field's default, which OCCT's own
    writer fills in); None for none, or for one that is not text."""
    from OCP.IGESData import IGESData_NameEntity

    try:
        if ent.NbTypedProperties(IGESData_NameEntity.get_type_descriptor_s()) > 0:
            value = ent.NameValue()
            return _real_name(value.ToCString().strip()) if value is not None else None
        if not ent.HasShortLabel():
            return None
        label, sub = ent.ShortLabel().ToCString().strip(), ent.SubScriptNumber()
    except (UnicodeDecodeError, ValueError):  # Latin-1 bytes OCP cannot decode
        return None
    return _real_name(f"{label}({sub})" if label and sub > 0 else label)


def _real_name(name: str | None) -> str | None:
    """``name``, or None where it is empty or one OCCT makes up (:data:`_MADE_UP_NAMES`:
    OCCT's XCAF IGES writer labels an unnamed instance's group by its label entry,
    ``=>[0:1:1:2]``; :data:`_SHAPE_TYPE_NAMES`)."""
    if not name or name.startswith(_MADE_UP_NAMES) or name in _SHAPE_TYPE_NAMES:
        return None
    return name


def _iges_entities(reader: Any, parts: list[tuple[Any, str | None]]
                   ) -> list[tuple[str | None, int, bool, list[Any]]]:
    """Every IGES entity the transfer made faces from, in the file's order (by its
    Directory Entry): ``(name, level, names a part, faces of its result)``.

    ``names a part``: a root entity, or one whose result is the shape of a part of
    the document (a located subfigure the XCAF reader made a component of), unless
    its result is a single face: such an entity's name is the part's (:func:`_parts`
    numbers its repeats), not an entity body's.
    """
    from OCP.collections import IndexedMap_TopoDS_Shape_TopTools_ShapeMapHasher as ShapeMap
    from OCP.IGESData import IGESData_DefList, IGESData_IGESEntity
    from OCP.IGESToBRep import IGESToBRep_CurveAndSurface
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopLoc import TopLoc_Location

    process = reader.WS().TransferReader().TransientProcess()
    model = reader.IGESModel()
    # the binders' shapes through an accessor typed IGESData_IGESEntity: OCP hands a
    # null handle to arguments typed Standard_Transient (TransientProcess.Find,
    # InterfaceModel.Number, XSControl_Utils.BinderShape find nothing), and the
    # TransferBRep helpers are not wrapped
    results = IGESToBRep_CurveAndSurface()
    results.SetTransferProcess(process)
    roots = {model.DNum(process.Root(j)) for j in range(1, process.NbRoots() + 1)}
    part_shapes = ShapeMap()
    for shape, _ in parts:
        part_shapes.Add(shape.Located(TopLoc_Location()))
    found = []
    for k in range(1, process.NbMapped() + 1):
        ent = process.Mapped(k)
        if not isinstance(ent, IGESData_IGESEntity) or not results.HasShapeResult(ent):
            continue
        shape = results.GetShapeResult(ent)
        faces = [] if shape.IsNull() else _shapes(shape, TopAbs_FACE)
        if not faces:
            continue  # curves, points, the surfaces below a trimmed surface's face
        number = model.DNum(ent)
        part = (number in roots or part_shapes.Contains(shape.Located(TopLoc_Location()))
                ) and shape.ShapeType() != TopAbs_FACE
        level = ent.Level() if ent.DefLevel() == IGESData_DefList.IGESData_DefOne else 0
        found.append((number, _entity_name(ent), level, part, faces))
    found.sort(key=lambda e: e[0])
    return [e[1:] for e in found]


def iges_bodies(reader: Any, parts: list[tuple[Any, str | None]]) -> IgesBodies:
    """The bodies of an IGES file below its roots: each face of the model (``parts``,
    :func:`_parts`) named by the nearest named entity it came from, and its level.

    OCCT's transfer keeps every entity's result (``Transfer_TransientProcess``): a
    trimmed surface (144) or face (510) gives a face, a shell (514), an MSBO (186), a
    group (402) or a subfigure (308 / 408) the compound of its members' faces. An
    entity *holds* a face when its result has the face's ``TShape``: the placement
    may differ, because the reader moves a result by its entity's transformation
    matrix (124) after it records it. A face's *nearest* holder is the one with the
    fewest faces, then the one holding it in the same placement (of four instances of
    one wheel, the one that places this wheel), then the first in the file. Its name
    (:func:`_entity_name`) comes from its nearest named holder, unless that holder
    names a part (:func:`_iges_entities`: the roots keep today's names); its level
    from its nearest holder on a level other than 0.
    """
    from OCP.collections import IndexedMap_TopoDS_Shape_TopTools_ShapeMapHasher as ShapeMap
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopLoc import TopLoc_Location

    entities = _iges_entities(reader, parts)
    bare, holders = ShapeMap(), []  # a TShape's index -> (size, entity, its face)
    for j, (_, _, _, faces) in enumerate(entities):
        for face in faces:
            k = bare.Add(face.Located(TopLoc_Location()))
            if k > len(holders):
                holders.append([])
            holders[k - 1].append((len(faces), j, face))
    names: dict[str, tuple[int, list[Any]]] = {}
    levels: dict[int, tuple[int, list[Any]]] = {}
    for shape, _ in parts:
        for face in _shapes(shape, TopAbs_FACE):
            k = bare.FindIndex(face.Located(TopLoc_Location()))
            if not k:
                continue  # no entity's result holds it
            near = sorted(holders[k - 1], key=lambda h: (h[0], not h[2].IsSame(face), h[1]))
            named = next((h[1] for h in near if entities[h[1]][0] is not None), None)
            if named is not None and not entities[named][2]:
                names.setdefault(entities[named][0], (named, []))[1].append(face)
            level = next((entities[h[1]][1] for h in near if entities[h[1]][1]), 0)
            levels.setdefault(level, (near[0][1], []))[1].append(face)
    by_file = sorted(names.items(), key=lambda item: item[1][0])
    by_level = sorted(levels.items(), key=lambda item: item[1][0]) if any(levels) else []
    return IgesBodies([(name, faces) for name, (_, faces) in by_file],
                      [(f"level {n}", faces) for n, (_, faces) in by_level])


def _compound(parts: list[tuple[Any, str | None]]) -> Any:
    """The parts as one shape (the part itself where there is one)."""
    from OCP.BRep import BRep_Builder
    from OCP.TopoDS import TopoDS_Compound

    if len(parts) == 1:
        return parts[0][0]
    builder = BRep_Builder()
    compound = TopoDS_Compound()
    builder.MakeCompound(compound)
    for shape, _ in parts:
        builder.Add(compound, shape)
    return compound


def _shapes(shape: Any, kind: Any) -> list[Any]:
    """The distinct sub-shapes of ``shape`` of type ``kind``."""
    from OCP.collections import IndexedMap_TopoDS_Shape_TopTools_ShapeMapHasher as ShapeMap
    from OCP.TopExp import TopExp

    found = ShapeMap()
    TopExp.MapShapes_s(shape, kind, found)
    return [found.FindKey(i) for i in range(1, found.Extent() + 1)]


def _diagonal(shape: Any) -> float:
    """The bounding-box diagonal of the faces that have a boundary.

    A face with no edges is its whole surface -- an IGES trimmed surface whose
    trimming curves did not read back leaves an infinite plane --, whose box (~1e100)
    would set every tolerance derived from the diagonal and make every face fail to
    mesh; such a face cannot be meshed anyway (it is counted in the report's
    ``untriangulated_faces``), so it is left out of the extent.
    """
    from OCP.Bnd import Bnd_Box
    from OCP.BRepBndLib import BRepBndLib
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE

    box = Bnd_Box()
    for face in _shapes(shape, TopAbs_FACE):
        if _shapes(face, TopAbs_EDGE):  # geometry only: no triangulation exists yet
            BRepBndLib.Add_s(face, box, False)
    if box.IsVoid():
        return 0.0
    lo, hi = np.array(box.CornerMin().Coord()), np.array(box.CornerMax().Coord())
    return float(np.linalg.norm(hi - lo))


def unbounded_faces(shape: Any) -> int:
    """Faces with no edges: surfaces whose boundary did not read back (see
    :func:`_diagonal`); they give no triangles (the sewing drops them), so the mesh has
    a hole where each was, and the report says how many (``unbounded_faces``)."""
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE

    return sum(1 for face in _shapes(shape, TopAbs_FACE) if not _shapes(face, TopAbs_EDGE))


def _needs_sewing(shape: Any) -> bool:
    """Some face lies outside every closed shell (loose IGES surfaces, open shells)."""
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_FACE, TopAbs_SHELL

    closed: set[int] = set()
    for shell in _shapes(shape, TopAbs_SHELL):
        if BRep_Tool.IsClosed_s(shell):
            closed.update(hash(f) for f in _shapes(shell, TopAbs_FACE))
    return any(hash(f) not in closed for f in _shapes(shape, TopAbs_FACE))


def _sew(shape: Any, tolerance: float) -> tuple[Any, Any]:
    """The sewn shape, and the sewing (its ``Modified`` follows a face into it), or
    None where the sewing gave nothing and ``shape`` goes on as it was."""
    from OCP.BRepBuilderAPI import BRepBuilderAPI_Sewing

    sewing = BRepBuilderAPI_Sewing(tolerance)
    sewing.Add(shape)
    sewing.Perform()
    sewn = sewing.SewedShape()
    return (shape, None) if sewn.IsNull() else (sewn, sewing)


def _face_triangulations(shape: Any) -> tuple[list[tuple[Any, Any, bool]], int]:
    """``(triangulation, location transform, flip)`` per face occurrence, and how many
    faces have no triangulation."""
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_FACE, TopAbs_REVERSED
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS

    out: list[tuple[Any, Any, bool]] = []
    missing = 0
    explorer = TopExp_Explorer(shape, TopAbs_FACE)
    while explorer.More():
        face = TopoDS.Face(explorer.Current())
        loc = TopLoc_Location()
        tri = BRep_Tool.Triangulation_s(face, loc)
        if tri is None or tri.NbTriangles() == 0:
            missing += 1
        else:
            trsf = loc.Transformation()
            # a mirroring placement turns the winding as a reversed face does
            flip = (face.Orientation() == TopAbs_REVERSED) != trsf.IsNegative()
            out.append((tri, trsf, flip))
        explorer.Next()
    return out, missing


def _arrays(faces: list[tuple[Any, Any, bool]]) -> tuple[np.ndarray, np.ndarray]:
    """Every face's nodes (placed) and triangles (0-based, offset, winding fixed)."""
    points: list[np.ndarray] = []
    tris: list[np.ndarray] = []
    offset = 0
    for tri, trsf, flip in faces:
        n, m = tri.NbNodes(), tri.NbTriangles()
        p = np.array([tri.Node(i).Coord() for i in range(1, n + 1)], dtype=np.float64)
        if trsf.Form().name != "gp_Identity":
            rot = np.array([[trsf.Value(r, c) for c in (1, 2, 3)] for r in (1, 2, 3)])
            move = np.array([trsf.Value(r, 4) for r in (1, 2, 3)])
            p = p @ rot.T + move
        t = np.array([tri.Triangle(i).Get() for i in range(1, m + 1)], dtype=np.int64) - 1
        if flip:
            t = t[:, [0, 2, 1]]
        points.append(p)
        tris.append(t + offset)
        offset += n
    return np.concatenate(points), np.concatenate(tris)


#: Chordal tolerances finer than this fraction of the diagonal are first meshed
#: :data:`PROBE_RATIO` x coarser to estimate the count (the default never is).
PROBE_BELOW_RELATIVE = DEFAULT_RELATIVE_TOLERANCE
PROBE_RATIO = 4.0


def _probe_estimate(
    shape: Any, deflection: float, diag: float, angular: float
) -> tuple[float, float] | None:
    """``(estimated triangles, ratio)`` at ``deflection`` from a mesh ``ratio`` x coarser,
    or None when ``deflection`` is not fine enough to need one.

    Per face, by the sagitta law ``l = sqrt(8 R d)``: singly curved faces (cylinder,
    cone, extrusion) grow as ``(d0 / d)^(1/2)``, doubly curved ones as ``d0 / d``;
    planes are counted as fixed (their curved boundaries still refine them, so this
    errs low there, never high). Each face's estimate is at most ``ratio`` x its probe count,
    and a finer mesh has at least the probe's triangles, so ``estimate > ratio x cap``
    proves the real count is over the cap: the refusal is never wrong, and a request
    far over the cap is refused at a quarter of its meshing time or less.
    """
    if deflection >= PROBE_BELOW_RELATIVE * diag:
        return None
    from OCP.BRep import BRep_Tool
    from OCP.BRepAdaptor import BRepAdaptor_Surface
    from OCP.BRepMesh import BRepMesh_IncrementalMesh
    from OCP.BRepTools import BRepTools
    from OCP.GeomAbs import GeomAbs_SurfaceType as S
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS

    coarse = min(PROBE_RATIO * deflection, PROBE_BELOW_RELATIVE * diag)
    ratio = coarse / deflection
    BRepMesh_IncrementalMesh(shape, coarse, False, angular, False)
    power = {
        S.GeomAbs_Plane: 0.0,
        S.GeomAbs_Cylinder: 0.5,
        S.GeomAbs_Cone: 0.5,
        S.GeomAbs_SurfaceOfExtrusion: 0.5,
    }
    total = 0.0
    explorer = TopExp_Explorer(shape, TopAbs_FACE)
    while explorer.More():
        face = TopoDS.Face(explorer.Current())
        tri = BRep_Tool.Triangulation_s(face, TopLoc_Location())
        if tri is not None:
            p = power.get(BRepAdaptor_Surface(face).GetType(), 1.0)
            total += tri.NbTriangles() * ratio**p
        explorer.Next()
    BRepTools.Clean_s(shape)  # the real mesh starts from scratch
    return total, ratio


def merge_vertices(
    points: np.ndarray, triangles: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray, int]:
    """Join points closer than ``radius`` (transitively); keep first-appearance order.

    Returns the merged vertices, the re-indexed triangles without the ones that
    collapsed onto a repeated vertex, and how many were dropped.
    """
    vertices, faces, keep = merge_with_mask(points, triangles, radius)
    return vertices, faces, int((~keep).sum())


def merge_with_mask(
    points: np.ndarray, triangles: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`merge_vertices` with the mask of the triangles kept (for the bodies)."""
    import scipy.sparse as sp  # lazy: only CAD input merges
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(points)
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    n_comp, labels = connected_components(graph, directed=False)
    first = np.full(n_comp, n, dtype=np.int64)
    np.minimum.at(first, labels, np.arange(n))
    order = np.argsort(first, kind="stable")  # components by their first point
    new_id = np.empty(n_comp, dtype=np.int64)
    new_id[order] = np.arange(n_comp)
    vertices = points[first[order]]
    faces = new_id[labels][triangles]
    keep = (
        (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    )
    return vertices, faces[keep], keep


def named_faces(parts: list[tuple[Any, str | None]], sewing: Any = None,
                below: IgesBodies | None = None) -> list[tuple[str, list[Any]]]:
    """``(body name, B-rep faces)`` of every named part (:func:`_parts`), in order: a
    part of one solid (or none) is one body of its name, a part of several solids one
    body per solid (``name/solid j``), its faces in no solid a body of its name. After
    a sewing the faces are followed into the sewn shape (``ModifiedSubShape``).

    An IGES file's bodies below its roots (``below``, :func:`iges_bodies`) come first
    (:func:`solid_runs` gives a face to the first body that holds it): the entity
    names, then the levels and the parts -- the levels before the parts where fewer
    than two part names split the model (a flattened file of one named root), after
    them where the roots name the bodies."""
    from OCP.TopAbs import TopAbs_FACE, TopAbs_SOLID

    def placed(face: Any) -> Any:
        if sewing is not None and sewing.IsModifiedSubShape(face):
            return sewing.ModifiedSubShape(face)
        return face

    out: list[tuple[str, list[Any]]] = []
    for shape, name in parts:
        if name is None:
            continue  # numbered by its solid (solid_runs)
        solids = _shapes(shape, TopAbs_SOLID)
        pieces = [(name if len(solids) == 1 else f"{name}/solid {j}", solid)
                  for j, solid in enumerate(solids, 1)]
        for body, piece in [*pieces, (name, shape)]:  # the last: faces in no solid
            out.append((body, [placed(f) for f in _shapes(piece, TopAbs_FACE)]))
    if below is None:
        return out
    names = [(body, [placed(f) for f in faces]) for body, faces in below.names]
    levels = [(body, [placed(f) for f in faces]) for body, faces in below.levels]
    split = len({name for _, name in parts if name is not None}) > 1
    return names + (out + levels if split else levels + out)


def solid_runs(shape: Any, named: list[tuple[str, list[Any]]] | None = None
               ) -> list[tuple[str, int]] | None:
    """``(body name, triangulated B-rep faces)`` runs in the order
    :func:`_face_triangulations` visits the faces: each face's named body (``named``,
    :func:`named_faces`: the first that holds it), else its solid (``solid k``, in the
    order the solids are found), else ``faces in no solid``; None for one body."""
    from OCP.BRep import BRep_Tool
    from OCP.collections import IndexedMap_TopoDS_Shape_TopTools_ShapeMapHasher as ShapeMap
    from OCP.TopAbs import TopAbs_FACE, TopAbs_SOLID
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS

    # one map of every face to its body's index (native look-ups: a car of thousands
    # of parts and 100k faces must not loop over its parts per face)
    owner_of, owners, bodies = ShapeMap(), [], []
    for name, faces in named or []:
        bodies.append(name)
        for face in faces:
            if owner_of.Add(face) > len(owners):
                owners.append(len(bodies) - 1)
    for k, solid in enumerate(_shapes(shape, TopAbs_SOLID), 1):
        bodies.append(f"solid {k}")
        for face in _shapes(solid, TopAbs_FACE):
            if owner_of.Add(face) > len(owners):
                owners.append(len(bodies) - 1)
    runs: list[tuple[str, int]] = []
    explorer = TopExp_Explorer(shape, TopAbs_FACE)
    while explorer.More():
        face = TopoDS.Face(explorer.Current())
        explorer.Next()
        tri = BRep_Tool.Triangulation_s(face, TopLoc_Location())
        if tri is None or tri.NbTriangles() == 0:
            continue  # as _face_triangulations: no triangles, no entry
        k = owner_of.FindIndex(face)
        name = bodies[owners[k - 1]] if k else "faces in no solid"
        if runs and runs[-1][0] == name:
            runs[-1] = (name, runs[-1][1] + 1)
        else:
            runs.append((name, 1))
    return runs if len(runs) > 1 else None


def grouped_runs(runs: list[tuple[str, int]] | None, faces: list[tuple[Any, Any, bool]]
                 ) -> tuple[list[tuple[str, int]] | None, list[tuple[Any, Any, bool]]]:
    """One run per body name: where a name's faces lie apart (an IGES file lists a
    panel's trimmed surfaces among others'), the triangulated faces (``faces``, in the
    order of ``runs``) are stably reordered by the first appearance of their body's
    name, so that each body is one run; otherwise both come back as they are."""
    if runs is None or len({name for name, _ in runs}) == len(runs):
        return runs, faces
    first: dict[str, int] = {}
    for name, _ in runs:
        first.setdefault(name, len(first))
    labels = np.repeat([first[name] for name, _ in runs], [n for _, n in runs])
    order = np.argsort(labels, kind="stable")
    counts = np.bincount(labels, minlength=len(first))
    return ([(name, int(counts[k])) for name, k in first.items()],
            [faces[i] for i in order])


def body_runs(runs: list[tuple[str, int]] | None, faces: list[tuple[Any, Any, bool]],
              keep: np.ndarray) -> list[dict[str, Any]] | None:
    """The report's ``bodies``: ``{name, faces}`` runs of the merged mesh's triangles
    in face order (:func:`lineup.fit.outer.body_labels` reads them), the triangles of
    each body's B-rep faces less those the merge dropped."""
    if runs is None:
        return None
    counts = np.array([tri.NbTriangles() for tri, _, _ in faces], dtype=np.int64)
    out, face0, tri0 = [], 0, 0
    for name, n in runs:
        n_tri = int(counts[face0:face0 + n].sum())
        out.append({"name": name, "faces": int(keep[tri0:tri0 + n_tri].sum())})
        face0, tri0 = face0 + n, tri0 + n_tri
    return out


def tessellate(
    data: bytes,
    file_type: str,
    params: CadParams = DEFAULT_CAD,
    *,
    max_vertices: int = 2_000_000,
    max_faces: int = 4_000_000,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Tessellate a STEP or IGES file into ``(vertices, faces, report)``.

    Parameters
    ----------
    data
        The file's bytes.
    file_type
        ``step``, ``stp``, ``iges`` or ``igs``; the content decides when it disagrees.
    params
        Chordal and angular tolerances, see :class:`CadParams`.
    max_vertices, max_faces
        Caps checked on the triangle count after meshing, before arrays are built
        (``mesh-too-large``).

    Returns
    -------
    vertices, faces
        One mesh in millimetres, vertices merged along shared edges, winding outward
        for solids.
    report
        ``format``, ``file_unit``, ``unit``, ``solids``, ``shells``, ``faces``,
        ``sewn``, the tolerances used, ``triangles``, ``vertices``, ``raw_nodes``,
        ``dropped_triangles``, ``estimated_triangles`` (None without a probe),
        ``untriangulated_faces``, ``unbounded_faces`` (faces without a boundary, left
        out: :func:`unbounded_faces`), ``bodies`` (``{name, faces}`` runs in face order, None
        for one body) and ``seconds``.
    """
    fmt = cad_format(data, file_type.lower().lstrip("."))
    _check_complete(data, fmt)
    _occt()
    t = {"start": time.perf_counter()}
    with _stdout_to_stderr(), _occt_failures(fmt):
        _quiet_messenger()
        from OCP.TopAbs import TopAbs_SHELL, TopAbs_SOLID

        shape, file_unit, n_faces, diag, parts, below = _read_model(data, fmt)
        unbounded = unbounded_faces(shape)
        t["read"] = time.perf_counter()
        sewn, sewing = _needs_sewing(shape), None
        if sewn:
            shape, sewing = _sew(shape, SEW_RELATIVE_TOLERANCE * diag)
        deflection = chordal_deflection(params, diag)
        t["sew"] = time.perf_counter()
        estimate = _probe_estimate(shape, deflection, diag, params.angular_tolerance)
        _check_estimate(estimate, fmt, deflection, max_faces)
        if estimate is not None:
            check_amplification(estimate[0], len(data), fmt, deflection, diag, True)
        faces, missing = _mesh_shape(shape, fmt, deflection, params.angular_tolerance,
                                     n_faces, max_faces)
        check_amplification(sum(tri.NbTriangles() for tri, _, _ in faces), len(data), fmt,
                            deflection, diag, False)
        t["mesh"] = time.perf_counter()
        solids = len(_shapes(shape, TopAbs_SOLID))
        shells = len(_shapes(shape, TopAbs_SHELL))
        runs, faces = grouped_runs(solid_runs(shape, named_faces(parts, sewing, below)), faces)
        points, triangles = _arrays(faces)
    vertices, tri_merged, keep = merge_with_mask(points, triangles,
                                                 MERGE_RELATIVE_TOLERANCE * diag)
    dropped = int((~keep).sum())
    if len(vertices) > max_vertices:
        raise MeshTooLargeError(
            f"tessellating this {fmt.upper()} model makes {len(vertices)} vertices; the "
            f"limit is {max_vertices} (use a coarser tolerance)",
            limit=max_vertices,
            vertices=len(vertices),
        )
    t["end"] = time.perf_counter()
    report: dict[str, Any] = {
        "format": fmt,
        "file_unit": file_unit,
        "unit": "mm",
        "solids": solids,
        "shells": shells,
        "faces": n_faces,
        "sewn": sewn,
        "chordal_tolerance": deflection,
        "relative_tolerance": deflection / diag,
        "angular_tolerance": params.angular_tolerance,
        "diagonal": diag,
        "triangles": int(len(tri_merged)),
        "vertices": int(len(vertices)),
        "raw_nodes": int(len(points)),
        "dropped_triangles": dropped,
        "estimated_triangles": None if estimate is None else int(estimate[0]),
        "untriangulated_faces": missing,
        "unbounded_faces": unbounded,
        "bodies": body_runs(runs, faces, keep),
        "seconds": _stage_seconds(t),
    }
    return vertices, tri_merged, report


def _read_model(data: bytes, fmt: str) -> tuple[
        Any, str | None, int, float, list[tuple[Any, str | None]], IgesBodies | None]:
    """``(shape, file unit, B-rep faces, bbox diagonal in mm, parts, IGES bodies)`` of a
    STEP / IGES file (the parts: :func:`_parts`; the IGES bodies: :func:`iges_bodies`,
    None for STEP).

    Raises ``cad-empty`` for a file without a surface or of zero extent. Call inside
    :func:`_occt_failures` (OpenCASCADE's exceptions become mesh errors there).
    """
    from OCP.TopAbs import TopAbs_FACE

    shape, file_unit, parts, below = _read_shape(data, fmt)
    n_faces = len(_shapes(shape, TopAbs_FACE))
    if shape.IsNull() or n_faces == 0:
        raise MeshError(
            f"the {fmt.upper()} file holds no surface (no B-rep face)", code="cad-empty"
        )
    diag = _diagonal(shape)
    if not math.isfinite(diag) or diag <= 0.0:
        raise MeshError(f"the {fmt.upper()} model has zero extent", code="cad-empty")
    return shape, file_unit, n_faces, diag, parts, below


def chordal_deflection(params: CadParams, diag: float) -> float:
    """The chordal tolerance (mm) of a tessellation: ``params.tolerance``, else the
    relative tolerance times the model's diagonal ``diag``.

    Raises
    ------
    MeshError
        ``cad-tolerance-too-fine`` below :data:`MIN_RELATIVE_TOLERANCE` of the diagonal
        (millions of triangles), with the finest allowed value as ``limit``.
    """
    deflection = (
        params.tolerance if params.tolerance is not None else params.relative_tolerance * diag
    )
    if deflection < MIN_RELATIVE_TOLERANCE * diag:
        raise MeshError(
            f"a chordal tolerance of {deflection:.3g} mm is finer than "
            f"{MIN_RELATIVE_TOLERANCE:g} of the model's {diag:.4g} mm diagonal: it would "
            f"make millions of triangles; use at least {MIN_RELATIVE_TOLERANCE * diag:.3g}",
            code="cad-tolerance-too-fine",
            limit=MIN_RELATIVE_TOLERANCE * diag,
        )
    return deflection


#: The amplification bound: a tessellation may make at most this many triangles per
#: byte of its file, and never fewer than :data:`MIN_TRIANGLE_BUDGET` are allowed. A
#: 2 KB STEP sphere at 1e-5 of its diagonal would make ~290k triangles (27 s, 1.65 GB);
#: its budget is 50k, i.e. a relative tolerance of ~6e-5 and coarser.
TRIANGLES_PER_FILE_BYTE = 20
MIN_TRIANGLE_BUDGET = 50_000


def triangle_budget(file_bytes: int) -> int:
    """Most triangles a CAD file of ``file_bytes`` may tessellate into (its
    amplification bound, below the face cap)."""
    return max(MIN_TRIANGLE_BUDGET, TRIANGLES_PER_FILE_BYTE * int(file_bytes))


def check_amplification(triangles: float, file_bytes: int, fmt: str, deflection: float,
                        diag: float, estimated: bool) -> None:
    """``cad-tolerance-too-fine`` when ``triangles`` (made, or estimated by the probe)
    pass :func:`triangle_budget`: the floor on the tolerance relative to the model's
    size and its file's. The coarsest tolerance suggested assumes doubly curved faces
    (triangles ~ 1 / d), the ones a fine tolerance multiplies most."""
    budget = triangle_budget(file_bytes)
    if triangles <= budget:
        return
    floor = deflection * triangles / budget
    made = "would make about" if estimated else "makes"
    raise MeshError(
        f"tessellating this {file_bytes}-byte {fmt.upper()} model at a chordal tolerance "
        f"of {deflection:.3g} mm ({deflection / diag:.2g} of its diagonal) {made} "
        f"{triangles:.0f} triangles; a file this size may make at most {budget} "
        f"(max({MIN_TRIANGLE_BUDGET}, {TRIANGLES_PER_FILE_BYTE} per byte)): use a "
        f"tolerance of at least {floor:.3g} mm (relative {floor / diag:.2g})",
        code="cad-tolerance-too-fine", limit=round(floor, 6),
        relative_limit=float(f"{floor / diag:.3g}"), triangle_budget=budget,
    )


def _check_estimate(
    estimate: tuple[float, float] | None, fmt: str, deflection: float, max_faces: int
) -> None:
    """Refuse a tessellation the probe proves to be over ``max_faces`` (see
    :func:`_probe_estimate`: ``estimate > ratio x cap`` is never a wrong refusal)."""
    if estimate is not None and estimate[0] > estimate[1] * max_faces:
        raise MeshTooLargeError(
            f"tessellating this {fmt.upper()} model at a chordal tolerance of "
            f"{deflection:.3g} mm would make about {estimate[0]:.0f} triangles (estimated "
            f"from a mesh {estimate[1]:g} x coarser); the limit is {max_faces} faces "
            f"(use a coarser tolerance)",
            limit=max_faces,
            estimated_faces=int(estimate[0]),
        )


def _mesh_shape(
    shape: Any, fmt: str, deflection: float, angular: float, n_faces: int, max_faces: int
) -> tuple[list[tuple[Any, Any, bool]], int]:
    """BRepMesh at ``deflection`` / ``angular``; every face's triangulation and how many
    faces have none.

    The triangle count is checked against ``max_faces`` before a single array exists
    (``mesh-too-large``); no face triangulated at all is ``cad-mesh-failed``.
    """
    from OCP.BRepMesh import BRepMesh_IncrementalMesh

    # not in parallel: deterministic, and no thread pool in the capped child
    BRepMesh_IncrementalMesh(shape, deflection, False, angular, False)
    faces, missing = _face_triangulations(shape)
    if not faces:
        raise MeshError(
            f"OpenCASCADE could not triangulate any of the {n_faces} faces",
            code="cad-mesh-failed",
        )
    n_tri = sum(tri.NbTriangles() for tri, _, _ in faces)
    if n_tri > max_faces:  # counted before a single array exists
        raise MeshTooLargeError(
            f"tessellating this {fmt.upper()} model at a chordal tolerance of "
            f"{deflection:.3g} mm and {angular:g} rad makes {n_tri} "
            f"triangles; the limit is {max_faces} faces (use a coarser tolerance)",
            limit=max_faces,
            faces=n_tri,
        )
    return faces, missing


def _stage_seconds(t: dict[str, float]) -> dict[str, float]:
    """The report's ``seconds`` from the time stamps of :func:`tessellate`'s stages."""
    return {
        "read": round(t["read"] - t["start"], 3),
        "sew": round(t["sew"] - t["read"], 3),
        "mesh": round(t["mesh"] - t["sew"], 3),
        "gather": round(t["end"] - t["mesh"], 3),
        "total": round(t["end"] - t["start"], 3),
    }


def params_dict(params: CadParams) -> dict[str, Any]:
    """JSON-able form of ``params`` (for the isolated child and for records)."""
    return asdict(params)
