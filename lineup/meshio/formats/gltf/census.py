"""How many vertices and triangles a glTF scene would flatten into, from the JSON alone.

A 325 KB GLB whose 2000 nodes all instance one car mesh becomes 2000 copies of the car
when trimesh flattens the scene (gigabytes, long before a vertex cap could look at the
result). :func:`census` counts through node instancing (what
:meth:`trimesh.Scene.dump` would build) and per mesh, and refuses as soon as a cap is
passed; it is linear in the number of node instances.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ....errors import MeshTooLargeError
from .document import MAX_JSON_DEPTH, invalid, items, ref

#: Most node instances a scene may expand to (node paths from the scene roots).
MAX_NODE_INSTANCES = 100_000
_TRIANGLES, _TRIANGLE_STRIP, _TRIANGLE_FAN = 4, 5, 6


@dataclass(frozen=True)
class Census:
    """What flattening the scene would build, counted from the JSON alone.

    Attributes
    ----------
    vertices, faces
        Totals over all node instances (the single-mesh view of the file).
    largest_mesh_vertices, largest_mesh_faces
        The largest single glTF mesh (the per-mesh view of :func:`load_scene_meshes`).
    instances
        Number of node instances that carry a mesh.
    """

    vertices: int
    faces: int
    largest_mesh_vertices: int
    largest_mesh_faces: int
    instances: int


def _primitive_counts(doc: dict[str, Any], mesh_index: int) -> tuple[int, int]:
    """``(vertices, triangles)`` of one glTF mesh: its primitives' POSITION counts, and
    triangles by mode (lists, strips and fans; points and lines make none)."""
    accessors = items(doc, "accessors")
    mesh = items(doc, "meshes")[mesh_index]
    verts = faces = 0
    for p, prim in enumerate(mesh.get("primitives", [])):
        if not isinstance(prim, dict) or not isinstance(prim.get("attributes"), dict):
            raise invalid(f"mesh {mesh_index} primitive {p} has no 'attributes'")
        if "POSITION" not in prim["attributes"]:
            continue
        pos = ref(prim["attributes"]["POSITION"], len(accessors),
                     f"mesh {mesh_index} primitive {p} POSITION")
        n = accessors[pos].get("count", 0)
        if "indices" in prim:
            ind = ref(prim["indices"], len(accessors),
                         f"mesh {mesh_index} primitive {p} indices")
            k = accessors[ind].get("count", 0)
        else:
            k = n
        if not isinstance(n, int) or not isinstance(k, int):
            raise invalid(f"mesh {mesh_index} primitive {p}: accessor counts must be integers")
        mode = prim.get("mode", _TRIANGLES)
        verts += n
        if mode == _TRIANGLES:
            faces += k // 3
        elif mode in (_TRIANGLE_STRIP, _TRIANGLE_FAN):
            faces += max(k - 2, 0)
    return verts, faces


def census(doc: dict[str, Any], max_vertices: int, max_faces: int) -> Census:
    """Count what trimesh would build, refusing as soon as a cap is passed.

    Raises
    ------
    MeshTooLargeError
        Naming the instancing when node instances multiply a mesh past a cap.
    MeshError
        A scene graph with cycles or more than :data:`MAX_NODE_INSTANCES` instances.
    """
    meshes, nodes = items(doc, "meshes"), items(doc, "nodes")
    per_mesh = [_primitive_counts(doc, m) for m in range(len(meshes))]
    for m, (v, f) in enumerate(per_mesh):
        _cap(v, f, max_vertices, max_faces, f"mesh {m} alone")
    roots = _scene_roots(doc, nodes)
    total_v = total_f = instances = visited = 0
    uses: dict[int, int] = {}
    stack = [(ref(r, len(nodes), "a scene root"), 0) for r in roots]
    while stack:
        node, depth = stack.pop()
        visited += 1
        if depth > MAX_JSON_DEPTH or visited > MAX_NODE_INSTANCES:
            raise invalid(
                "the glTF scene graph has a cycle or expands to more than "
                f"{MAX_NODE_INSTANCES} node instances",
                code="unparseable-mesh",
            )
        spec = nodes[node]
        if "mesh" in spec:
            m = ref(spec["mesh"], len(meshes), f"node {node}")
            uses[m] = uses.get(m, 0) + 1
            instances += 1
            total_v += per_mesh[m][0]
            total_f += per_mesh[m][1]
            if total_v > max_vertices or total_f > max_faces:
                m_top = max(uses, key=uses.__getitem__)
                _cap(total_v, total_f, max_vertices, max_faces,
                     f"the scene's {instances} node instances (mesh {m_top} is instanced "
                     f"{uses[m_top]} times so far)")
        for c in spec.get("children", []):
            stack.append((ref(c, len(nodes), f"node {node} child"), depth + 1))
    largest_v = max((v for v, _ in per_mesh), default=0)
    largest_f = max((f for _, f in per_mesh), default=0)
    return Census(total_v, total_f, largest_v, largest_f, instances)


def _scene_roots(doc: dict[str, Any], nodes: list[Any]) -> list[Any]:
    """The root nodes of the default scene; without scenes, the nodes nobody parents."""
    scenes = items(doc, "scenes")
    if scenes:
        s = doc.get("scene", 0)
        return list(scenes[ref(s, len(scenes), "the default 'scene'")].get("nodes", []))
    children = {c for n in nodes for c in n.get("children", []) if isinstance(c, int)}
    return [i for i in range(len(nodes)) if i not in children]


def _cap(v: int, f: int, max_v: int, max_f: int, what: str) -> None:
    """Refuse ``v`` vertices / ``f`` faces past a cap, naming ``what`` would make them."""
    if v > max_v:
        raise MeshTooLargeError(
            f"{what} would make {v} vertices; the limit is {max_v}", limit=max_v
        )
    if f > max_f:
        raise MeshTooLargeError(f"{what} would make {f} faces; the limit is {max_f}", limit=max_f)
