"""The stored form of a mesh (lineup.store.encode_mesh): exact and compact."""

from __future__ import annotations

import io

import numpy as np
import trimesh

from lineup.mesh import Mesh
from lineup.store import decode_mesh, encode_mesh


def _instanced(copies: int = 40) -> Mesh:
    car = trimesh.creation.icosphere(subdivisions=3)
    V0, F0 = np.asarray(car.vertices), np.asarray(car.faces)
    rng = np.random.default_rng(1)
    Vs, Fs = [], []
    for k in range(copies):
        R = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3]
        Vs.append(V0 @ R.T + rng.random(3) * 10)
        Fs.append(F0 + k * len(V0))
    return Mesh(np.vstack(Vs), np.vstack(Fs), "scene")


def _same(a: Mesh, b: Mesh) -> None:
    assert b.vertices.dtype == np.float64 and b.faces.dtype == np.int64
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert a.geometry_hash == b.geometry_hash and b.name == a.name


def test_float64_scene_is_exact_and_smaller_than_decoded() -> None:
    m = _instanced()
    blob = encode_mesh(m)
    _same(m, decode_mesh(blob))
    assert len(blob) < 0.6 * (m.vertices.nbytes + m.faces.nbytes)


def test_float32_exact_vertices_are_stored_as_float32() -> None:
    m = _instanced()
    m32 = Mesh(m.vertices.astype(np.float32).astype(np.float64), m.faces, "f32")
    blob = encode_mesh(m32)
    _same(m32, decode_mesh(blob))
    assert len(blob) < 0.7 * len(encode_mesh(m))


def test_layout_1_blobs_still_read() -> None:
    m = _instanced(2)
    buf = io.BytesIO()
    np.savez(buf, vertices=m.vertices, faces=m.faces, name=np.array(m.name))
    _same(m, decode_mesh(buf.getvalue()))
