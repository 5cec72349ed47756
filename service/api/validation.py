"""Checks a job request must pass before anything is queued.

Spectral mixing pairs vertex ``i`` of one mesh with vertex ``i`` of another, so every
mesh of a mix or line-up must have the same connectivity (the same
:attr:`lineup.meshio.Mesh.topology_id`); and a band of mode indices must start inside
the spectrum ``[0, n)`` of the mesh (``n`` = referenced vertices). Both are answered
with 422 problems *before* a job record or a task exists.
"""

from __future__ import annotations

from jobs.store import MeshRecord
from lineup.errors import BandError, TopologyMismatchError
from lineup.spectral.weights import MixWeights


def spectrum_size(rec: MeshRecord) -> int:
    """Number of modes of a mesh's spectrum: its referenced vertices."""
    return max(1, rec.n_vertices - int(rec.report.get("unreferenced_vertices", 0)))


def check_same_topology(reference: MeshRecord, what: str, others: dict[str, MeshRecord]) -> None:
    """422 ``topology-mismatch`` naming both topology ids for the first mismatching mesh."""
    for label, rec in others.items():
        if rec.topology_id != reference.topology_id:
            raise TopologyMismatchError(
                f"{what} mesh {reference.id!r} has topology {reference.topology_id} "
                f"({reference.n_vertices} vertices, {reference.n_faces} faces) but {label} "
                f"{rec.id!r} has topology {rec.topology_id} ({rec.n_vertices} vertices, "
                f"{rec.n_faces} faces); spectral mixing needs meshes with the same "
                "connectivity (same vertex count, vertex order and faces)",
                expected_topology_id=reference.topology_id,
                actual_topology_id=rec.topology_id,
                mesh_id=rec.id,
            )


def check_bands(weights: MixWeights, n: int) -> None:
    """422 ``invalid-band`` when a band or weight array does not fit ``n`` modes."""
    weights.content(n)
    weights.style(n)


def check_k(k: int, n: int) -> None:
    if k > n:
        raise BandError(
            f"k={k} eigenpairs requested but the mesh has only {n} vertices (modes)",
            code="invalid-k",
            limit=n,
        )
