"""``lineup api`` as a real process, and the structured request logs (``lineup serve``:
tests/lineup_server/test_serve.py)."""

from __future__ import annotations

import io
import json
import logging
import socket
import subprocess
import sys
import uuid
from pathlib import Path

import httpx

from jobs.logging import JsonFormatter
from lineup_server.embedded import free_port
from tests.processes import clean_env, stop_process, wait_http
from tests.queue_fixtures import REDIS_URL, purge
from tests.service.helpers import KEY_A, A


def test_request_log_line_is_json_with_request_tenant_and_job(client, blobs) -> None:  # noqa: ANN001
    job = client.post("/v1/mixes", json={"content": blobs[0]["id"], "style": blobs[1]["id"],
                                         "weights": {"content_band": [0, 4],
                                                     "style_band": [4, None]}},
                      headers=A).json()
    client.delete(f"/v1/jobs/{job['id']}", headers=A)  # never run it
    buf = io.StringIO()
    handler = logging.StreamHandler(buf)
    handler.setFormatter(JsonFormatter())
    logger = logging.getLogger("lineup.api.access")
    logger.addHandler(handler)
    old = logger.level
    logger.setLevel(logging.INFO)
    try:
        r = client.get(f"/v1/jobs/{job['id']}", headers={**A, "X-Request-ID": "req-123"})
    finally:
        logger.removeHandler(handler)
        logger.setLevel(old)
    assert r.headers["x-request-id"] == "req-123"
    line = json.loads(buf.getvalue().strip().splitlines()[-1])
    assert line["request_id"] == "req-123"
    assert line["tenant"] == "tenant-a"
    assert line["job_id"] == job["id"]
    assert line["status"] == 200 and line["method"] == "GET"
    assert line["path"] == f"/v1/jobs/{job['id']}"
    assert isinstance(line["duration_ms"], float)
    assert line["ts"].endswith("Z") and line["level"] == "INFO"


def test_lineup_api_serves_with_keys_from_the_environment(redis_up: None, tmp_path: Path
                                                           ) -> None:
    port = free_port()
    ns = f"lineup-apitest-cli-{uuid.uuid4().hex[:8]}"
    keyfile = tmp_path / "keys"
    keyfile.write_text("# comment\nfile-key-0123456789=tenant-f\n")
    env = clean_env(LINEUP_REDIS_URL=REDIS_URL, LINEUP_NAMESPACE=ns,
                     LINEUP_API_KEYS=f"{KEY_A}=tenant-a", LINEUP_API_KEYS_FILE=str(keyfile),
                     LINEUP_REGISTER_BUILTIN="false", LINEUP_CACHE_DIR=str(tmp_path / "d"))
    proc = subprocess.Popen(  # noqa: S603
        [sys.executable, "-m", "service.cli", "api", "--host", "127.0.0.1", "--port", str(port)],
        cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )
    try:
        base = f"http://127.0.0.1:{port}"
        assert wait_http(f"{base}/healthz", proc).json() == {"status": "ok"}
        assert httpx.get(f"{base}/readyz").json()["status"] == "ready"
        r = httpx.get(f"{base}/v1/jobs", headers=A)
        assert r.status_code == 200 and r.json() == {"items": [], "count": 0}
        r = httpx.get(f"{base}/v1/jobs", headers={"Authorization": "Bearer file-key-0123456789"})
        assert r.status_code == 200  # the keys file works next to the variable
        r = httpx.get(f"{base}/v1/jobs")
        assert r.status_code == 401 and r.headers["content-type"] == "application/problem+json"
        _assert_413_before_the_body_is_sent(port)
    finally:
        stop_process(proc)
        purge(ns)
    err = proc.stderr.read().decode() if proc.stderr else ""
    # the access log is JSON, one object per line
    access = [json.loads(x) for x in err.splitlines() if x.startswith("{")]
    assert any(x.get("path") == "/v1/jobs" and x.get("status") == 200 for x in access), err[-2000:]


def _raw_response(port: int, head: bytes, first_part: bytes) -> bytes:
    """Send the request head and only the first part of a body, then read the answer."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
        sock.sendall(head + first_part)
        data = b""
        while b"\r\n\r\n" not in data:
            chunk = sock.recv(65536)
            if not chunk:
                break
            data += chunk
        return data


def _assert_413_before_the_body_is_sent(port: int) -> None:
    auth = f"Authorization: Bearer {KEY_A}\r\n".encode()
    # 1. a declared 10 GB upload: refused from the headers alone
    head = (b"POST /v1/meshes HTTP/1.1\r\nHost: x\r\n" + auth
            + b"Content-Type: multipart/form-data; boundary=b\r\n"
            b"Content-Length: 10000000000\r\n\r\n")
    resp = _raw_response(port, head, b"--b\r\n")
    assert resp.startswith(b"HTTP/1.1 413"), resp[:200]
    assert b"application/problem+json" in resp
    # 2. a chunked JSON body that never ends: its first 1.2 MB pass the default JSON cap
    #    (1 MiB), and the 413 comes while the client still "has more to send"
    big = b"x" * 1_200_000
    chunk = f"{len(big):x}\r\n".encode() + big + b"\r\n"
    head = (b"POST /v1/mixes HTTP/1.1\r\nHost: x\r\n" + auth
            + b"Content-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n")
    resp = _raw_response(port, head, chunk)  # no terminating chunk: the body is unfinished
    assert resp.startswith(b"HTTP/1.1 413"), resp[:200]
