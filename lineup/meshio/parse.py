"""The in-process parse: sniff, count against the caps, read, flatten to one mesh.

These steps run in the caller or, for large files and CAD, in the memory-capped child
of :mod:`lineup.meshio.isolation`; either way nothing is built before the file's
announced size has passed :func:`~lineup.meshio.limits.check_header_size`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..cad import CadParams, tessellate
from ..errors import MeshError
from ..surface import SOURCE_VERTEX, TAG_MATERIAL, TAG_UV, fold_seams
from .formats import READERS
from .limits import MeshLimits, check_header_size
from .sniff import require_content


def preflight(data: bytes, ft: str, limits: MeshLimits) -> tuple[int, int] | None:
    """The cheap checks before any parser: not empty, the format's magic, the caps;
    the announced ``(vertices, faces)`` (None where the format cannot tell)."""
    require_content(data)
    READERS[ft].sniff(data)
    return check_header_size(data, ft, limits)


def read_checked(data: bytes, ft: str, limits: MeshLimits) -> Any:
    """:func:`preflight`, then the format's reader: a ``Trimesh`` or a ``Scene``."""
    preflight(data, ft, limits)
    return READERS[ft].read(data, limits.max_vertices, limits.max_faces)


def _geometries(loaded: Any) -> list[Any]:
    import trimesh  # lazy: loaded by trimesh, so already imported (not for plain OBJs)

    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        if not geoms:
            raise MeshError("the file contains no triangle mesh", code="no-faces")
        return geoms
    if isinstance(loaded, trimesh.PointCloud) or not hasattr(loaded, "faces"):
        raise MeshError("the file contains points but no faces", code="no-faces")
    return [loaded]


def _seam_groups(geoms: list[Any]) -> list[list[Any]]:
    """Consecutive geometries that are one seam-split mesh of ours (the primitives of
    one glTF mesh share their vertices and carry ``_LINEUP_VERTEX``), else one each."""
    groups: list[list[Any]] = []
    for g in geoms:
        prev = groups[-1][-1] if groups else None
        if (prev is not None and SOURCE_VERTEX in g.vertex_attributes
                and SOURCE_VERTEX in prev.vertex_attributes
                and len(g.vertices) == len(prev.vertices)
                and np.array_equal(g.vertices, prev.vertices)):
            groups[-1].append(g)
        else:
            groups.append([g])
    return groups


@dataclass
class Flat:
    """Everything a file holds as one mesh, and per face what it wore (glTF tags)."""

    vertices: np.ndarray
    faces: np.ndarray
    #: per corner ``(m, 3, 2)`` UVs (NaN where a face had none), per face material
    #: index into the file's materials (-1: none) and node name
    uv: np.ndarray | None = None
    material: np.ndarray | None = None
    part: list[str] | None = None


def flatten(loaded: Any, *, surface: bool = False) -> Flat:
    """``(vertices, faces)`` of everything a file holds, as one mesh.

    Several meshes are concatenated in trimesh's scene-graph order with node transforms
    applied (only indices are offset, vertices are never merged); a seam-split mesh of
    ours is folded back onto its own vertices (:func:`lineup.surface.fold_seams`).
    With ``surface``, the glTF tags (:mod:`.formats.gltf.surface`) come along per face.
    """
    Vs, Fs, UVs, Ms, Ps, offset = [], [], [], [], [], 0
    for group in _seam_groups(_geometries(loaded)):
        g0 = group[0]
        V, F, F_file = _fold_group(group)
        Vs.append(V)
        Fs.append(F + offset)
        offset += len(V)
        if surface:
            uv = g0.vertex_attributes.get(TAG_UV)
            UVs.append(np.asarray(uv, np.float32)[F_file] if uv is not None and
                       np.shape(uv) == (len(g0.vertices), 2) else
                       np.full((len(F_file), 3, 2), np.nan, np.float32))
            Ms += [_face_materials(g) for g in group]
            Ps += [str(g0.metadata.get("node") or g0.metadata.get("name") or "mesh")] * len(F)
    V = Vs[0] if len(Vs) == 1 else np.concatenate(Vs)
    F = Fs[0] if len(Fs) == 1 else np.concatenate(Fs)
    if not surface:
        return Flat(V, F)
    return Flat(V, F, np.concatenate(UVs), np.concatenate(Ms), Ps)


def _face_materials(g: Any) -> np.ndarray:
    """Material index per face of a tagged geometry (-1: none / not tagged)."""
    mat = g.vertex_attributes.get(TAG_MATERIAL)
    F = np.asarray(g.faces, np.int64)
    if mat is None or not len(F):
        return np.full(len(F), -1, np.int32)
    return np.rint(np.asarray(mat, np.float64).reshape(-1)[F[:, 0]]).astype(np.int32)


def fold_geometries(geoms: list[Any]) -> list[tuple[Any, np.ndarray, np.ndarray]]:
    """``(first geometry, vertices, faces)`` of each seam group (see :func:`flatten`),
    in each geometry's own coordinates."""
    out = []
    for group in _seam_groups(geoms):
        V, F, _ = _fold_group(group)
        out.append((group[0], V, F))
    return out


def _fold_group(group: list[Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(vertices, faces, faces over the file's vertices)`` of one seam group."""
    g0 = group[0]
    F_file = np.concatenate([np.asarray(g.faces, np.int64) for g in group])
    V = np.asarray(g0.vertices)
    if SOURCE_VERTEX in g0.vertex_attributes:
        try:
            V, F, _ = fold_seams(V, F_file, g0.vertex_attributes[SOURCE_VERTEX])
            return V, F, F_file
        except ValueError:
            pass
    return V, F_file, F_file


def single_mesh(loaded: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices, faces)`` of everything a file holds, as one mesh (:func:`flatten`)."""
    flat = flatten(loaded)
    return flat.vertices, flat.faces


def plain_arrays(data: bytes, ft: str) -> tuple[np.ndarray, np.ndarray] | None:
    """``(vertices, faces)`` of a file its format reads without trimesh (a plain OBJ:
    :mod:`.formats.obj_plain`), exactly what trimesh would build; else None."""
    arrays = READERS[ft].arrays
    return None if arrays is None else arrays(data)


def read_arrays(data: bytes, ft: str, limits: MeshLimits) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices, faces)`` of a mesh file that passed :func:`preflight` (not validated)."""
    plain = plain_arrays(data, ft)
    if plain is not None:
        return plain
    return single_mesh(READERS[ft].read(data, limits.max_vertices, limits.max_faces))


def read_with_bodies(data: bytes, ft: str, limits: MeshLimits
                     ) -> tuple[np.ndarray, np.ndarray, dict[str, Any] | None]:
    """:func:`read_arrays` and, for a file of several meshes (a glTF scene's nodes),
    ``{"bodies": [{"name", "faces"}, ...]}``: each body's name (its node's, else its
    mesh's) and triangle count in face order, so that a body's name survives into the
    fit's report (:func:`lineup.fit.outer.body_labels`); None for a single mesh."""
    plain = plain_arrays(data, ft)
    if plain is not None:  # one mesh, no trimesh (nor its ~0.8 s of imports)
        return (*plain, None)
    loaded = READERS[ft].read(data, limits.max_vertices, limits.max_faces)
    v, f = single_mesh(loaded)
    return v, f, scene_bodies(loaded, len(f))


def scene_bodies(loaded: Any, n_faces: int) -> dict[str, Any] | None:
    """The bodies of a scene in :func:`single_mesh`'s order (None: one mesh, or the
    counts do not add up to ``n_faces``)."""
    import trimesh  # lazy: as in _geometries

    if not isinstance(loaded, trimesh.Scene):
        return None
    runs: list[dict[str, Any]] = []
    for k, g in enumerate(_geometries(loaded)):  # flatten's order (seam groups are runs)
        name = str(g.metadata.get("node") or g.metadata.get("name") or f"body-{k}")
        if runs and runs[-1]["name"] == name:  # one mesh's primitives: one body
            runs[-1]["faces"] += int(len(g.faces))
        else:
            runs.append({"name": name, "faces": int(len(g.faces))})
    ok = len(runs) > 1 and sum(r["faces"] for r in runs) == n_faces
    return {"bodies": runs} if ok else None


def tessellate_cad(data: bytes, ft: str, limits: MeshLimits, cad: CadParams
                   ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """STEP / IGES through :func:`lineup.cad.tessellate`, under the vertex and face caps."""
    return tessellate(data, ft, cad, max_vertices=limits.max_vertices,
                      max_faces=limits.max_faces)
