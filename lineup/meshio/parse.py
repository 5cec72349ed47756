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


def tessellate_cad(data: bytes, ft: str, limits: MeshLimits, cad: CadParams
                   ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """STEP / IGES through :func:`lineup.cad.tessellate`, under the vertex and face caps."""
    return tessellate(data, ft, cad, max_vertices=limits.max_vertices,
                      max_faces=limits.max_faces)
