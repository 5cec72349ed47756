"""Every refusal in the user's terms (issue 20, item 8): no message of Python's own
leaks through the API -- a huge integer, binary data where text is expected, bad JSON
(body or file), an unresolvable or unreadable webhook URL. Each case: a 4xx
problem+json whose detail has none of Python's phrases."""

from __future__ import annotations

import io
import json
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient
from redis import Redis

from jobs.store import JobStore
from service.main import create_app
from tests.queue_fixtures import REDIS_URL, make_settings, redis_reachable
from tests.service.helpers import A, tetra_obj

pytestmark = pytest.mark.integration

PYTHON_PHRASES = (
    "Exceeds the limit", "set_int_max_str_digits", "integer string conversion",
    "codec can't decode", "invalid start byte", "Errno", "Name or service not known",
    "Expecting value", "Expecting property name", "line 1 column", "(char ",
    "There was an error parsing the body", "b'", "Port out of range", "Traceback",
)
BIG = "9" * 5000
J = {**A, "Content-Type": "application/json"}


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    if not redis_reachable():
        pytest.skip(f"no Redis at {REDIS_URL}")
    s = make_settings(tmp_path_factory.mktemp("terms"), api=True, register_builtin=False,
                          api_reaper=False)
    with TestClient(create_app(s), raise_server_exceptions=False) as c:
        yield c
    JobStore(Redis.from_url(REDIS_URL), s.namespace).purge_namespace()


def _file(c: TestClient, name: str, data: bytes) -> Any:
    return c.post("/v1/meshes", headers=A, files={"file": (name, io.BytesIO(data))})


def _ply_header(count: bytes) -> bytes:
    return (b"ply\nformat ascii 1.0\nelement vertex " + count + b"\nproperty float x\n"
            b"property float y\nproperty float z\nend_header\n")


CASES = {
    # a huge integer: JSON body, glTF JSON, PLY / OBJ / OFF headers and bodies
    "json-bigint": lambda c: c.post("/v1/meshes/m_x/basis", headers=J,
                                    content=b'{"k": ' + BIG.encode() + b"}"),
    "json-bigint-webhook": lambda c: c.post(
        "/v1/webhooks", headers=J,
        content=b'{"url": "https://example.com/h", "events": [' + BIG.encode() + b"]}"),
    "gltf-bigint": lambda c: _file(c, "a.gltf", b'{"asset": {"version": "2.0"}, '
                                   b'"accessors": [{"count": ' + BIG.encode() + b"}]}"),
    "ply-bigint": lambda c: _file(c, "a.ply", _ply_header(BIG.encode())),
    "obj-bigint": lambda c: _file(c, "a.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 "
                                  + BIG.encode() + b"\n"),
    "off-bigint": lambda c: _file(c, "a.off", b"OFF\n" + BIG.encode() + b" 1 0\n"),
    # binary data where text is expected
    "json-binary": lambda c: c.post("/v1/preview", headers=J, content=b'{"a": "\xff\xfe"}'),
    "gltf-binary": lambda c: _file(c, "a.gltf", b'{"asset": {"version": "2.0"}, "x": "\xff"}'),
    "ply-binary-header": lambda c: _file(c, "a.ply", _ply_header(b"3\xff")),
    # bad JSON: a body, a glTF file
    "json-bad": lambda c: c.post("/v1/lineups", headers=J, content=b'{"style": '),
    "json-bad-set": lambda c: c.post("/v1/prototype-sets", headers=J,
                                     content=b'{"name": "x", "members": [,]}'),
    "gltf-bad": lambda c: _file(c, "a.gltf", b'{"asset": '),
    # webhook URLs: unresolvable, unreadable
    "webhook-dns": lambda c: c.post("/v1/webhooks", headers=J, content=json.dumps(
        {"url": "https://no-such-host.invalid/hook", "events": ["job.succeeded"]}).encode()),
    "webhook-port": lambda c: c.post("/v1/webhooks", headers=J, content=json.dumps(
        {"url": "https://example.com:99999/hook", "events": ["job.succeeded"]}).encode()),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_no_python_words(client: TestClient, case: str) -> None:
    r = CASES[case](client)
    assert 400 <= r.status_code < 500, (r.status_code, r.text)
    assert r.headers["content-type"].startswith("application/problem+json"), r.text
    detail = r.json()["detail"]
    leaked = [p for p in PYTHON_PHRASES if p in detail]
    assert not leaked, detail


def test_callback_url_unresolvable(client: TestClient) -> None:
    up = _file(client, "t.obj", tetra_obj())
    assert up.status_code in (200, 201), up.text
    r = client.post("/v1/lineups", headers=J, content=json.dumps(
        {"style": up.json()["id"], "callback_url": "https://no-such-host.invalid/x"}).encode())
    assert 400 <= r.status_code < 500, r.text
    assert not [p for p in PYTHON_PHRASES if p in r.json()["detail"]], r.text
