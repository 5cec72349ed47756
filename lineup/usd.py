"""USD / USDZ output of meshes and line-ups, through Pixar's ``usd-core`` (``pxr``).

Layout (the same as the GLB's, :func:`lineup.gltf.row_layout`): the stage is y-up in
metres per unit 1, its default prim ``/Lineup`` (an ``Xform`` of kind ``component``)
holds **one prim per member** -- an ``Xform`` named after the member (made a valid
identifier) whose ``translate`` is the row slot -- with the member's ``Mesh`` as its
child ``geom``: points in vertex order (float32, like the GLB), triangles as
``faceVertexIndices`` in face order, vertex normals, and with a surface
(:mod:`lineup.surface`) the per-corner UVs as the ``faceVarying`` primvar ``st``. Each
material is a ``UsdPreviewSurface`` under ``/Lineup/Materials`` (``diffuseColor``,
``metallic``, ``roughness``, ``opacity``; a base-colour texture through
``UsdUVTexture`` reading ``st``); a mesh with one material binds it, a mesh with
several has one ``GeomSubset`` per material (family ``materialBind``). Members without
a surface wear the line-up's body colour.

``usdz`` packages the crate layer and its textures (the images as they came) into one
file (:func:`UsdUtils.CreateNewUsdzPackage`); ``usd`` is one text (``usda``) layer
alone, so its materials keep their factors but no texture (a single file cannot hold an
image beside it). The ``usd`` extra installs ``usd-core``; :func:`require` names it.
"""

from __future__ import annotations

import re
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import LineupInputError
from .mesh import LineupMember, Mesh, vertex_normals
from .surface import Material, surface_of

EXTRA = "lineup[usd]"
#: The body colour of members without materials (the GLB writer's, linear RGBA).
BODY = Material("body", (0.55, 0.6, 0.68, 1.0), 0.1, 0.55)


class UsdUnavailableError(LineupInputError):
    """USD output was asked for and ``usd-core`` is not installed (406)."""

    code = "usd-unavailable"
    status = 406


def require() -> Any:
    """The ``pxr`` package, or an error naming the extra to install."""
    try:
        import pxr  # noqa: F401
        import pxr.Usd  # noqa: F401
    except ImportError:
        raise UsdUnavailableError(
            f"USD output needs Pixar's 'usd-core' package, which is not installed here: "
            f"pip install '{EXTRA}'"
        ) from None
    import pxr

    return pxr


def available() -> bool:
    try:
        require()
    except UsdUnavailableError:
        return False
    return True


def _identifier(name: str, taken: set[str]) -> str:
    base = re.sub(r"[^A-Za-z0-9_]", "_", name) or "member"
    if base[0].isdigit():
        base = f"_{base}"
    out, k = base, 1
    while out in taken:
        k += 1
        out = f"{base}_{k}"
    taken.add(out)
    return out


class _Writer:
    """One stage being written (materials made once, textures copied beside it)."""

    def __init__(self, path: Path, textures: bool) -> None:
        from pxr import Gf, Kind, Sdf, Usd, UsdGeom, UsdShade

        self.Gf, self.Sdf, self.UsdGeom, self.UsdShade = Gf, Sdf, UsdGeom, UsdShade
        self.folder = path.parent
        self.textures = textures
        self.stage = Usd.Stage.CreateNew(str(path))
        UsdGeom.SetStageUpAxis(self.stage, UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(self.stage, 1.0)
        root = UsdGeom.Xform.Define(self.stage, "/Lineup")
        self.stage.SetDefaultPrim(root.GetPrim())
        Usd.ModelAPI(root.GetPrim()).SetKind(Kind.Tokens.component)
        UsdGeom.Scope.Define(self.stage, "/Lineup/Materials")
        self._materials: dict[Any, Any] = {}
        self._names: set[str] = set()
        self._members: set[str] = {"Materials"}

    def material(self, mat: Material) -> Any:
        key = (mat.name, mat.base_color, mat.metallic, mat.roughness,
               mat.texture.digest if mat.texture is not None and self.textures else None)
        if key in self._materials:
            return self._materials[key]
        Sdf, UsdShade = self.Sdf, self.UsdShade
        path = f"/Lineup/Materials/{_identifier(mat.name, self._names)}"
        m = UsdShade.Material.Define(self.stage, path)
        shader = UsdShade.Shader.Define(self.stage, f"{path}/PreviewSurface")
        shader.CreateIdAttr("UsdPreviewSurface")
        r, g, b, a = (float(c) for c in mat.base_color)
        shader.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(float(mat.metallic))
        shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(float(mat.roughness))
        shader.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(a)
        color = shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f)
        if mat.texture is not None and self.textures:
            color.ConnectToSource(self._texture(path, mat).ConnectableAPI(), "rgb")
        else:
            color.Set(self.Gf.Vec3f(r, g, b))
        m.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
        self._materials[key] = m
        return m

    def _texture(self, path: str, mat: Material) -> Any:
        Sdf, UsdShade = self.Sdf, self.UsdShade
        assert mat.texture is not None
        ext = "png" if mat.texture.mime == "image/png" else "jpg"
        rel = f"textures/{mat.texture.digest}.{ext}"
        (self.folder / "textures").mkdir(exist_ok=True)
        (self.folder / rel).write_bytes(mat.texture.data)
        reader = UsdShade.Shader.Define(self.stage, f"{path}/stReader")
        reader.CreateIdAttr("UsdPrimvarReader_float2")
        reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
        tex = UsdShade.Shader.Define(self.stage, f"{path}/baseColor")
        tex.CreateIdAttr("UsdUVTexture")
        tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(rel)
        tex.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("sRGB")
        tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
            reader.ConnectableAPI(), "result")
        tex.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
        # the base colour factor multiplies the texture (glTF's rule)
        r, g, b, _ = (float(c) for c in mat.base_color)
        tex.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(self.Gf.Vec4f(r, g, b, 1.0))
        return tex

    def member(self, name: str, mesh: Mesh, translation: Sequence[float]) -> str:
        """The member's ``Xform`` + ``Mesh``; returns the prim path."""
        Gf, UsdGeom, UsdShade = self.Gf, self.UsdGeom, self.UsdShade
        from pxr import Vt

        path = f"/Lineup/{_identifier(name, self._members)}"
        x = UsdGeom.Xform.Define(self.stage, path)
        x.AddTranslateOp().Set(Gf.Vec3d(*(float(t) for t in translation)))
        x.GetPrim().SetCustomDataByKey("lineup:name", name)
        x.GetPrim().SetCustomDataByKey("lineup:topology_id", mesh.topology_id)
        geom = UsdGeom.Mesh.Define(self.stage, f"{path}/geom")
        V = np.ascontiguousarray(mesh.vertices, np.float32)
        geom.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(V))
        geom.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(
            np.full(mesh.n_faces, 3, np.int32)))
        geom.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(
            np.ascontiguousarray(mesh.faces.reshape(-1), np.int32)))
        geom.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(
            np.ascontiguousarray(vertex_normals(mesh.vertices, mesh.faces), np.float32)))
        geom.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        geom.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        lo, hi = (V.min(axis=0), V.max(axis=0)) if len(V) else (np.zeros(3), np.zeros(3))
        geom.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)),
                                             Gf.Vec3f(*map(float, hi))]))
        surf = surface_of(mesh)
        if surf is not None and surf.uv is not None:
            st = UsdGeom.PrimvarsAPI(geom).CreatePrimvar(
                "st", self.Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying)
            st.Set(Vt.Vec2fArray.FromNumpy(np.ascontiguousarray(surf.uv.reshape(-1, 2))))
        binding = UsdShade.MaterialBindingAPI.Apply(geom.GetPrim())
        runs = surf.material_runs() if surf is not None else [(0, mesh.n_faces, None)]
        used = sorted({m for _, _, m in runs if m is not None})
        if len(used) <= 1:
            mat = BODY if not used else surf.materials[used[0]]  # type: ignore[union-attr]
            binding.Bind(self.material(mat))
            return path
        assert surf is not None and surf.face_material is not None
        for m in used:
            faces = np.flatnonzero(surf.face_material == m).astype(np.int32)
            subset = UsdGeom.Subset.CreateGeomSubset(
                geom, _identifier(surf.materials[m].name, set()), UsdGeom.Tokens.face,
                Vt.IntArray.FromNumpy(faces), "materialBind", UsdGeom.Tokens.partition)
            UsdShade.MaterialBindingAPI.Apply(subset.GetPrim()).Bind(
                self.material(surf.materials[m]))
        return path


def lineup_to_usd(members: Sequence[LineupMember], *, usdz: bool = True,
                  spacing: float = 0.25, translations: np.ndarray | None = None) -> bytes:
    """A line-up as one USDZ package (``usdz=True``) or one text ``.usda`` layer;
    ``translations``: the row slots (default: :func:`lineup.gltf.row_layout`)."""
    from .gltf import row_layout

    require()
    if not members:
        raise LineupInputError("a line-up needs at least one member", code="empty-lineup")
    T = translations if translations is not None else (
        row_layout([m.mesh for m in members], spacing)[1] if len(members) > 1
        else np.zeros((1, 3)))
    with tempfile.TemporaryDirectory(prefix="lineup-usd-") as d:
        layer = Path(d) / ("lineup.usdc" if usdz else "lineup.usda")
        w = _Writer(layer, textures=usdz)
        for k, m in enumerate(members):
            w.member(m.name, m.mesh, T[k])
        w.stage.GetRootLayer().Save()
        if not usdz:
            return layer.read_bytes()
        from pxr import Sdf, UsdUtils

        out = Path(d) / "lineup.usdz"
        if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(layer)), str(out)):
            raise RuntimeError("usd-core could not write the USDZ package")
        return out.read_bytes()


def mesh_to_usd(mesh: Mesh, *, usdz: bool = True) -> bytes:
    """One mesh as a one-member stage (at the origin)."""
    return lineup_to_usd([LineupMember(mesh.name, mesh)], usdz=usdz)
