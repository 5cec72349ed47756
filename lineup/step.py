"""STEP output of meshes and line-ups: tessellated AP242 through OpenCASCADE (OCP).

Each member becomes one face that *is* its triangulation (``Poly_Triangulation``, no
surface under it), placed at its row slot (:func:`lineup.gltf.row_layout`), named after
the member, and coloured with its first material's base colour through OCCT's XDE
document (``STEPCAFControl_Writer``); the file is written with
``write.step.schema = AP242DIS`` and ``write.step.tessellated = On``, so each member is
a ``TESSELLATED_SHAPE_REPRESENTATION`` holding a ``TRIANGULATED_SURFACE_SET`` (ISO
10303-42 tessellated geometry, AP242 ed. 2). Lengths are written in metres
(``write.step.unit = M``; Lineup's meshes are in metres).

What STEP's tessellated geometry carries: the vertices (float64, in order) and the
triangles of each member (vertex order and face order kept within a member), product
names, one colour per member. What it cannot: UVs and textures (AP242 has no texture
coordinates on triangulated surfaces), PBR materials beyond a colour, vertex normals as
we compute them (readers recompute), and exact B-rep surfaces -- a receiving CAD system
sees a faceted body it can measure and section, not NURBS it can edit. The ``cad``
extra installs OCP (the same as STEP input).
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from .errors import LineupInputError
from .mesh import LineupMember, Mesh
from .surface import surface_of

EXTRA = "lineup[cad]"


class StepUnavailableError(LineupInputError):
    """STEP output was asked for and OCP is not installed (406)."""

    code = "step-unavailable"
    status = 406


def require() -> None:
    try:
        import OCP.STEPCAFControl  # noqa: F401
    except ImportError:
        raise StepUnavailableError(
            f"STEP output needs OpenCASCADE ('cadquery-ocp'), which is not installed "
            f"here: pip install '{EXTRA}'"
        ) from None


def available() -> bool:
    try:
        require()
    except StepUnavailableError:
        return False
    return True


@contextmanager
def _quiet() -> Iterator[None]:
    """OCCT prints its progress on stdout: sent to stderr (``lineup.cad``'s rule)."""
    from .cad import _stdout_to_stderr

    with _stdout_to_stderr():
        yield


@contextmanager
def _occt_settings(**values: str | int) -> Iterator[None]:
    """OCCT's translator settings (``Interface_Static``) for one read or write, then
    back to what they were: they are process-wide, and a STEP written here in metres
    must not make the next CAD upload of this process read in metres
    (:mod:`lineup.cad` tessellates in millimetres). Names use ``__`` for ``.``."""
    from OCP.Interface import Interface_Static

    saved: list[tuple[str, str | int]] = []
    for key, value in values.items():
        name = key.replace("__", ".")
        if isinstance(value, int):
            saved.append((name, Interface_Static.IVal_s(name)))
            Interface_Static.SetIVal_s(name, value)
        else:
            saved.append((name, Interface_Static.CVal_s(name)))
            Interface_Static.SetCVal_s(name, value)
    try:
        yield
    finally:
        for name, old in reversed(saved):
            if isinstance(old, int):
                Interface_Static.SetIVal_s(name, old)
            else:
                Interface_Static.SetCVal_s(name, old)


def _face(mesh: Mesh, translation: Sequence[float]) -> Any:
    from OCP.BRep import BRep_Builder
    from OCP.gp import gp_Pnt
    from OCP.Poly import Poly_Triangle, Poly_Triangulation
    from OCP.TopoDS import TopoDS_Face

    V = np.asarray(mesh.vertices, np.float64) + np.asarray(translation, np.float64)
    F = np.asarray(mesh.faces, np.int64) + 1
    tri = Poly_Triangulation(len(V), len(F), False)
    for i, (x, y, z) in enumerate(V.tolist(), 1):
        tri.SetNode(i, gp_Pnt(x, y, z))
    for j, (a, b, c) in enumerate(F.tolist(), 1):
        tri.SetTriangle(j, Poly_Triangle(a, b, c))
    face = TopoDS_Face()
    BRep_Builder().MakeFace(face, tri)
    return face


def _color(mesh: Mesh) -> tuple[float, float, float]:
    surf = surface_of(mesh)
    if surf is not None and surf.materials:
        r, g, b, _ = surf.materials[0].base_color
        return float(r), float(g), float(b)
    return 0.55, 0.6, 0.68


def lineup_to_step(members: Sequence[LineupMember], *, spacing: float = 0.25,
                   translations: np.ndarray | None = None) -> bytes:
    """The line-up as one AP242 STEP file of tessellated members (see the module
    docstring); ``translations``: the row slots (default: :func:`lineup.gltf.row_layout`)."""
    require()
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.Quantity import Quantity_Color, Quantity_TOC_RGB
    from OCP.STEPCAFControl import STEPCAFControl_Writer
    from OCP.STEPControl import STEPControl_AsIs
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDataStd import TDataStd_Name
    from OCP.TDocStd import TDocStd_Document
    from OCP.XCAFDoc import XCAFDoc_ColorSurf, XCAFDoc_DocumentTool

    from .gltf import row_layout

    if not members:
        raise LineupInputError("a line-up needs at least one member", code="empty-lineup")
    T = translations if translations is not None else (
        row_layout([m.mesh for m in members], spacing)[1] if len(members) > 1
        else np.zeros((1, 3)))
    doc = TDocStd_Document(TCollection_ExtendedString("XmlOcaf"))
    shapes = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    colors = XCAFDoc_DocumentTool.ColorTool_s(doc.Main())
    for k, m in enumerate(members):
        label = shapes.AddShape(_face(m.mesh, T[k]), False)
        TDataStd_Name.Set_s(label, TCollection_ExtendedString(m.name))
        colors.SetColor(label, Quantity_Color(*_color(m.mesh), Quantity_TOC_RGB),
                        XCAFDoc_ColorSurf)
    with _quiet(), tempfile.TemporaryDirectory(prefix="lineup-step-") as d:
        writer = STEPCAFControl_Writer()  # before the settings: its init resets them
        with _occt_settings(write__step__schema="AP242DIS", write__step__tessellated=1,
                            write__step__unit="M", xstep__cascade__unit="M"):
            writer.SetNameMode(True)
            writer.SetColorMode(True)
            if not writer.Transfer(doc, STEPControl_AsIs):
                raise RuntimeError("OpenCASCADE could not transfer the line-up to STEP")
            path = Path(d) / "lineup.step"
            if writer.Write(str(path)) != IFSelect_RetDone:
                raise RuntimeError("OpenCASCADE could not write the STEP file")
        return path.read_bytes()


def mesh_to_step(mesh: Mesh) -> bytes:
    """One mesh as a one-member STEP file (at its own coordinates)."""
    return lineup_to_step([LineupMember(mesh.name, mesh)])


def read_step_triangulations(data: bytes) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(vertices, triangles)`` of each tessellated face of a STEP file, in metres (for
    tests and checks: what a receiving OCCT system reads back)."""
    require()
    from OCP.BRep import BRep_Tool
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.STEPControl import STEPControl_Reader
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS

    out = []
    with _quiet(), tempfile.TemporaryDirectory(prefix="lineup-step-") as d:
        path = Path(d) / "in.step"
        path.write_bytes(data)
        reader = STEPControl_Reader()  # before the settings: its init resets them
        with _occt_settings(read__step__tessellated=1, xstep__cascade__unit="M"):
            if reader.ReadFile(str(path)) != IFSelect_RetDone:
                raise LineupInputError("OpenCASCADE could not read the STEP file",
                                       code="cad-unreadable")
            reader.TransferRoots()
        ex = TopExp_Explorer(reader.OneShape(), TopAbs_FACE)
        while ex.More():
            loc = TopLoc_Location()
            tri = BRep_Tool.Triangulation_s(TopoDS.Face(ex.Current()), loc)
            if tri is not None:
                trsf = loc.Transformation()
                V = np.array([[p.X(), p.Y(), p.Z()] for p in
                              (tri.Node(i).Transformed(trsf)
                               for i in range(1, tri.NbNodes() + 1))])
                F = np.array([tri.Triangle(j).Get() for j in range(1, tri.NbTriangles() + 1)],
                             np.int64) - 1
                out.append((V, F))
            ex.Next()
    return out
