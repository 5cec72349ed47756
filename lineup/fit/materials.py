"""Which of the input's materials each region of a fitted car came from.

A fitted mesh has the template's faces, so it wears the template's UVs and materials
(:func:`lineup.fit.pipeline.fitted_mesh`); the user's paint, glass and tyre materials
index the *input's* faces and cannot be carried face for face. What carries over is
where they were: each fitted face lies on the input surface (the last stage projects
onto it), and the input face under its centroid names the input material it came from.
The report counts them per material (faces and area share) and, where the template
names its parts, gives each part its dominant input material -- what a designer checks
("the glass of the style car landed on the template's windows").
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..mesh import Mesh
from ..surface import surface_of
from .frame import Similarity
from .surface import Surface, face_normals


def source_faces(mesh: Mesh, similarity: Similarity, Y: np.ndarray,
                 faces: np.ndarray) -> np.ndarray:
    """The input face nearest to each fitted face's centroid (the input taken into the
    template's frame by ``similarity``, where ``Y`` lives): ``(len(faces),)`` indices
    into ``mesh.faces``. Exact closest points (libigl's AABB tree), not a vertex
    lookup: a coarse input face under a fine fitted one is still found."""
    surf = Surface(similarity.apply(mesh.vertices), mesh.faces)
    centroids = np.ascontiguousarray(Y[faces].mean(axis=1), dtype=np.float64)
    _, face, _ = surf.tree.squared_distance(surf.vertices, surf.faces, centroids)
    return np.asarray(face, dtype=np.int64).reshape(-1)


def input_materials(mesh: Mesh, template: Mesh, similarity: Similarity,
                    Y: np.ndarray) -> dict[str, Any]:
    """The fit report's ``input_materials``: ``{}`` when the input has none, else

    ``materials``: ``[{"material", "faces", "area_fraction"}]`` over the fitted faces
    (in the input's material order, only those that occur); ``parts`` (when the
    template names its parts): ``{part: dominant input material}``, by area.
    """
    worn = surface_of(mesh)
    if worn is None or not worn.materials or worn.face_material is None:
        return {}
    src = worn.face_material[source_faces(mesh, similarity, Y, template.faces)]
    _, area = face_normals(Y, template.faces)
    total = float(area.sum()) or 1.0
    per_material = np.bincount(src, weights=area, minlength=len(worn.materials))
    counts = np.bincount(src, minlength=len(worn.materials))
    out: dict[str, Any] = {"materials": [
        {"material": m.name, "faces": int(counts[k]),
         "area_fraction": float(per_material[k] / total)}
        for k, m in enumerate(worn.materials) if counts[k]
    ]}
    tpl = surface_of(template)
    if tpl is not None and tpl.parts and tpl.face_part is not None:
        # area of (part, material) pairs; each part's largest names its material
        pair = np.zeros((len(tpl.parts), len(worn.materials)))
        np.add.at(pair, (tpl.face_part, src), area)
        out["parts"] = {name: worn.materials[int(pair[i].argmax())].name
                        for i, name in enumerate(tpl.parts) if pair[i].sum() > 0}
    return out
