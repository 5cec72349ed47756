"""Estimates and queue positions in the API's answers (a namespace without workers, so
the jobs stay queued)."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient

from jobs.catalog import add_mesh
from jobs.estimates import FIXED_S, LONG_SECONDS, MIX_MEMBER_S
from lineup.spectral import multilevel
from lineup.spectral.basis import CODE_VERSION, basis_key, predict_seconds
from lineup.spectral.cache import BasisCache
from service.api.sizing import estimates, stored_bases
from tests.service.helpers import A, obj_bytes, sphere_family, upload


def test_queue_positions_count_the_jobs_ahead(idle_client: TestClient,
                                              idle_blobs: list[dict[str, Any]]) -> None:
    mid = idle_blobs[0]["id"]
    answers = [idle_client.post(f"/v1/meshes/{mid}/basis", headers=A, json={"k": k}).json()
               for k in (5, 6, 7)]
    first = answers[0]["queue_position"]
    assert [a["queue_position"] for a in answers] == [first, first + 1, first + 2]
    assert all(a["estimated_seconds"] > 0 and a["estimate_note"] is None for a in answers)
    # canceling the first moves the others up
    idle_client.delete(f"/v1/jobs/{answers[0]['id']}", headers=A)
    again = idle_client.get(f"/v1/jobs/{answers[2]['id']}", headers=A).json()
    assert again["queue_position"] == first + 1
    gone = idle_client.get(f"/v1/jobs/{answers[0]['id']}", headers=A).json()
    assert gone["queue_position"] is None and gone["estimated_seconds"] is None


def test_a_long_request_says_so_up_front(idle_client: TestClient) -> None:
    big = sphere_family(2, subdivisions=5)  # 10242 vertices: the default bands go dense
    ids = []
    for m in big:
        r = upload(idle_client, A, obj_bytes(m), f"big-{m.name}.obj")
        assert r.status_code in (200, 201), r.text
        ids.append(r.json()["id"])
    r = idle_client.post("/v1/lineups", headers=A,
                         json={"style": ids[0], "prototypes": [ids[1]], "route": "exact"})
    assert r.status_code == 202, r.text
    job = r.json()
    assert job["estimated_seconds"] > LONG_SECONDS
    assert "3000 eigenvectors" in job["estimate_note"] and "route 'fast'" in job["estimate_note"]
    fast = idle_client.post("/v1/lineups", headers=A, json={
        "style": ids[0], "prototypes": [ids[1]], "route": "fast"}).json()
    assert fast["estimated_seconds"] < job["estimated_seconds"] / 5
    # the default (auto) keeps the fast route on these bands, and is costed as it
    auto = idle_client.post("/v1/lineups", headers=A, json={
        "style": ids[0], "prototypes": [ids[1]], "weights": {"style_gain": 1.1}}).json()
    assert auto["estimated_seconds"] == pytest.approx(fast["estimated_seconds"], abs=0.2)


def test_a_mix_of_stored_bases_is_costed_without_their_solves(idle_client: TestClient) -> None:
    """The estimate asks the basis cache for the exact keys of the modes the route
    solves; only what the tenant prepared counts (no cross-tenant oracle)."""
    ctx = idle_client.app.state.ctx
    ids = []
    for m in sphere_family(2, seed=7):
        r = upload(idle_client, A, obj_bytes(m), f"stored-{m.name}.obj")
        assert r.status_code in (200, 201), r.text
        ids.append(r.json()["id"])
    params = {"content_mesh": ids[0], "style_mesh": ids[1],
              "weights": {"content_band": [0, 10], "style_band": [10, 30]}}
    cold, _ = estimates(ctx, "tenant-a", "mix", params, {})
    recs = [ctx.jobs.get_mesh(i, "tenant-a") for i in ids]
    cache = BasisCache(ctx.store)
    for rec, k in zip(recs, (10, 30), strict=True):  # content's 10 modes, style's 30
        with ctx.store.open_write(
                f"{cache.prefix}/{basis_key(rec, k, 'cotangent', 'voronoi')}.npy") as fh:
            fh.write(b"a stored basis")
    assert estimates(ctx, "tenant-a", "mix", params, {})[0] == cold  # not this tenant's
    ctx.jobs.mark_prepared("tenant-a", [rec.key for rec in recs])
    warm, _ = estimates(ctx, "tenant-a", "mix", params, {})
    n = recs[0].n_vertices
    assert warm.seconds == pytest.approx(FIXED_S + MIX_MEMBER_S)
    assert cold.seconds - warm.seconds == pytest.approx(
        predict_seconds(n, 10) + predict_seconds(n, 30))
    # a family's decimated level is asked for by its connectivity, under its stored name
    cached = stored_bases(ctx, "tenant-a", "lineup", {
        "style_mesh": ids[1], "prototype_meshes": {"p": ids[0]}})
    assert cached is not None and not cached("level", 100)
    name = multilevel.level_name(recs[0].topology_id, multilevel.decimated_min_vertices(100))
    with ctx.store.open_write(f"{cache.prefix}/meta/{name}-v{CODE_VERSION}.npz") as fh:
        fh.write(b"a stored level")
    assert cached("level", 100) and cached("style", 30) and not cached("style", 31)


def test_a_ready_set_without_a_decimated_level_is_a_subdivision_family(
        idle_client: TestClient) -> None:
    """A line-up on a ready prototype set whose preparation stored no decimated level
    (the family is a detected subdivision: its levels are its own coarser meshes) is not
    charged a level build for any band; one whose preparation stored a level (a
    decimated family) is charged for a level of another size until that one is stored."""
    import numpy as np

    from jobs.store import PrototypeSetRecord
    from lineup.mesh import Mesh
    from lineup.spectral.weights import MixWeights

    ctx = idle_client.app.state.ctx
    # 40962 vertices: above multilevel.MULTILEVEL_MIN_N, a connectivity of its own, its
    # faces shuffled so that no subdivision layout shows at upload (the test below);
    # stored through the catalogue: the file is over the test API's upload limit
    perm = np.random.default_rng(5).permutation(81920)
    recs = [add_mesh(ctx.jobs, ctx.store, "tenant-a", Mesh(m.vertices, m.faces[perm],
                                                           m.name), f"subdiv-{m.name}")[0]
            for m in sphere_family(2, subdivisions=6, seed=11)]
    ids = [r.id for r in recs]
    ctx.jobs.put_prototype_set(PrototypeSetRecord(
        name="subdiv", tenant="tenant-a", members={"p": ids[0]},
        member_keys={"p": recs[0].key}, topology_id=recs[0].topology_id,
        basis_status="queued"))
    params = {"style_mesh": ids[1], "prototype_meshes": {"p": ids[0]},
              "prototype_set": "subdiv"}
    cached = stored_bases(ctx, "tenant-a", "lineup", params)
    assert not cached("level", 100) and not cached("level", 900)  # not prepared yet
    ctx.jobs.update_prototype_set("subdiv", "tenant-a",
                                  lambda p: setattr(p, "basis_status", "ready"))
    cached = stored_bases(ctx, "tenant-a", "lineup", params)
    assert cached("level", 100) and cached("level", 900)  # a subdivision: none to build
    # the preparation's own level stored: a decimated family, each size on its own
    cache = BasisCache(ctx.store)
    paper = multilevel.head_top(MixWeights(), recs[0].n_vertices)
    name = multilevel.level_name(recs[0].topology_id, multilevel.decimated_min_vertices(paper))
    with ctx.store.open_write(f"{cache.prefix}/meta/{name}-v{CODE_VERSION}.npz") as fh:
        fh.write(b"a stored level")
    big = 10 * multilevel.decimated_min_vertices(paper)  # a head needing a larger level
    assert cached("level", paper) and not cached("level", big)


def test_a_subdivision_family_is_charged_no_level_build(idle_client: TestClient) -> None:
    """The face layout read at upload (``report.subdivision_vertices``) tells the
    estimate, before any job has run, that a large family has a subdivision level of
    its own: its prototype set and its line-ups are charged no decimation, which the
    same family with its faces in another order (no layout: a decimated level) is."""
    import numpy as np

    from jobs.estimates import LEVEL_S_PER_VERTEX
    from jobs.store import PrototypeSetRecord
    from lineup.mesh import Mesh

    ctx = idle_client.app.state.ctx
    fams = {}
    for label in ("nested", "shuffled"):
        meshes = []
        for m in sphere_family(2, subdivisions=2, seed=21):  # 162 vertices
            fine = m
            for _ in range(4):  # 40962 vertices: above MULTILEVEL_MIN_N
                fine = multilevel.subdivide(fine)
            if label == "shuffled":
                perm = np.random.default_rng(3).permutation(fine.n_faces)
                fine = Mesh(fine.vertices, fine.faces[perm], fine.name)
            meshes.append(fine)
        recs = [add_mesh(ctx.jobs, ctx.store, "tenant-a", m, f"{label}-{m.name}")[0]
                for m in meshes]
        name = f"fam-{label}"
        ctx.jobs.put_prototype_set(PrototypeSetRecord(
            name=name, tenant="tenant-a", members={r.name: r.id for r in recs},
            member_keys={r.name: r.key for r in recs}, topology_id=recs[0].topology_id))
        fams[label] = (recs, name)
    nested, shuffled = fams["nested"][0], fams["shuffled"][0]
    # (trimesh's icosphere is itself a subdivision of the icosahedron, in that layout)
    assert nested[0].report["subdivision_vertices"] == [10242, 2562, 642, 162, 42, 12]
    assert shuffled[0].report["subdivision_vertices"] == []
    n = nested[0].n_vertices
    est = {label: estimates(ctx, "tenant-a", "prototype-set",
                            {"set": name, "owner": "tenant-a", "k": None}, {})[0]
           for label, (_, name) in fams.items()}
    assert est["shuffled"].seconds - est["nested"].seconds == pytest.approx(
        LEVEL_S_PER_VERTEX * n)
    for recs, _ in fams.values():  # a line-up on the family, no set named
        params = {"style_mesh": recs[1].id, "prototype_meshes": {"p": recs[0].id}}
        cached = stored_bases(ctx, "tenant-a", "lineup", params)
        assert cached("level", 100) == (recs is nested)
