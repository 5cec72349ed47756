"""Every job kind end to end through a real worker, with the real library.

Small meshes (an icosphere family of 642 vertices, one connectivity) keep the
eigensolves short; the spectral identities themselves are tested in tests/lineup.
Here: the worker computes exactly what the library computes in-process, writes GLBs
that pass the Khronos validator, reuses cached bases, and turns the library's input
errors into ``input`` problems.
"""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
import trimesh

from jobs import metrics
from jobs.catalog import create_prototype_set, ensure_builtin, register_mesh
from jobs.config import Settings
from jobs.dispatch import submit
from jobs.queue import queue_redis_keys
from jobs.runtime import get_job_store, get_store
from jobs.store import BUILTIN_SET, BUILTIN_TENANT, JobRecord, JobStatus, JobStore, wait_for
from lineup.glb_parts import PART_SUFFIX, read_member_glb
from lineup.meshio import Mesh, load_mesh
from lineup.store import put_mesh
from tests.gltf_validator import assert_valid_glb, require_validator
from tests.queue_fixtures import make_settings

pytestmark = pytest.mark.integration

TENANT = "tenant-h"
WEIGHTS = {"content_band": [0, 20], "style_band": [20, None]}


def _sphere() -> tuple[np.ndarray, np.ndarray]:
    s = trimesh.creation.icosphere(subdivisions=3)
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)


@pytest.fixture(scope="module")
def family() -> dict[str, Mesh]:
    V, F = _sphere()
    rng = np.random.default_rng(7)
    out = {
        "round": Mesh(V * [1.0, 1.0, 1.0], F, "round"),
        "long": Mesh(V * [2.0, 0.8, 0.9], F, "long"),
        "tall": Mesh(V * [1.0, 1.6, 0.8], F, "tall"),
    }
    # the style: a sphere with fine bumps (high frequencies to transfer)
    bumps = 1.0 + 0.04 * np.sin(9 * V[:, 0]) * np.cos(7 * V[:, 1]) + 0.01 * rng.standard_normal(
        len(V)
    )
    out["style"] = Mesh(V * bumps[:, None], F, "style")
    return out


@pytest.fixture(scope="module")
def catalog(family: dict[str, Mesh], jobs: JobStore, wsettings: Settings) -> dict[str, object]:
    store = get_store(wsettings)
    return {n: register_mesh(jobs, store, TENANT, m, n) for n, m in family.items()}


def test_prototype_set_then_lineup(
    worker: subprocess.Popen[bytes], jobs: JobStore, wsettings: Settings,
    family: dict[str, Mesh], catalog: dict[str, object],
) -> None:
    protos = {n: catalog[n] for n in ("round", "long", "tall")}
    pset, job = create_prototype_set(jobs, TENANT, "spheres", protos, wsettings)  # type: ignore[arg-type]
    assert job is not None and pset.basis_status == "queued"
    done = wait_for(jobs, job.id, timeout=90)
    assert done.status is JobStatus.succeeded, done.error
    bases = done.result["bases"]
    assert set(bases) == {"round", "long", "tall"}
    for b in bases.values():
        ev = b["eigenvalues_head"]
        assert b["k"] == wsettings.prototype_basis_k and abs(ev[0]) < 1e-8
        assert all(x <= y + 1e-12 for x, y in zip(ev, ev[1:], strict=False))
    got = jobs.get_prototype_set("spheres", TENANT)
    assert got is not None and got.basis_status == "ready" and got.basis_job_id == job.id

    before = jobs.counters(metrics.BASIS_CACHE).get("hit", 0)
    rec = JobRecord(
        tenant=TENANT, kind="lineup",
        params={"weights": WEIGHTS, "method": "spectral", "route": "exact"},
        inputs={"style": catalog["style"].key,  # type: ignore[attr-defined]
                "prototypes": {n: m.key for n, m in protos.items()}},  # type: ignore[attr-defined]
    )
    out = wait_for(jobs, submit(jobs, rec, wsettings).id, timeout=90)
    assert out.status is JobStatus.succeeded, out.error
    # the prototypes' bases came from the prototype-set job (truncated 100 -> 20 modes)
    assert out.result["basis_cache"]["hits"] >= 3
    assert jobs.counters(metrics.BASIS_CACHE)["hit"] >= before + 3
    # the job's result says which route ran (exact asked: exact, no estimate needed)
    assert out.result["route_info"] == {"route": "exact", "reason": "requested",
                                        "error_estimate": 0.0}

    # what the worker stored is what the library computes here, member by member
    from lineup.spectral.cache import BasisCache
    from lineup.spectral.lineup import style_lineup

    store = get_store(wsettings)
    ref = style_lineup(
        family["style"], {n: family[n] for n in protos}, WEIGHTS, method="spectral",
        solver="exact", cache=BasisCache(store),
    )
    assert list(out.result["members"]) == ["round", "long", "tall"]
    for member in ref:
        key = out.result["members"][member.name]
        assert key.endswith(PART_SUFFIX)  # a part of the line-up GLB, not a copy
        glb = read_member_glb(store, key)
        mesh = load_mesh(glb, "glb")
        np.testing.assert_allclose(mesh.vertices, member.mesh.vertices, atol=1e-5)
        assert np.array_equal(mesh.faces, family["round"].faces)
    whole = store.get_bytes(out.result["glb"])
    require_validator()
    assert_valid_glb(whole)
    assert_valid_glb(read_member_glb(store, out.result["members"]["round"]))


def test_mix_and_basis_jobs(
    worker: subprocess.Popen[bytes], jobs: JobStore, wsettings: Settings,
    family: dict[str, Mesh], catalog: dict[str, object],
) -> None:
    from lineup.spectral.cache import BasisCache
    from lineup.spectral.mixing import mix

    rec = JobRecord(
        tenant=TENANT, kind="mix", params={"weights": WEIGHTS},
        inputs={"content": catalog["long"].key, "style": catalog["style"].key},  # type: ignore[attr-defined]
    )
    out = wait_for(jobs, submit(jobs, rec, wsettings).id, timeout=90)
    assert out.status is JobStatus.succeeded, out.error
    store = get_store(wsettings)
    V = mix(family["long"], family["style"], WEIGHTS, cache=BasisCache(store))
    got = load_mesh(store.get_bytes(out.result["glb"]), "glb")
    np.testing.assert_allclose(got.vertices, V, atol=1e-5)
    # the default solver is auto; these bands need no polynomial, so it solved exactly
    assert out.result["route_info"]["route"] == "exact"

    basis = JobRecord(tenant=TENANT, kind="basis", params={"k": 30},
                      inputs={"mesh": catalog["style"].key})  # type: ignore[attr-defined]
    b = wait_for(jobs, submit(jobs, basis, wsettings).id, timeout=90)
    assert b.status is JobStatus.succeeded, b.error
    assert b.result["basis"]["k"] == 30 and abs(b.result["basis"]["eigenvalues_head"][0]) < 1e-8


def test_library_input_errors_become_input_problems(
    worker: subprocess.Popen[bytes], jobs: JobStore, wsettings: Settings,
    catalog: dict[str, object],
) -> None:
    n = catalog["style"].n_vertices  # type: ignore[attr-defined]
    too_many = JobRecord(tenant=TENANT, kind="basis", params={"k": n + 5},
                         inputs={"mesh": catalog["style"].key})  # type: ignore[attr-defined]
    bad_weights = JobRecord(
        tenant=TENANT, kind="mix", params={"weights": {"content_band": [50, 10]}},
        inputs={"content": catalog["long"].key, "style": catalog["style"].key},  # type: ignore[attr-defined]
    )
    # a mesh that is stored but broken (NaN coordinates), as if written by an old bug
    V, F = _sphere()
    V[3] = np.nan
    broken_key = put_mesh(get_store(wsettings), Mesh(V, F, "broken"))
    broken = JobRecord(tenant=TENANT, kind="basis", params={"k": 10}, inputs={"mesh": broken_key})
    ids = [submit(jobs, r, wsettings, use_cache=False).id for r in (too_many, bad_weights, broken)]
    for job_id in ids:
        rec = wait_for(jobs, job_id, timeout=60)
        assert rec.status is JobStatus.failed and rec.error is not None
        assert rec.error["status"] in (413, 422)
        assert rec.error["kind"] == "input", rec.error
    assert worker.poll() is None


def test_stylization_job(
    worker: subprocess.Popen[bytes], jobs: JobStore, wsettings: Settings,
    family: dict[str, Mesh], catalog: dict[str, object],
) -> None:
    """Two content meshes, one built-in style: a line-up GLB, the loss curve, metrics."""
    from lineup.neural.meshnet import WEIGHTS_DIR

    if not (WEIGHTS_DIR / "meshnet.json").is_file():
        pytest.skip("the trained MeshNet weights are not in the package yet")
    rec = JobRecord(
        tenant=TENANT, kind="stylization",
        params={"style": "cube", "iterations": 3, "target_faces": 300},
        inputs={"content": {"round": catalog["round"].key, "tall": catalog["tall"].key},  # type: ignore[attr-defined]
                "style": None},
    )
    out = wait_for(jobs, submit(jobs, rec, wsettings).id, timeout=120)
    assert out.status is JobStatus.succeeded, out.error
    store = get_store(wsettings)
    import json

    losses = json.loads(store.get_bytes(out.result["losses"]))
    assert set(losses) == {"round", "tall"}
    assert [r["iteration"] for r in losses["tall"]] == [0, 1, 2]
    assert store.get_bytes(out.result["losses_png"])[:8] == b"\x89PNG\r\n\x1a\n"
    assert set(out.result["members"]) == {"round", "tall"}
    assert "style_loss_reduction" in out.result["metrics"]["tall"]
    # the per-step time bench/service_step.py reads, and the pool process's torch under
    # the thread policy (inter-op 1; torch's own default is one per core)
    tall = out.result["metrics"]["tall"]
    assert tall["step_seconds"] > 0 and tall["torch_threads"]["inter_op"] == 1
    # each result is on its content's own vertices and faces (not the working mesh)
    for name in ("round", "tall"):
        m = out.result["metrics"][name]
        assert m["output_vertices"] == family[name].n_vertices
        assert m["output_faces"] == family[name].n_faces
        assert m["preset"] == "balanced" and m["flipped_faces"] == 0
    require_validator()
    assert_valid_glb(store.get_bytes(out.result["glb"]))


def test_cubic_stylization_job(
    worker: subprocess.Popen[bytes], jobs: JobStore, wsettings: Settings,
    family: dict[str, Mesh], catalog: dict[str, object],
) -> None:
    """method cubic: no network, the content's own vertex order, the energy curve."""
    from lineup.meshio import load_scene_meshes

    rec = JobRecord(
        tenant=TENANT, kind="stylization",
        params={"style": "cube", "method": "cubic", "cubeness": 0.4, "iterations": 5},
        inputs={"content": {"round": catalog["round"].key}, "style": None},  # type: ignore[attr-defined]
    )
    out = wait_for(jobs, submit(jobs, rec, wsettings).id, timeout=120)
    assert out.status is JobStatus.succeeded, out.error
    store = get_store(wsettings)
    import json

    m = out.result["metrics"]["round"]
    assert m["method"] == "cubic" and m["cubeness_weight"] == 0.4
    assert m["normal_l1"] < m["normal_l1_content"]
    curve = json.loads(store.get_bytes(out.result["losses"]))["round"]
    assert [r["iteration"] for r in curve] == [0, 1, 2, 3, 4]
    (got,) = load_scene_meshes(store.get_bytes(out.result["glb"]), "glb").values()
    assert got.n_vertices == family["round"].n_vertices
    np.testing.assert_array_equal(got.faces, family["round"].faces)


def test_builtin_registration_is_idempotent(tmp_path: object, redis_up: None) -> None:
    s = make_settings(tmp_path, "-builtin").model_copy(update={"register_builtin": True})  # type: ignore[arg-type]
    jobs = get_job_store(s)
    try:
        pset = ensure_builtin(s)
        assert pset is not None and pset.name == BUILTIN_SET and pset.builtin
        assert set(pset.members) == {"compact", "sedan", "suv", "sport", "van"}
        job = jobs.get(pset.basis_job_id)  # type: ignore[arg-type]
        assert job is not None and job.kind == "prototype-set" and job.status is JobStatus.queued
        # sized as any job: the worker caps it at its memory estimate, the quota charges it
        from jobs.budget import memory_estimate
        from jobs.estimates import estimate

        n, params = 6082, {**job.params, "k": s.prototype_basis_k}
        assert job.estimate_s == pytest.approx(
            estimate("prototype-set", params, n, members=5).seconds, abs=1e-3)
        assert job.memory_estimate_bytes == memory_estimate(
            "prototype-set", params, n, members=5).bytes
        # visible to every tenant, with its meshes
        seen = jobs.get_prototype_set(BUILTIN_SET, "anyone")
        assert seen is not None and seen.basis_job_id == job.id
        assert jobs.get_mesh(pset.members["sedan"], "anyone") is not None
        assert len(jobs.list_meshes(BUILTIN_TENANT)) >= 5
        # the second start neither re-registers nor queues a second basis job
        again = ensure_builtin(s)
        assert again is not None and again.basis_job_id == job.id
        keys = queue_redis_keys(s, s.queue_spectral)
        waiting = jobs.r.zcard(jobs.keys.pending("spectral", job.tenant))  # no worker yet
        assert sum(jobs.r.llen(k) for k in keys) + waiting == 1
    finally:
        jobs.purge_namespace()


def test_reporter_maps_sub_ranges_throttles_and_cancels(jobs: JobStore) -> None:
    from worker.runner import JobCanceled, Reporter

    rec = jobs.create(JobRecord(tenant=TENANT, kind="basis"))
    jobs.mark_running(rec.id)
    part = Reporter(jobs, rec.id, min_interval=0).part(0.5, 1.0).part(0.0, 0.5, prefix="b: ")
    part(0.5, "solve", {"i": 1})
    got = jobs.get(rec.id)
    # [0.5, 1] then its first half: [0.5, 0.75]; halfway is 0.625
    assert got is not None and got.progress == pytest.approx(0.625)
    assert (got.stage, got.info) == ("b: solve", {"i": 1})
    slow = Reporter(jobs, rec.id, min_interval=60)
    slow(0.1, "s1")
    slow(0.2, "s1")  # same stage within min_interval: not written
    assert jobs.get(rec.id).progress == pytest.approx(0.1)  # type: ignore[union-attr]
    slow(0.3, "s2")  # a new stage always is
    assert jobs.get(rec.id).stage == "s2"  # type: ignore[union-attr]
    jobs.request_cancel(rec.id)
    with pytest.raises(JobCanceled):
        part(0.9, "next")


def test_handlers_work_on_an_fsspec_store(
    jobs: JobStore, wsettings: Settings, family: dict[str, Mesh]
) -> None:
    """The same handler code on FsspecStore (what s3:// / MinIO uses), here memory://,
    run in this process (a memory file system is not shared with worker processes)."""
    from lineup.store import FsspecStore
    from worker.runner import run_job

    s = wsettings.model_copy(update={"store_url": "memory://lineup-test-bucket/a"})
    store = get_store(s)
    assert isinstance(store, FsspecStore)
    mesh = register_mesh(jobs, store, TENANT, family["tall"], "tall")
    rec = jobs.create(JobRecord(tenant=TENANT, kind="basis", params={"k": 12},
                                inputs={"mesh": mesh.key}))
    assert run_job(rec.id, s) == {"status": "succeeded"}
    done = jobs.get(rec.id)
    assert done is not None and done.result["basis"]["k"] == 12
    blob = f"bases/{done.result['basis']['key']}.npy"
    assert store.exists(blob)
    # the session's local directory store never saw it
    assert not get_store(wsettings).exists(blob)


@pytest.mark.slow
@pytest.mark.parametrize("family", ["nested", "permuted"])
def test_large_family_runs_on_its_coarse_level(
    worker: subprocess.Popen[bytes], jobs: JobStore, wsettings: Settings, family: str,
) -> None:
    """Prototype set -> line-up for the built-in cars subdivided once (24322 vertices).

    ``nested``: the prototype-set job caches the bases of the detected 6082-vertex base
    level. ``permuted``: the same meshes with their vertex order permuted are no
    detected subdivision; the prototype-set job builds a decimated level and stores it
    in the cache, and the line-up job -- and this test process, through the library --
    read that level back. Either way the line-up mixes there (default solver auto, the
    paper's bands) and prolongates: only the style's basis is computed, and the
    members equal the library's.
    """
    from lineup import cars
    from lineup.mesh import Mesh
    from lineup.spectral import MixWeights, multilevel
    from lineup.spectral.cache import BasisCache
    from lineup.spectral.lineup import style_lineup

    store = get_store(wsettings)
    fam = {n: multilevel.subdivide(m, name=n) for n, m in cars.prototype_family().items()}
    style = multilevel.subdivide(cars.car("rally"), name="rally")
    if family == "permuted":
        perm = np.random.default_rng(13).permutation(style.n_vertices)
        inv = np.argsort(perm)
        fam = {n: Mesh(m.vertices[perm], inv[m.faces], n) for n, m in fam.items()}
        style = Mesh(style.vertices[perm], inv[style.faces], "rally")
    recs = {n: register_mesh(jobs, store, TENANT, m, n) for n, m in fam.items()}
    srec = register_mesh(jobs, store, TENANT, style, "rally")
    _, job = create_prototype_set(jobs, TENANT, f"cars-24k-{family}", recs, wsettings)  # type: ignore[arg-type]
    assert job is not None
    done = wait_for(jobs, job.id, timeout=180)
    assert done.status is JobStatus.succeeded, done.error
    # the level as any other process sees it: read from the store the worker wrote
    # (a detected subdivision level too: stored by connectivity, read without detecting)
    stored = BasisCache(store).get_mapped(
        multilevel.subdivision_level_name(style.topology_id, 6082))
    assert (stored is not None) == (family == "nested")
    level = multilevel.level_for(style, MixWeights(), style.n_vertices, BasisCache(store))
    assert level is not None
    assert level.kind == ("subdivision" if family == "nested" else "decimated")
    assert {b["n"] for b in done.result["bases"].values()} == {level.coarse.n_vertices}
    # the set's job calibrated the fast route's start degree on the family, as
    # prepare_prototypes does (before, the first line-up's style set it: a hard one
    # made every later line-up start high)
    cache = BasisCache(store)
    starts = [k for k in store.list(f"{cache.prefix}/meta/")
              if f"{level.coarse.topology_id}-" in k and "-start-degree" in k]
    assert len(starts) == 1
    calibrated = json.loads(store.get_bytes(starts[0]))["degree"]
    rec = JobRecord(
        tenant=TENANT, kind="lineup", params={"method": "spectral"},
        inputs={"style": srec.key, "prototypes": {n: r.key for n, r in recs.items()}},  # type: ignore[attr-defined]
    )
    out = wait_for(jobs, submit(jobs, rec, wsettings).id, timeout=180)
    assert out.status is JobStatus.succeeded, out.error
    route = out.result["route_info"]
    assert out.info["route_info"] == route  # also in the job's info
    assert route["level"] == level.summary()
    if family == "nested":
        assert route["level"] == {"vertices": 6082, "levels_up": 1, "kind": "subdivision"}
    assert route["route"] == "fast" and route["error_estimate"] <= route["route_tolerance"]
    assert route["degree"] >= calibrated  # started there (climbs only if it must)
    assert out.result["basis_cache"]["misses"] == 1  # the style's own basis only
    ref = style_lineup(style, fam, cache=BasisCache(store))
    for member in ref[:2]:
        got = load_mesh(read_member_glb(store, out.result["members"][member.name]), "glb")
        assert got.n_vertices == style.n_vertices
        np.testing.assert_allclose(got.vertices, member.mesh.vertices,
                                   atol=1e-5 * member.mesh.diagonal)


def test_a_basis_job_of_a_large_family_member_is_its_coarse_levels(
    worker: subprocess.Popen[bytes], jobs: JobStore, wsettings: Settings,
) -> None:
    """``level: auto`` (the default): the basis of the level that a preview whose bands
    end at k re-mixes on, i.e. the one its 409 asks for, equal to the library's basis
    of the restricted mesh; ``level: fine``: the mesh itself."""
    from lineup import cars
    from lineup.spectral import multilevel
    from lineup.spectral.basis import compute_basis

    store = get_store(wsettings)
    fine = multilevel.subdivide(cars.car("rally"), name="rally")
    rec = register_mesh(jobs, store, TENANT, fine, "rally-24k")
    level = multilevel.coarse_level(fine, multilevel.COARSE_MIN_MODES_RATIO * 20)
    assert level is not None and level.coarse.n_vertices == 6082
    got = {}
    for which in ("auto", "fine"):
        job = JobRecord(tenant=TENANT, kind="basis", params={"k": 20, "level": which},
                        inputs={"mesh": rec.key})  # type: ignore[attr-defined]
        got[which] = wait_for(jobs, submit(jobs, job, wsettings).id, timeout=180)
        assert got[which].status is JobStatus.succeeded, got[which].error
    auto, fine_b = got["auto"].result["basis"], got["fine"].result["basis"]
    assert auto["n"] == 6082 and auto["level"] == {"vertices": 6082, "levels_up": 1,
                                                   "kind": "subdivision"}
    assert fine_b["n"] == fine.n_vertices and "level" not in fine_b
    ref = compute_basis(level.restrict(fine), 20)
    np.testing.assert_allclose(auto["eigenvalues_head"], ref.eigenvalues[:10], rtol=1e-6,
                               atol=1e-9)
