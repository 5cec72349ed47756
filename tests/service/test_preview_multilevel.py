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
    V = np.frombuffer(base64.b64decode(body["positions"]), "<f4").reshape(-1, 3)
    w = MixWeights.model_validate(WEIGHTS)
    expect = Remixer(bases[0], level.restrict(fine[0]).vertices, bases[1],
                     level.restrict(fine[1]).vertices, prolongation=level.P).mix(w)
    np.testing.assert_allclose(V, expect, atol=1e-5 * fine[0].diagonal)
    # without the coarse bases the problem still says what to do
    other = sphere_family(2, seed=78)
    fresh = [upload(client, A, obj_bytes(multilevel.subdivide(m)), f"new{i}.obj").json()["id"]
             for i, m in enumerate(other)]
    r = client.post("/v1/preview", json={"content": fresh[0], "style": fresh[1],
                                         "weights": WEIGHTS}, headers=A)
    assert r.status_code == 409 and r.json()["code"] == "bases-not-cached"
    assert r.json()["k"] == 8  # the content needs its own band's modes only: [0, 8)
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
