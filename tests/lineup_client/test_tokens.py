"""The client's bearer tokens: a provider asked per request, OAuth2 client credentials.

The token endpoint is a local HTTP server on 127.0.0.1; the end-to-end test has it mint
RS256 JWTs that the real app checks against a JWKS file.
"""

from __future__ import annotations

import asyncio
import base64
import itertools
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs

import httpx
import pytest

from lineup_client import (
    AsyncLineupClient,
    ClientCredentials,
    LineupAPIError,
    LineupClient,
    TokenRequestError,
)
from lineup_client.retry import RetryPolicy
from tests.jwt_keys import claims, jwks, local_server, rsa_key, sign, url_of

NO_RETRY = RetryPolicy(max_retries=0)


def _recording(seen: list[str], status: int = 200) -> httpx.MockTransport:
    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request.headers.get("authorization", ""))
        if status != 200:
            return httpx.Response(status, json={"code": "token-expired", "status": status})
        return httpx.Response(200, json={"items": []})

    return httpx.MockTransport(handler)


# ------------------------------------------------------------------ token providers


def test_the_provider_is_asked_before_every_request() -> None:
    seen: list[str] = []
    counter = itertools.count(1)
    with LineupClient("http://lineup.test", token_provider=lambda: f"tok-{next(counter)}",
                      transport=_recording(seen), retry=NO_RETRY) as lc:
        lc.list_meshes()
        lc.list_jobs()
    assert seen == ["Bearer tok-1", "Bearer tok-2"]


def test_api_key_or_token_provider_exactly_one() -> None:
    seen: list[str] = []
    with LineupClient("http://lineup.test", "key-123456789", transport=_recording(seen)) as lc:
        lc.list_meshes()
    assert seen == ["Bearer key-123456789"]
    with pytest.raises(ValueError, match="either api_key or token_provider"):
        LineupClient("http://lineup.test")
    with pytest.raises(ValueError, match="either api_key or token_provider"):
        LineupClient("http://lineup.test", "k", token_provider=lambda: "t")
    with pytest.raises(TypeError):
        LineupClient("http://lineup.test", token_provider="not-callable")  # type: ignore[arg-type]


def test_an_async_provider_is_refused_by_the_sync_client() -> None:
    async def provider() -> str:
        return "t"

    with LineupClient("http://lineup.test", token_provider=provider,
                      transport=_recording([])) as lc, pytest.raises(TypeError, match="Async"):
        lc.list_meshes()


def test_the_async_client_takes_sync_and_async_providers() -> None:
    async def run() -> list[str]:
        seen: list[str] = []
        counter = itertools.count(1)

        async def async_provider() -> str:
            await asyncio.sleep(0)
            return f"async-{next(counter)}"

        for provider in (async_provider, lambda: "sync-1"):
            async with AsyncLineupClient(
                "http://lineup.test", token_provider=provider,
                transport=_recording(seen), retry=NO_RETRY,
            ) as alc:
                await alc.list_meshes()
                await alc.get_job("j_1")
        return seen

    assert asyncio.run(run()) == ["Bearer async-1", "Bearer async-2", "Bearer sync-1",
                                  "Bearer sync-1"]


class _Refreshing:
    def __init__(self) -> None:
        self.n, self.invalidated = 1, 0

    def __call__(self) -> str:
        return f"tok-{self.n}"

    def invalidate(self) -> None:
        self.invalidated += 1
        self.n += 1


def test_a_401_invalidates_the_token_and_retries_once() -> None:
    seen: list[str] = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request.headers["authorization"])
        if request.headers["authorization"] == "Bearer tok-1":
            return httpx.Response(401, json={"code": "token-expired", "status": 401})
        return httpx.Response(201, json={"id": "m_1"})

    provider = _Refreshing()
    with LineupClient("http://lineup.test", token_provider=provider,
                      transport=httpx.MockTransport(handler), retry=NO_RETRY) as lc:
        assert lc.upload_mesh(b"v 0 0 0\n", filename="a.obj")["id"] == "m_1"
    assert seen == ["Bearer tok-1", "Bearer tok-2"] and provider.invalidated == 1

    # still refused after the fresh token: the error is raised, no loop
    seen.clear()
    with LineupClient("http://lineup.test", token_provider=_Refreshing(),
                      transport=_recording(seen, 401), retry=NO_RETRY) as lc, \
            pytest.raises(LineupAPIError) as e:
        lc.list_meshes()
    assert e.value.status == 401 and len(seen) == 2

    # a plain callable cannot refresh: no retry
    seen.clear()
    with LineupClient("http://lineup.test", token_provider=lambda: "t",
                      transport=_recording(seen, 401), retry=NO_RETRY) as lc, \
            pytest.raises(LineupAPIError):
        lc.list_meshes()
    assert len(seen) == 1


# ------------------------------------------------------------------ client credentials


class _Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def token_endpoint() -> Iterator[Any]:
    """``POST /token``: client credentials ``app`` / ``s3cr:t&x``; records each form."""
    with local_server() as srv:
        srv.forms = []  # type: ignore[attr-defined]
        counter = itertools.count(1)

        def token(headers: dict[str, str], body: bytes) -> tuple[int, Any]:
            form = {k: v[0] for k, v in parse_qs(body.decode()).items()}
            srv.forms.append((headers, form))  # type: ignore[attr-defined]
            auth = headers.get("Authorization", "")
            basic_ok = auth == "Basic " + base64.b64encode(b"app:s3cr%3At%26x").decode()
            post_ok = form.get("client_id") == "app" and form.get("client_secret") == "s3cr:t&x"
            if form.get("grant_type") != "client_credentials" or not (basic_ok or post_ok):
                return 401, {"error": "invalid_client", "error_description": "who are you?"}
            return 200, {"access_token": f"at-{next(counter)}", "token_type": "Bearer",
                         "expires_in": 300, "scope": form.get("scope", "")}

        srv.post["/token"] = token
        yield srv


def test_client_credentials_caches_until_shortly_before_expiry(token_endpoint: Any) -> None:
    clock = _Clock()
    creds = ClientCredentials(url_of(token_endpoint, "/token"), "app", "s3cr:t&x",
                              scope="lineup:read lineup:write", clock=clock)
    assert creds() == "at-1"
    clock.t += 200
    assert creds() == "at-1"  # cached
    clock.t += 71  # 271 s: within the 30 s margin of expires_in=300
    assert creds() == "at-2"
    assert creds.requests == 2
    headers, form = token_endpoint.forms[0]
    assert form == {"grant_type": "client_credentials", "scope": "lineup:read lineup:write"}
    assert headers["Authorization"].startswith("Basic ")  # RFC 6749 2.3.1, parts url-encoded
    creds.invalidate()
    assert creds() == "at-3"
    assert "s3cr" not in repr(creds)


def test_client_credentials_in_the_form_and_errors(token_endpoint: Any) -> None:
    creds = ClientCredentials(url_of(token_endpoint, "/token"), "app", "s3cr:t&x",
                              auth_method="post", audience="lineup-api")
    assert creds() == "at-1"
    _, form = token_endpoint.forms[0]
    assert form["client_id"] == "app" and form["audience"] == "lineup-api"
    bad = ClientCredentials(url_of(token_endpoint, "/token"), "app", "wrong")
    with pytest.raises(TokenRequestError) as e:
        bad()
    assert e.value.status == 401 and e.value.error == "invalid_client"


def test_client_credentials_async(token_endpoint: Any) -> None:
    creds = ClientCredentials(url_of(token_endpoint, "/token"), "app", "s3cr:t&x")

    async def run() -> list[str]:
        return list(await asyncio.gather(*(creds.atoken() for _ in range(5))))

    assert asyncio.run(run()) == ["at-1"] * 5  # one request for five concurrent callers
    assert asyncio.run(run()) == ["at-1"] * 5  # another event loop, same cache
    assert creds.requests == 1


# ------------------------------------------------------------------ end to end


ISS, AUD = "https://idp.test/", "lineup-api"


def test_end_to_end_client_credentials_against_the_app(token_endpoint: Any,
                                                       tmp_path: Path, redis_up: None) -> None:
    from service.main import create_app
    from tests.queue_fixtures import make_settings, purge
    from tests.service.helpers import tetra_obj

    key = rsa_key("idp-1")
    (tmp_path / "jwks.json").write_text(json.dumps(jwks(key)))

    def mint(headers: dict[str, str], body: bytes) -> tuple[int, Any]:
        form = {k: v[0] for k, v in parse_qs(body.decode()).items()}
        tenant = {"app-a": "tenant-a", "app-b": "tenant-b"}[form["client_id"]]
        tok = sign(key, claims(ISS, AUD, tenant=tenant, scope=form.get("scope", "")))
        return 200, {"access_token": tok, "token_type": "Bearer", "expires_in": 300}

    token_endpoint.post["/mint"] = mint
    s = make_settings(tmp_path / "store", api=True, register_builtin=False, api_reaper=False,
                      oauth_issuers=[{"issuer": ISS, "audience": AUD,
                                      "jwks_file": str(tmp_path / "jwks.json")}])
    app = create_app(s)
    url = url_of(token_endpoint, "/mint")

    def creds(client_id: str, scope: str) -> ClientCredentials:
        return ClientCredentials(url, client_id, "secret", scope=scope, auth_method="post")

    async def run() -> None:
        transport = httpx.ASGITransport(app=app)
        rw_a = creds("app-a", "lineup:read lineup:write")
        async with AsyncLineupClient("http://lineup.test", token_provider=rw_a,
                                     transport=transport, retry=NO_RETRY) as a:
            mesh = await a.upload_mesh(tetra_obj(), filename="t.obj")
            assert mesh["id"] in [m["id"] for m in await a.list_meshes()]
        assert rw_a.requests == 1  # one token for both calls
        async with AsyncLineupClient("http://lineup.test", transport=transport,
                                     token_provider=creds("app-b", "lineup:read"),
                                     retry=NO_RETRY) as b:
            assert mesh["id"] not in [m["id"] for m in await b.list_meshes()]
            with pytest.raises(LineupAPIError) as e:
                await b.get_mesh(mesh["id"])
            assert e.value.status == 404
            with pytest.raises(LineupAPIError) as e:
                await b.upload_mesh(tetra_obj(), filename="t.obj")
            assert e.value.status == 403 and e.value.code == "insufficient-scope"

    try:
        asyncio.run(run())
    finally:
        purge(s)
