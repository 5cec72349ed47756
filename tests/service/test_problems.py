"""Problem details, API keys and body caps, each against an independent expectation."""

from __future__ import annotations

import json
from collections.abc import Iterator

import pytest
from fastapi import APIRouter
from fastapi.testclient import TestClient

from lineup.errors import MeshTooLargeError, TopologyMismatchError
from service.core.problems import ApiProblem, problem_body
from service.core.security import KeyRing, ensure_local_key_file
from service.main import create_app
from tests.queue_fixtures import make_settings
from tests.service.helpers import A

PROBLEM = "application/problem+json"
DEAD_REDIS = "redis://127.0.0.1:1/0"  # nothing listens on port 1


# ------------------------------------------------------------------ key ring


def test_keyring_maps_keys_to_tenants_and_rejects_the_rest() -> None:
    ring = KeyRing({"alpha-key-1-0123456": "t1", "beta-key-22-0123456": "t2"})
    assert ring.tenant_for("alpha-key-1-0123456") == "t1"
    assert ring.tenant_for("beta-key-22-0123456") == "t2"
    assert ring.tenant_for("alpha-key-1-012345") is None  # a prefix is not the key
    assert ring.authenticate("Bearer beta-key-22-0123456") == "t2"
    assert ring.authenticate("bearer   beta-key-22-0123456  ") == "t2"  # scheme is case-insensitive
    for header, code in [(None, "missing-credentials"), ("", "missing-credentials"),
                         ("Bearer", "invalid-credentials"), ("Token alpha-key-1-0123456",
                                                             "invalid-credentials"),
                         ("Bearer wrong-key-xx-012345", "invalid-credentials")]:
        with pytest.raises(ApiProblem) as e:
            ring.authenticate(header)
        assert e.value.status == 401 and e.value.code == code
        assert e.value.headers == {"WWW-Authenticate": 'Bearer realm="lineup"'}


def test_keyring_validates_its_configuration() -> None:
    with pytest.raises(ValueError, match="shorter than 16"):
        KeyRing({"short": "t1"})
    with pytest.raises(ValueError, match="tenant name"):
        KeyRing({"long-enough-key-0123": "bad tenant!"})


def test_settings_read_keys_from_variable_and_file(tmp_path) -> None:  # noqa: ANN001
    f = tmp_path / "keys"
    f.write_text("# team keys\nfile-key-0001-0123456=tenant-f  # trailing comment\n\n")
    s = make_settings(tmp_path, api=True, api_keys="env-key-0001-0123456=tenant-e",
                      api_keys_file=f)
    assert s.api_key_map() == {"env-key-0001-0123456": "tenant-e",
                               "file-key-0001-0123456": "tenant-f"}


def test_local_key_file_is_created_once_and_reused(tmp_path) -> None:  # noqa: ANN001
    path = tmp_path / "sub" / "api-keys"
    k1 = ensure_local_key_file(path)
    k2 = ensure_local_key_file(path)
    assert k1 == k2 and k1.startswith("lk_") and len(k1) > 40
    assert oct(path.stat().st_mode & 0o777) == "0o600"
    assert KeyRing({k1: "local"}).tenant_for(k1) == "local"


# ------------------------------------------------------------------ problem bodies


def test_problem_body_fields() -> None:
    b = problem_body(422, "invalid-band", "band [5, 2) is empty", instance="/v1/mixes",
                     limit=3, ignored=None)
    assert b == {"type": "/problems/invalid-band", "title": "Unprocessable Entity",
                 "status": 422, "detail": "band [5, 2) is empty", "code": "invalid-band",
                 "instance": "/v1/mixes", "limit": 3}


@pytest.fixture(scope="module")
def faulty_client(tmp_path_factory) -> Iterator[TestClient]:  # noqa: ANN001
    """An app with extra routes that raise, to see what the handlers make of it.

    On a Redis that is not there (nothing here needs one): no key to purge after."""
    s = make_settings(tmp_path_factory.mktemp("faulty"), api=True, register_builtin=False,
                      redis_url=DEAD_REDIS)
    app = create_app(s)
    r = APIRouter()

    @r.get("/boom")
    def boom() -> None:
        raise RuntimeError("secret internal detail /etc/passwd")

    @r.get("/too-large")
    def too_large() -> None:
        raise MeshTooLargeError("the mesh has 9 vertices; the limit is 3", limit=3)

    @r.get("/mismatch")
    def mismatch() -> None:
        raise TopologyMismatchError("a vs b", expected_topology_id="ta", actual_topology_id="tb")

    app.include_router(r)
    with TestClient(app, raise_server_exceptions=False) as c:
        yield c


def test_internal_errors_are_500_problems_without_internals(faulty_client) -> None:  # noqa: ANN001
    r = faulty_client.get("/boom")
    assert r.status_code == 500 and r.headers["content-type"] == PROBLEM
    body = r.json()
    assert body["code"] == "internal-error"
    assert "secret" not in r.text and "passwd" not in r.text and "RuntimeError" not in r.text


def test_library_input_errors_keep_their_status_code_and_extras(faulty_client) -> None:  # noqa: ANN001
    r = faulty_client.get("/too-large")
    assert r.status_code == 413 and r.json()["code"] == "mesh-too-large"
    assert r.json()["limit"] == 3
    r = faulty_client.get("/mismatch")
    assert r.status_code == 422 and r.json()["code"] == "topology-mismatch"
    assert (r.json()["expected_topology_id"], r.json()["actual_topology_id"]) == ("ta", "tb")


def test_405_carries_allow(faulty_client) -> None:  # noqa: ANN001
    r = faulty_client.delete("/v1/preview", headers=A)
    assert r.status_code == 405 and r.headers["allow"] == "POST"
    assert r.headers["content-type"] == PROBLEM and "POST" in r.json()["detail"]


def test_json_cap_applies_to_chunked_bodies(client) -> None:  # noqa: ANN001
    """A chunked JSON body (no Content-Length) past the cap is a 413 problem.

    (That the server answers *before* the rest of the body arrives is shown against a
    real uvicorn server in test_cli_logging.py; the TestClient buffers bodies.)
    """

    def gen() -> Iterator[bytes]:
        yield b'{"content": "'
        for _ in range(20):
            yield b"x" * 8192
        yield b'"}'

    r = client.post("/v1/mixes", content=gen(), headers={**A, "content-type": "application/json"})
    assert r.status_code == 413 and r.headers["content-type"] == PROBLEM
    assert r.json()["limit"] == 64 * 1024


def test_validation_problem_lists_every_field(client) -> None:  # noqa: ANN001
    r = client.post("/v1/lineups", json={"weights": {"ramp": -1, "nope": 1}, "method": "x"},
                    headers=A)
    assert r.status_code == 422
    body = r.json()
    locs = {tuple(e["loc"]) for e in body["errors"]}
    assert ("body", "style") in locs and ("body", "method") in locs
    assert body["detail"].startswith("the request is invalid: ")
    assert json.dumps(body["errors"])  # plain JSON, no objects


def test_readyz_and_metrics_say_503_when_redis_is_down(tmp_path) -> None:  # noqa: ANN001
    s = make_settings(tmp_path, api=True, redis_url=DEAD_REDIS, register_builtin=False)
    with TestClient(create_app(s), raise_server_exceptions=False) as c:
        assert c.get("/healthz").json() == {"status": "ok"}  # alive, just not ready
        r = c.get("/readyz")
        assert r.status_code == 503 and r.headers["content-type"] == PROBLEM
        assert r.json()["checks"] == {"redis": False, "store": True}
        assert c.get("/metrics").status_code == 503
        # a business route needing Redis: 503 + Retry-After, never the 500 of a bug
        r = c.get("/v1/jobs/j_x", headers=A)
        assert r.status_code == 503 and r.json()["code"] == "redis-unavailable"
        assert r.headers["retry-after"] == "2" and r.headers["content-type"] == PROBLEM
