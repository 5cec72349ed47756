"""``FitCache``: fits stored by (input geometry, template, prior, parameters).

A fit costs seconds; a line-up with ``"fit": "auto"`` and the explicit fit job of the
same car, or two line-ups of one style with other bands, need it once. The key hashes
the geometry hashes (connectivity *and* positions) of the input, the template and every
prior member, the normalised :class:`~lineup.fit.pipeline.FitParams`, the library
version and the pipeline's ``ALGORITHM`` revision (a changed pipeline is not served
the old fits); the entry is ``fit/<key>.json`` (the report and the store key of the
fitted mesh, which :func:`lineup.store.put_mesh` stores content-addressed). Refused fits are
not cached: they raise again (cheaply enough: the refusal is the common early exit).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from typing import Any

from .. import __version__
from ..mesh import Mesh
from ..progress import Progress
from ..store import ArtifactStore, get_mesh, put_mesh
from .pipeline import ALGORITHM, FitParams, fit_mesh


class FitCache:
    """Fits over an :class:`~lineup.store.ArtifactStore`; counts ``hits`` / ``misses``."""

    def __init__(self, store: ArtifactStore) -> None:
        self.store = store
        self.hits = 0
        self.misses = 0

    @staticmethod
    def key(mesh: Mesh, template: Mesh, prototypes: Sequence[Mesh],
            params: FitParams | dict | None) -> str:
        p = FitParams.model_validate(params or {}).model_dump(mode="json")
        doc = [mesh.geometry_hash, template.geometry_hash,
               [m.geometry_hash for m in prototypes], p, __version__, ALGORITHM]
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:40]

    def get_or_fit(
        self, mesh: Mesh, template: Mesh, prototypes: Sequence[Mesh],
        params: FitParams | dict | None = None, progress: Progress | None = None,
    ) -> tuple[Mesh, dict[str, Any]]:
        """The fitted mesh (named ``<input>-fitted``) and its report dict."""
        entry = f"fit/{self.key(mesh, template, prototypes, params)}.json"
        if self.store.exists(entry):
            doc = json.loads(self.store.get_bytes(entry))
            try:
                fitted = get_mesh(self.store, doc["mesh_key"])
            except KeyError:
                fitted = None  # the blob was lost: fit again
            if fitted is not None:
                self.hits += 1
                if progress:
                    progress(1.0, "fit (cached)")
                # with_vertices: the template's surface, stored with the blob, comes along
                return fitted.with_vertices(fitted.vertices, f"{mesh.name}-fitted"), doc["report"]
        self.misses += 1
        result = fit_mesh(mesh, template, prototypes, params, progress)
        report = result.report.to_dict()
        self.store.put_bytes(entry, json.dumps(
            {"mesh_key": put_mesh(self.store, result.mesh), "report": report}).encode())
        return result.mesh, report
