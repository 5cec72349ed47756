"""Estimates and queue positions in the API's answers (a namespace without workers, so
the jobs stay queued)."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient

from jobs.estimates import LONG_SECONDS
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
