"""The in-process parse: sniff, count against the caps, read, flatten to one mesh.

These steps run in the caller or, for large files and CAD, in the memory-capped child
of :mod:`lineup.meshio.isolation`; either way nothing is built before the file's
announced size has passed :func:`~lineup.meshio.limits.check_header_size`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import trimesh

from ..cad import CadParams, tessellate
from ..errors import MeshError
from .formats import READERS
from .limits import MeshLimits, check_header_size
from .sniff import require_content


def preflight(data: bytes, ft: str, limits: MeshLimits) -> None:
    """The cheap checks before any parser: not empty, the format's magic, the caps."""
    require_content(data)
    READERS[ft].sniff(data)
    check_header_size(data, ft, limits)


def read_checked(data: bytes, ft: str, limits: MeshLimits) -> Any:
    """:func:`preflight`, then the format's reader: a ``Trimesh`` or a ``Scene``."""
    preflight(data, ft, limits)
    return READERS[ft].read(data, limits.max_vertices, limits.max_faces)


def single_mesh(loaded: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices, faces)`` of everything a file holds, as one mesh.

    Several meshes are concatenated in trimesh's scene-graph order with node transforms
    applied; ``util.concatenate`` only offsets indices, it never merges vertices.
    """
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        if not geoms:
            raise MeshError("the file contains no triangle mesh", code="no-faces")
        loaded = geoms[0] if len(geoms) == 1 else trimesh.util.concatenate(geoms)
    if isinstance(loaded, trimesh.PointCloud) or not hasattr(loaded, "faces"):
        raise MeshError("the file contains points but no faces", code="no-faces")
    return np.asarray(loaded.vertices), np.asarray(loaded.faces)


def read_arrays(data: bytes, ft: str, limits: MeshLimits) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices, faces)`` of a mesh file that passed :func:`preflight` (not validated)."""
    return single_mesh(READERS[ft].read(data, limits.max_vertices, limits.max_faces))


def read_with_bodies(data: bytes, ft: str, limits: MeshLimits
                     ) -> tuple[np.ndarray, np.ndarray, dict[str, Any] | None]:
    """:func:`read_arrays` and, for a file of several meshes (a glTF scene's nodes),
    ``{"bodies": [{"name", "faces"}, ...]}``: each body's name (its node's, else its
    mesh's) and triangle count in face order, so that a body's name survives into the
    fit's report (:func:`lineup.fit.outer.body_labels`); None for a single mesh."""
    loaded = READERS[ft].read(data, limits.max_vertices, limits.max_faces)
    v, f = single_mesh(loaded)
    return v, f, scene_bodies(loaded, len(f))


def scene_bodies(loaded: Any, n_faces: int) -> dict[str, Any] | None:
    """The bodies of a scene in :func:`single_mesh`'s order (None: one mesh, or the
    counts do not add up to ``n_faces``)."""
    if not isinstance(loaded, trimesh.Scene):
        return None
    geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
    if len(geoms) < 2:
        return None
    runs = [{"name": str(g.metadata.get("node") or g.metadata.get("name") or f"body-{k}"),
             "faces": int(len(g.faces))} for k, g in enumerate(geoms)]
    return {"bodies": runs} if sum(r["faces"] for r in runs) == n_faces else None


def tessellate_cad(data: bytes, ft: str, limits: MeshLimits, cad: CadParams
                   ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """STEP / IGES through :func:`lineup.cad.tessellate`, under the vertex and face caps."""
    return tessellate(data, ft, cad, max_vertices=limits.max_vertices,
                      max_faces=limits.max_faces)
