"""Mesh input and output that keeps vertex order.

Vertex order *is* the correspondence between the meshes of a family: the spectral
method mixes vertex ``i`` of one car with vertex ``i`` of another. So every reader
calls trimesh with ``process=False`` (no merging of duplicate vertices, no removal of
degenerate faces) and ``maintain_order=True`` (OBJ: no re-indexing by texture/normal
tuples), and every writer writes vertices in the order they came.

Quads and larger polygons are fan-triangulated by trimesh deterministically from the
face array alone, so two files with the same ``f`` lines give the same triangle list
and therefore the same :attr:`Mesh.topology_id`.

Bounded memory: sizes are counted from the headers *before* anything is built and
refused against the caps as ``mesh-too-large``; a caller that sets
``isolate_above_bytes`` has larger files parsed in a child process with a capped
address space. Parse failures are described in the file's terms; trimesh's exception
text is logged, never shown. Every rejection is a :class:`~lineup.errors.MeshError`
whose ``code`` is listed in :mod:`lineup.meshio.validation`.

Files with several meshes (a line-up GLB, a multi-object OBJ) are concatenated in
trimesh's scene-graph order with node transforms applied, never merged;
:func:`load_scene_meshes` returns them one by one instead. STL stores no shared
vertices (three per triangle), so it cannot carry a family's correspondence.

The modules, along the seams of the work (like trimesh's ``exchange/``):

``sniff``       the file type, from the name and the first bytes (CAD by content)
``formats``     one module per format -- ``obj``, ``ply``, ``off``, ``stl``, ``gltf``
                (its document checks, census and normalisation) -- each a ``sniff``,
                ``header_counts``, ``read`` and ``write``; the ``READERS`` /
                ``WRITERS`` dispatch tables keyed by file type
``limits``      :class:`MeshLimits`, the memory estimate, the one header-count check
``parse``       the in-process parse: preflight, read, flatten to one mesh
``isolation``   the same parse in a memory-capped child process
``validation``  :func:`validate`, :func:`report` and the rejection codes
``repair``      :func:`repair_mesh`: weld, drop degenerate / sliver / duplicate faces and
                unreferenced vertices, orient; its :class:`RepairReport`
``read``        :func:`load_mesh`, :func:`load_scene_meshes` (the pipeline);
                :func:`ingest_mesh`: load and hand the mesh to a ``finish`` that runs
                in the parse child when there is one (only its value comes back)
``write``       :func:`export_mesh`, :func:`save_mesh`
"""

from __future__ import annotations

# Mesh and face_areas are lineup.mesh's; re-exported because readers of meshes get
# both from here (load_mesh returns a Mesh)
from ..mesh import Mesh, face_areas
from .formats import WRITE_FORMATS
from .isolation import ISOLATED_PARSE_TIMEOUT
from .limits import DEFAULT_LIMITS, MeshLimits, check_size, estimate_load_bytes
from .read import ingest_mesh, load_mesh, load_scene_meshes, parse_any_bytes, parse_mesh_bytes
from .repair import RepairReport, repair_mesh
from .sniff import READ_FORMATS
from .validation import ZERO_AREA_RELATIVE, MeshReport, report, validate
from .write import export_mesh, save_mesh

__all__ = [
    "DEFAULT_LIMITS",
    "ISOLATED_PARSE_TIMEOUT",
    "READ_FORMATS",
    "WRITE_FORMATS",
    "ZERO_AREA_RELATIVE",
    "Mesh",
    "MeshLimits",
    "MeshReport",
    "RepairReport",
    "check_size",
    "estimate_load_bytes",
    "export_mesh",
    "face_areas",
    "ingest_mesh",
    "load_mesh",
    "load_scene_meshes",
    "parse_any_bytes",
    "parse_mesh_bytes",
    "repair_mesh",
    "report",
    "save_mesh",
    "validate",
]
