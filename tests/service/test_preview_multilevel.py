"""``POST /v1/preview`` on a large subdivided family re-mixes on the coarse level.

The API runs in this process (``client``), so the multilevel threshold is lowered here
to make a 642-vertex subdivided icosphere family "large"; its coarse-level bases are
put into the API's store the way a line-up or prototype-set job leaves them.
"""

from __future__ import annotations

import base64

import numpy as np

from jobs.runtime import get_job_store, get_store
from lineup.meshio import load_mesh
from lineup.spectral import BasisCache, Remixer, multilevel
from lineup.spectral.mixing import mix
from lineup.spectral.weights import MixWeights
from tests.service.helpers import A, obj_bytes, sphere_family, upload

WEIGHTS = {"content_band": [0, 8], "style_band": [8, 40]}


def test_preview_of_a_subdivided_family_is_the_prolongated_coarse_remix(
    client, api_settings, monkeypatch  # noqa: ANN001
) -> None:
    monkeypatch.setattr(multilevel, "MULTILEVEL_MIN_N", 500)
    coarse = sphere_family(2, seed=77)  # 162 vertices each
    # as the API reads them back from the OBJ text (the cache keys are geometry hashes)
    fine = [load_mesh(obj_bytes(multilevel.subdivide(m, name=m.name)), "obj") for m in coarse]
    assert fine[0].n_vertices > 500
    ids = [upload(client, A, obj_bytes(m), f"sub{i}.obj").json()["id"]
           for i, m in enumerate(fine)]
    level = multilevel.coarsen(fine[0])
    assert level is not None and level.coarse.n_vertices == coarse[0].n_vertices
    cache = BasisCache(get_store(api_settings))
    bases = [cache.get_or_compute(level.restrict(m), 40) for m in fine]
    # ... and marked as prepared by this tenant, as a succeeded job of it does (preview
    # readiness counts only what the asking tenant prepared: no cross-tenant oracle)
    jobs = get_job_store(api_settings)
    jobs.mark_prepared("tenant-a", [jobs.get_mesh(i, "tenant-a").key for i in ids])
    r = client.post("/v1/preview", json={"content": ids[0], "style": ids[1],
                                         "weights": WEIGHTS}, headers=A)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["n_vertices"] == fine[0].n_vertices
    # route auto's rule: cached bases that cover the bands, exact; never the filter
    assert (body["route"], body["reason"]) == ("exact", "cached")
    V = np.frombuffer(base64.b64decode(body["positions"]), "<f4").reshape(-1, 3)
    w = MixWeights.model_validate(WEIGHTS)
    expect = Remixer(bases[0], level.restrict(fine[0]).vertices, bases[1],
                     level.restrict(fine[1]).vertices, prolongation=level.P).mix(w)
    np.testing.assert_allclose(V, expect, atol=1e-5 * fine[0].diagonal)
    # a band to the top re-mixes on the same level and adds the fine meshes' detail
    # (multilevel.lift): what the library's mix gives, to float32
    to_top = {"content_band": [0, 8], "style_band": [8, None]}
    r = client.post("/v1/preview", json={"content": ids[0], "style": ids[1],
                                         "weights": to_top}, headers=A)
    assert r.status_code == 200, r.text
    V = np.frombuffer(base64.b64decode(r.json()["positions"]), "<f4").reshape(-1, 3)
    lib = mix(fine[0], fine[1], MixWeights.model_validate(to_top), cache=cache)
    np.testing.assert_allclose(V, lib, atol=1e-5 * fine[0].diagonal)
    # without the coarse bases the problem still says what to do
    other = sphere_family(2, seed=78)
    fresh = [upload(client, A, obj_bytes(multilevel.subdivide(m)), f"new{i}.obj").json()["id"]
             for i, m in enumerate(other)]
    r = client.post("/v1/preview", json={"content": fresh[0], "style": fresh[1],
                                         "weights": WEIGHTS}, headers=A)
    assert r.status_code == 409 and r.json()["code"] == "bases-not-cached"
    assert r.json()["k"] == 8  # the content needs its own band's modes only: [0, 8)
    # the job that computes it, whole: on the level of bands ending at 40 (this one's)
    assert r.json()["basis_request"] == {"k": 8, "laplacian": "cotangent", "mass": "voronoi",
                                         "band_top": 40}
    # a band to the top needs only its low modes, on the level: never a fine basis
    top = client.post("/v1/preview", json={"content": fresh[0], "style": fresh[1], "weights":
                                           {"content_band": [0, 8], "style_band": [8, None]}},
                      headers=A)
    assert top.status_code == 409 and top.json()["basis_request"] == {
        "k": 8, "laplacian": "cotangent", "mass": "voronoi", "band_top": 8}
    # and that is enough: an 8-mode content basis and a 40-mode style basis re-mix
    read_back = [load_mesh(obj_bytes(multilevel.subdivide(m)), "obj") for m in other]
    lvl = multilevel.coarsen(read_back[0])
    assert lvl is not None
    for m, k in zip(read_back, (8, 40), strict=True):
        cache.get_or_compute(lvl.restrict(m), k)
    jobs.mark_prepared("tenant-a", [jobs.get_mesh(i, "tenant-a").key for i in fresh])
    r = client.post("/v1/preview", json={"content": fresh[0], "style": fresh[1],
                                         "weights": WEIGHTS}, headers=A)
    assert r.status_code == 200, r.text


def test_preview_of_a_non_nested_family_reads_its_stored_decimated_level(
    client, api_settings, monkeypatch  # noqa: ANN001
) -> None:
    """A large family that is no subdivision: 409 ``level-not-prepared`` until a job
    has stored its decimated level (the API never decimates inside a request), then
    the re-mix on that level, read back from the store, prolongated."""
    from collections import OrderedDict

    monkeypatch.setattr(multilevel, "MULTILEVEL_MIN_N", 500)
    # the level's size floor and step, scaled to this 642-vertex family as the
    # threshold is (6000 / 2000 for the cars)
    monkeypatch.setattr(multilevel, "DECIMATED_MIN_VERTICES", 80)
    monkeypatch.setattr(multilevel, "DECIMATED_STEP", 20)
    coarse = sphere_family(2, seed=79)
    perm = np.random.default_rng(3).permutation(multilevel.subdivide(coarse[0]).n_vertices)
    inv = np.argsort(perm)

    def permuted(m):  # noqa: ANN001, ANN202
        f = multilevel.subdivide(m, name=m.name)
        return type(f)(f.vertices[perm], inv[f.faces], m.name)

    fine = [load_mesh(obj_bytes(permuted(m)), "obj") for m in coarse]
    assert multilevel.coarsen(fine[0]) is None and fine[0].n_vertices > 500
    ids = [upload(client, A, obj_bytes(m), f"perm{i}.obj").json()["id"]
           for i, m in enumerate(fine)]
    jobs = get_job_store(api_settings)
    jobs.mark_prepared("tenant-a", [jobs.get_mesh(i, "tenant-a").key for i in ids])
    req = {"content": ids[0], "style": ids[1], "weights": WEIGHTS}
    r = client.post("/v1/preview", json=req, headers=A)
    assert r.status_code == 409 and r.json()["code"] == "level-not-prepared", r.text
    # what a prototype-set job does: build the level (stored), the bases on it
    w = MixWeights.model_validate(WEIGHTS)
    cache = BasisCache(get_store(api_settings))
    level = multilevel.level_for(fine[0], w, fine[0].n_vertices, cache)
    assert level is not None and level.kind == "decimated"
    bases = [cache.get_or_compute(level.restrict(m), 40) for m in fine]
    monkeypatch.setattr(multilevel, "_MEMO", OrderedDict())  # the API reads the store
    r = client.post("/v1/preview", json=req, headers=A)
    assert r.status_code == 200, r.text
    V = np.frombuffer(base64.b64decode(r.json()["positions"]), "<f4").reshape(-1, 3)
    expect = Remixer(bases[0], level.restrict(fine[0]).vertices, bases[1],
                     level.restrict(fine[1]).vertices, prolongation=level.P).mix(w)
    np.testing.assert_allclose(V, expect, atol=1e-5 * fine[0].diagonal)
    # a band edge moved (style band [8, 34): 68 vertices, rounded up to the same 80-vertex
    # level) re-mixes on the same stored level: no 409
    moved = {**req, "weights": {"content_band": [0, 8], "style_band": [8, 34]}}
    r = client.post("/v1/preview", json=moved, headers=A)
    assert r.status_code == 200, r.text
    # a band to the top: the same stored level (its head needs 8 modes: the 80-vertex
    # floor), the fine meshes' detail added back -- the library's mix, to float32
    to_top = {"content_band": [0, 8], "style_band": [8, None]}
    r = client.post("/v1/preview", json={**req, "weights": to_top}, headers=A)
    assert r.status_code == 200, r.text
    V = np.frombuffer(base64.b64decode(r.json()["positions"]), "<f4").reshape(-1, 3)
    wt = MixWeights.model_validate(to_top)
    lib = mix(fine[0], fine[1], wt, cache=cache)
    np.testing.assert_allclose(V, lib, atol=1e-5 * fine[0].diagonal)
    # not the prolongated coarse mix: the style's fine detail V - P R V is in it
    coarse_mix = mix(level.restrict(fine[0]), level.restrict(fine[1]), wt, cache=cache)
    assert np.abs(lib - level.prolongate(coarse_mix)).max() > 1e-3 * fine[0].diagonal
