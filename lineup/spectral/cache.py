"""Content-addressed cache of eigenbases over an :class:`~lineup.store.ArtifactStore`.

Key: ``(geometry hash, laplacian kind, mass kind, k, code version)``
(:func:`lineup.spectral.basis.basis_key`; the combinatorial basis is keyed by the
topology id, so one file serves a whole family). The value is an uncompressed
``.npz`` with

* ``eigenvectors``: float32 ``(n, k)`` -- half the size of float64, and enough for
  mixing: float32 rounding is a relative 6e-8 per entry, which moves a reconstruction
  by about 1e-7 of the bounding-box diagonal and ``E^T M E`` by ~1e-6 from ``I``
  (tested in ``tests/lineup/spectral/test_cache.py``);
* ``eigenvalues`` and ``mass``: float64 (small, and the fast route needs exact mass);
* ``meta``: JSON with the provenance fields of :class:`~lineup.spectral.basis.Basis`.

A hit is one file read and an ``np.load``. A request for ``k`` modes is also served
by a stored basis with more modes (truncated), so computing 3000 modes once also
answers every smaller request. Counters ``hits`` / ``misses`` say what happened.
"""

from __future__ import annotations

import io
import json
import re
import threading
from pathlib import Path
from typing import Any

import numpy as np

from ..store import ArtifactStore, open_store
from .basis import CODE_VERSION, Basis, Progress, Solver, basis_key, compute_basis

_K_RE = re.compile(r"-k(\d+)-v")


def encode_basis(basis: Basis) -> bytes:
    """Serialise ``basis`` to ``.npz`` bytes (float32 eigenvectors)."""
    meta = {
        "laplacian": basis.laplacian,
        "mass_kind": basis.mass_kind,
        "key": basis.key,
        "n": basis.n,
        "n_modes": basis.n_modes,
        "topology_id": basis.topology_id,
        "solver": basis.solver,
        "seconds": basis.seconds,
        "code_version": CODE_VERSION,
    }
    buf = io.BytesIO()
    np.savez(
        buf,
        eigenvectors=np.ascontiguousarray(basis.eigenvectors, dtype=np.float32),
        eigenvalues=np.asarray(basis.eigenvalues, dtype=np.float64),
        mass=np.asarray(basis.mass, dtype=np.float64),
        meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
    )
    return buf.getvalue()


def decode_basis(data: bytes) -> Basis:
    """Inverse of :func:`encode_basis`."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        meta = json.loads(bytes(z["meta"]).decode())
        return Basis(
            eigenvalues=z["eigenvalues"],
            eigenvectors=z["eigenvectors"],
            mass=z["mass"],
            laplacian=meta["laplacian"],
            mass_kind=meta["mass_kind"],
            key=meta["key"],
            n=int(meta["n"]),
            n_modes=int(meta.get("n_modes", 0)),
            topology_id=meta.get("topology_id", ""),
            solver=meta.get("solver", ""),
            seconds=float(meta.get("seconds", 0.0)),
        )


class BasisCache:
    """Eigenbases stored under ``<prefix>/<key>.npz`` in an artifact store.

    Parameters
    ----------
    store
        An :class:`ArtifactStore`, a directory / URL for :func:`open_store`, or
        ``None`` for ``$LINEUP_CACHE_DIR`` (or the per-user default).
    prefix
        Key prefix inside the store.
    """

    def __init__(self, store: ArtifactStore | str | Path | None = None, prefix: str = "bases"):
        self.store = store if isinstance(store, ArtifactStore) else open_store(store)
        self.prefix = prefix.strip("/")
        self.hits = 0
        self.misses = 0
        self._lock = threading.Lock()

    def _key(self, basis_key_: str) -> str:
        return f"{self.prefix}/{basis_key_}.npz"

    def _candidates(self, mesh: Any, k: int, laplacian: str, mass: str) -> list[tuple[int, str]]:
        """Stored keys of the same mesh/operator with ``>= k`` modes, smallest first."""
        stem = basis_key(mesh, k, laplacian, mass)
        head = stem[: stem.rindex("-k")]
        found = []
        for key in self.store.list(f"{self.prefix}/"):
            name = key.rsplit("/", 1)[-1]
            if not name.startswith(head + "-k") or not name.endswith(f"-v{CODE_VERSION}.npz"):
                continue
            m = _K_RE.search(name[len(head) :])
            if m and int(m.group(1)) >= k:
                found.append((int(m.group(1)), key))
        return sorted(found)

    def get(
        self, mesh: Any, k: int, laplacian: str = "cotangent", mass: str = "voronoi"
    ) -> Basis | None:
        """The cached basis of ``mesh`` with ``k`` modes (truncated from a larger one)."""
        exact = self._key(basis_key(mesh, k, laplacian, mass))
        if self.store.exists(exact):
            keys = [exact]
        else:
            keys = [key for _, key in self._candidates(mesh, k, laplacian, mass)]
        for key in keys:
            try:
                basis = decode_basis(self.store.get_bytes(key))
            except (KeyError, ValueError, OSError):
                continue  # vanished or torn: treat as a miss
            if basis.n != mesh.n_vertices or basis.k < k:
                continue
            with self._lock:
                self.hits += 1
            return basis if basis.k == k else basis.truncated(k)
        with self._lock:
            self.misses += 1
        return None

    def put(self, basis: Basis) -> str:
        """Store ``basis`` under its key; returns the store key."""
        key = self._key(basis.key)
        self.store.put_bytes(key, encode_basis(basis))
        return key

    def get_or_compute(
        self,
        mesh: Any,
        k: int,
        laplacian: str = "cotangent",
        mass: str = "voronoi",
        *,
        solver: Solver = "auto",
        progress: Progress | None = None,
    ) -> Basis:
        """A hit, or a solve that is stored before it is returned.

        On a miss the *stored* (float32) version is returned too, so the first call and
        every later hit give bit-identical mixes.
        """
        hit = self.get(mesh, k, laplacian, mass)
        if hit is not None:
            if progress:
                progress(1.0, "basis from cache")
            return hit
        basis = compute_basis(
            mesh, k, laplacian=laplacian, mass=mass, solver=solver, progress=progress
        )
        data = encode_basis(basis)
        self.store.put_bytes(self._key(basis.key), data)
        return decode_basis(data)

    def get_meta(self, name: str) -> dict[str, Any] | None:
        """A small JSON record stored with :meth:`put_meta` (filter parameters)."""
        try:
            data = self.store.get_bytes(f"{self.prefix}/meta/{name}-v{CODE_VERSION}.json")
            return json.loads(data)
        except (KeyError, ValueError, OSError):
            return None

    def put_meta(self, name: str, record: dict[str, Any]) -> None:
        """Store a small JSON record (keyed like bases; versioned by CODE_VERSION)."""
        key = f"{self.prefix}/meta/{name}-v{CODE_VERSION}.json"
        self.store.put_bytes(key, json.dumps(record).encode())

    def stats(self) -> dict[str, int]:
        return {"hits": self.hits, "misses": self.misses}

    def __repr__(self) -> str:
        return f"BasisCache({self.store!r}, hits={self.hits}, misses={self.misses})"
