"""The artifact store: one interface, a local directory and S3-compatible object storage.

The S3 tests run s3fs against moto's S3 server (a real HTTP endpoint on 127.0.0.1), the
same code path as MinIO in docker-compose.yml.
"""

from __future__ import annotations

import os
import threading
import uuid
from pathlib import Path

import numpy as np
import pytest

from lineup.mesh import Mesh
from lineup.store import (
    ArtifactStore,
    FsspecStore,
    LocalStore,
    check_key,
    get_mesh,
    mesh_key,
    open_store,
    put_mesh,
)
from lineup_server.embedded import free_port


def _tetra() -> Mesh:
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return Mesh(v, f, "tetra")


def _contract(store: ArtifactStore) -> None:
    """What every back end must do (shared by all store tests)."""
    assert not store.exists("a/b.bin")
    with pytest.raises(KeyError):
        store.get_bytes("a/b.bin")
    store.put_bytes("a/b.bin", b"one")
    store.put_bytes("a/b.bin", b"two")  # replaced whole
    store.put_bytes("a/c/d.bin", b"\x00" * 1000)
    assert store.get_bytes("a/b.bin") == b"two"
    assert store.exists("a/b.bin")
    assert sorted(store.list("a")) == ["a/b.bin", "a/c/d.bin"]
    store.delete("a/b.bin")
    store.delete("a/b.bin")  # deleting twice is fine
    assert not store.exists("a/b.bin")
    assert store.ping()
    mesh = _tetra()
    key = put_mesh(store, mesh)
    assert key == mesh_key(mesh.geometry_hash)
    back = get_mesh(store, key)
    # exact: float64 positions and the face array survive bit for bit
    assert np.array_equal(back.vertices, mesh.vertices)
    assert np.array_equal(back.faces, mesh.faces)
    assert back.topology_id == mesh.topology_id and back.name == "tetra"
    # an assembly's bodies travel with it (the fit of the stored mesh names them)
    runs = [{"name": "door", "faces": 1}, {"name": "roof", "faces": 3}]
    moved = Mesh(mesh.vertices + 1.0, mesh.faces, "tetra", {"bodies": runs})
    assert get_mesh(store, put_mesh(store, moved)).metadata == {"bodies": runs}
    assert back.metadata == {}


@pytest.mark.parametrize(
    "key", ["../etc/passwd", "/abs", "a/../../b", "", "a//b", "a/.hidden", "sp ace", "a\\b"]
)
def test_keys_that_could_escape_the_store_are_refused(key: str) -> None:
    with pytest.raises(ValueError):
        check_key(key)


def test_local_store(tmp_path: Path) -> None:
    store = LocalStore(tmp_path / "s")
    _contract(store)
    # nothing outside the root was written, no temporary files were left behind
    assert all(p.is_relative_to(tmp_path / "s") for p in tmp_path.rglob("*"))
    assert not [p for p in (tmp_path / "s").rglob(".tmp-*")]


def test_local_store_writes_are_atomic_for_concurrent_readers(tmp_path: Path) -> None:
    # a reader must see one whole version or the other, never a torn mix
    store = LocalStore(tmp_path)
    a, b = b"a" * 2_000_000, b"b" * 2_000_000
    store.put_bytes("blob", a)
    seen: set[bytes] = set()
    stop = threading.Event()

    def read() -> None:
        while not stop.is_set():
            data = store.get_bytes("blob")
            seen.add(data[:1] + data[-1:] + bytes([len(set(data))]))

    t = threading.Thread(target=read)
    t.start()
    for i in range(30):
        store.put_bytes("blob", a if i % 2 else b)
    stop.set()
    t.join()
    assert seen <= {b"aa\x01", b"bb\x01"}


def test_memory_fsspec_store() -> None:
    _contract(FsspecStore(f"memory://lineup-{uuid.uuid4().hex}"))


def test_open_store_picks_the_back_end(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert isinstance(open_store(tmp_path), LocalStore)
    assert isinstance(open_store(f"file://{tmp_path}"), LocalStore)
    assert isinstance(open_store("memory://x"), FsspecStore)
    monkeypatch.setenv("LINEUP_CACHE_DIR", str(tmp_path / "env"))
    store = open_store()
    assert isinstance(store, LocalStore) and store.root == (tmp_path / "env").resolve()


@pytest.fixture(scope="module")
def s3_endpoint() -> str:
    pytest.importorskip("s3fs")
    server_mod = pytest.importorskip("moto.server")
    port = free_port()
    server = server_mod.ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.stop()


def test_s3_store_through_s3fs(s3_endpoint: str, monkeypatch: pytest.MonkeyPatch) -> None:
    import s3fs

    monkeypatch.setenv("AWS_ACCESS_KEY_ID", "test")
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", "test")
    monkeypatch.setenv("AWS_DEFAULT_REGION", "us-east-1")
    bucket = f"lineup-{uuid.uuid4().hex[:8]}"
    fs = s3fs.S3FileSystem(client_kwargs={"endpoint_url": s3_endpoint}, skip_instance_cache=True)
    fs.mkdir(bucket)
    store = FsspecStore(
        f"s3://{bucket}/prefix",
        client_kwargs={"endpoint_url": s3_endpoint},
        skip_instance_cache=True,
    )
    _contract(store)
    # the objects really are in the bucket, under the prefix
    assert any(p.startswith(f"{bucket}/prefix/meshes/") for p in fs.find(bucket))


@pytest.mark.parametrize("kind", ["local", "memory"])
def test_delete_prefix_and_age(kind: str, tmp_path: Path) -> None:
    """What artifact expiry needs: a job's result directory goes as a whole, neighbours
    stay; ages are measured from the last write (an mtime set 100 s back reads ~100)."""
    import time

    store = LocalStore(tmp_path) if kind == "local" else open_store(
        f"memory://age-{time.monotonic_ns()}")
    for k in ("results/j_1/lineup.glb", "results/j_1/members/a.glb", "results/j_10/x.glb"):
        store.put_bytes(k, b"x")
    if kind == "local":
        path = tmp_path / "results/j_1/lineup.glb"
        os.utime(path, (time.time() - 100, time.time() - 100))
        assert store.age_seconds("results/j_1/lineup.glb") == pytest.approx(100, abs=5)
    else:
        age = store.age_seconds("results/j_1/lineup.glb")
        assert age is None or 0 <= age < 60
    assert store.age_seconds("results/none.glb") is None
    assert store.delete_prefix("results/j_1") == 2
    assert list(store.list("results/")) == ["results/j_10/x.glb"]
    if kind == "local":
        assert not (tmp_path / "results/j_1").exists()


def test_layout1_mesh_is_memory_mapped_and_layout2_decoded(tmp_path: Path) -> None:
    import io

    from lineup.store import map_mesh

    rng = np.random.default_rng(3)
    mesh = Mesh(rng.normal(size=(50, 3)), rng.integers(0, 50, size=(80, 3)), "m")
    store = LocalStore(tmp_path)
    # layout 1 (np.savez, float64 + int64, uncompressed): mapped where it lies
    old = mesh_key(mesh.geometry_hash)
    buf = io.BytesIO()
    np.savez(buf, vertices=mesh.vertices, faces=mesh.faces, name=np.array(mesh.name))
    store.put_bytes(old, buf.getvalue())
    mapped = get_mesh(store, old)
    decoded = get_mesh(store, old, mmap=False)
    assert isinstance(mapped.vertices.base, np.memmap)  # no bytes read until used
    assert isinstance(map_mesh(store.local_path(old)).faces.base, np.memmap)
    assert not mapped.vertices.flags.writeable and not mapped.faces.flags.writeable
    np.testing.assert_array_equal(mapped.vertices, mesh.vertices)
    np.testing.assert_array_equal(mapped.faces, mesh.faces)
    assert mapped.name == decoded.name == "m"
    assert mapped.geometry_hash == decoded.geometry_hash == mesh.geometry_hash
    # layout 2 (put_mesh now: compact, deflated) cannot be mapped: decoded, exact
    store.delete(old)
    key = put_mesh(store, mesh)
    with pytest.raises((KeyError, ValueError)):
        map_mesh(store.local_path(key))
    got = get_mesh(store, key)
    assert not isinstance(got.vertices.base, np.memmap)
    assert got.geometry_hash == mesh.geometry_hash
    with pytest.raises(KeyError):
        get_mesh(store, mesh_key("0" * 32))


def test_a_family_decodes_its_faces_once(tmp_path: Path) -> None:
    """Layout-2 blobs of one connectivity: equal compressed face bytes give the same
    (read-only) array while one is alive; other faces decode on their own; exact."""
    import gc
    import weakref

    from lineup import store as store_mod

    rng = np.random.default_rng(5)
    faces = rng.integers(0, 60, size=(90, 3))
    a = Mesh(rng.normal(size=(60, 3)), faces, "a")
    b = a.with_vertices(a.vertices * 1.5, name="b")
    c = Mesh(a.vertices, faces[::-1].copy(), "c")
    store = LocalStore(tmp_path)
    keys = [put_mesh(store, m) for m in (a, b, c)]
    ga, gb, gc_ = (get_mesh(store, k) for k in keys)
    assert ga.faces is gb.faces and gc_.faces is not ga.faces
    assert not ga.faces.flags.writeable
    for got, want in ((ga, a), (gb, b), (gc_, c)):
        assert got.geometry_hash == want.geometry_hash
        np.testing.assert_array_equal(got.faces, want.faces)
    shared = weakref.ref(ga.faces)
    key = next(k for k, v in store_mod._FACES.items() if v is ga.faces)
    del ga, gb, gc_, got
    gc.collect()
    assert shared() is None and key not in store_mod._FACES  # held weakly: gone with them
