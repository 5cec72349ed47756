"""OAuth2 / OIDC bearer tokens: JWTs of configured issuers beside the API keys.

Keys are minted here (RSA and EC, ``cryptography``), tokens signed with PyJWT; JWKS
come from a file and from an HTTP server on 127.0.0.1. Every refusal is checked by its
status, problem code and challenge, through the real app.
"""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import jwt
import pytest
from fastapi.testclient import TestClient

from service.core.security import KeyRing
from service.core.tokens import (
    IssuerConfig,
    TokenError,
    TokenVerifier,
    _FetchNeeded,
    _UrlKeys,
)
from service.main import create_app
from tests.jwt_keys import (
    b64url,
    b64url_decode,
    claims,
    ec_key,
    hs256_with,
    jwks,
    local_server,
    rsa_key,
    sign,
    unsigned,
    url_of,
)
from tests.queue_fixtures import make_settings, purge
from tests.service.helpers import A, tetra_obj, upload

PROBLEM = "application/problem+json"
AUD = "lineup-api"
FILE_ISS = "https://file-idp.test/"
URL_ISS = "https://url-idp.test/"
RATE_ISS = "https://rate-limited-idp.test/"
HMAC_ISS = "https://shared-secret.test/"
DOWN_ISS = "https://down-idp.test/"
SECRET = "a-shared-secret-of-at-least-32-bytes!"

RSA_FILE, EC_FILE = rsa_key("file-rsa"), ec_key("file-ec")
RSA_URL, RSA_URL_NEXT, RSA_RATE = rsa_key("url-1"), rsa_key("url-2"), rsa_key("rate-1")
IMPOSTOR = rsa_key("file-rsa")  # same kid as RSA_FILE, another key
SHORT = rsa_key("file-rsa-1024", bits=1024)


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def idp() -> Iterator[Any]:
    with local_server() as srv:
        srv.docs["/url/jwks"] = jwks(RSA_URL)
        srv.docs["/rate/jwks"] = jwks(RSA_RATE)
        yield srv


@pytest.fixture(scope="module")
def client(idp: Any, tmp_path_factory: pytest.TempPathFactory, redis_up: None
           ) -> Iterator[TestClient]:
    tmp = tmp_path_factory.mktemp("tokens")
    jwks_file = tmp / "jwks.json"
    jwks_file.write_text(json.dumps(jwks(RSA_FILE, EC_FILE, SHORT)))
    issuers = [
        {"issuer": FILE_ISS, "audience": AUD, "jwks_file": str(jwks_file),
         "algorithms": ["RS256", "ES256"], "leeway_seconds": 30},
        {"issuer": URL_ISS, "audience": [AUD, "other-api"], "jwks_url": url_of(idp, "/url/jwks"),
         "tenant_claim": "org", "jwks_min_refetch_seconds": 0},
        {"issuer": RATE_ISS, "audience": AUD, "jwks_url": url_of(idp, "/rate/jwks"),
         "jwks_min_refetch_seconds": 3600, "tenants": ["tenant-a"]},
        {"issuer": HMAC_ISS, "audience": AUD, "hmac_secret": SECRET, "algorithms": ["HS256"]},
        {"issuer": DOWN_ISS, "audience": AUD,
         "jwks_url": f"http://127.0.0.1:{_closed_port()}/jwks", "jwks_timeout_seconds": 1},
    ]
    s = make_settings(tmp / "store", api=True, register_builtin=False, api_reaper=False,
                      oauth_issuers=issuers)
    with TestClient(create_app(s), raise_server_exceptions=False) as c:
        yield c
    purge(s)


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def file_token(**over: Any) -> str:
    return sign(RSA_FILE, claims(FILE_ISS, AUD, **over))


def refused(client: TestClient, token: str, code: str, status: int = 401) -> dict[str, Any]:
    r = client.get("/v1/meshes", headers=bearer(token))
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    body = r.json()
    assert body["code"] == code and body["type"] == f"/problems/{code}", body
    if status == 401:
        challenge = r.headers["www-authenticate"]
        assert challenge.startswith('Bearer realm="lineup", error="invalid_token"'), challenge
    return body


# ------------------------------------------------------------------ valid tokens


def test_rs256_and_es256_tokens_from_a_jwks_file_are_accepted(client: TestClient) -> None:
    assert client.get("/v1/meshes", headers=bearer(file_token())).status_code == 200
    es = sign(EC_FILE, claims(FILE_ISS, AUD))
    assert client.get("/v1/meshes", headers=bearer(es)).status_code == 200


def test_an_rs256_token_from_a_jwks_url_is_accepted(client: TestClient, idp: Any) -> None:
    tok = sign(RSA_URL, claims(URL_ISS, AUD, tenant=None, org="tenant-a"))
    r = client.get("/v1/meshes", headers=bearer(tok))
    assert r.status_code == 200, r.text
    assert idp.hits["/url/jwks"] >= 1


def test_an_hs256_token_is_accepted_only_from_an_issuer_with_a_shared_secret(
    client: TestClient,
) -> None:
    tok = jwt.encode(claims(HMAC_ISS, AUD), SECRET, algorithm="HS256")
    assert client.get("/v1/meshes", headers=bearer(tok)).status_code == 200
    # the same issuer's token signed with an RSA key: not its algorithm
    refused(client, sign(RSA_FILE, claims(HMAC_ISS, AUD)), "token-algorithm-refused")


def test_clock_skew_within_the_leeway_is_tolerated(client: TestClient) -> None:
    now = int(time.time())
    tok = file_token(exp=now - 10, nbf=now + 10, iat=now + 10)  # leeway is 30 s
    assert client.get("/v1/meshes", headers=bearer(tok)).status_code == 200


# ------------------------------------------------------------------ 401 targets


def test_an_expired_token_is_401_token_expired(client: TestClient) -> None:
    now = int(time.time())
    refused(client, file_token(iat=now - 600, nbf=now - 600, exp=now - 60), "token-expired")


def test_a_token_not_yet_valid_is_401(client: TestClient) -> None:
    now = int(time.time())
    refused(client, file_token(nbf=now + 120, exp=now + 600), "token-not-yet-valid")
    refused(client, file_token(iat=now + 120, exp=now + 600), "token-not-yet-valid")


def test_a_token_of_an_unknown_issuer_is_401(client: TestClient) -> None:
    refused(client, sign(RSA_FILE, claims("https://evil.test/", AUD)), "token-issuer-unknown")
    refused(client, file_token(iss=None), "token-issuer-unknown")


def test_a_token_for_another_audience_is_401(client: TestClient) -> None:
    refused(client, file_token(aud="someone-else"), "token-audience-invalid")
    refused(client, file_token(aud=None), "token-audience-invalid")
    # a list naming this API is fine; a list without it is not
    assert client.get("/v1/meshes", headers=bearer(file_token(aud=["x", AUD]))).status_code == 200
    refused(client, file_token(aud=["x", "y"]), "token-audience-invalid")


def test_a_token_naming_an_unknown_kid_is_401(client: TestClient) -> None:
    refused(client, sign(RSA_FILE, claims(FILE_ISS, AUD), kid="no-such-key"), "token-key-unknown")
    # two keys in the JWKS: a token without a kid cannot pick one
    refused(client, sign(RSA_FILE, claims(FILE_ISS, AUD), kid=None), "token-key-unknown")


def test_an_unsigned_alg_none_token_is_401(client: TestClient) -> None:
    for alg in ("none", "None", "NONE"):
        refused(client, unsigned(claims(FILE_ISS, AUD), kid=RSA_FILE.kid, alg=alg),
                "token-algorithm-refused")
        # an unsigned token with a signature part tacked on changes nothing
        refused(client, unsigned(claims(FILE_ISS, AUD), alg=alg) + "c2ln",
                "token-algorithm-refused")


def test_a_public_key_used_as_an_hmac_secret_is_401(client: TestClient) -> None:
    # the classic RS/HS confusion: HS256 "signed" with the issuer's published public key
    for secret in (RSA_FILE.public_pem, json.dumps(RSA_FILE.jwk()).encode()):
        tok = hs256_with(secret, claims(FILE_ISS, AUD), kid=RSA_FILE.kid)
        body = refused(client, tok, "token-algorithm-refused")
        assert "HS256" in body["detail"]


def test_a_key_of_the_wrong_type_for_the_alg_is_refused(client: TestClient) -> None:
    # an RS256 token naming the issuer's EC key
    tok = sign(RSA_FILE, claims(FILE_ISS, AUD), kid=EC_FILE.kid)
    refused(client, tok, "token-algorithm-refused")


def test_a_bad_signature_or_a_malformed_token_is_401_token_invalid(client: TestClient) -> None:
    refused(client, sign(IMPOSTOR, claims(FILE_ISS, AUD)), "token-invalid")
    refused(client, "abc.def.ghi", "token-invalid")
    good = file_token()
    head, payload, sig = good.split(".")
    forged = json.loads(b64url_decode(payload)) | {"tenant": "tenant-b"}
    refused(client, f"{head}.{b64url(json.dumps(forged).encode())}.{sig}", "token-invalid")
    refused(client, file_token(exp=None), "token-invalid")  # no expiry: never accepted
    with pytest.warns(UserWarning, match="1024 bits"):  # PyJWT warns the signer too
        short = sign(SHORT, claims(FILE_ISS, AUD))
    assert "1024 bits" in refused(client, short, "token-invalid")["detail"]


def test_a_token_without_a_tenant_is_401(client: TestClient) -> None:
    refused(client, file_token(tenant=None), "token-tenant-missing")
    refused(client, file_token(tenant="not a tenant!"), "token-tenant-missing")
    # the issuer may only name tenant-a
    tok = sign(RSA_RATE, claims(RATE_ISS, AUD, tenant="tenant-b"))
    refused(client, tok, "token-tenant-missing")


def test_unreachable_keys_are_503_not_a_client_error(client: TestClient) -> None:
    body = refused(client, sign(RSA_URL, claims(DOWN_ISS, AUD)), "token-keys-unavailable", 503)
    assert "could not be fetched" in body["detail"]
    r = client.get("/v1/meshes", headers=bearer(sign(RSA_URL, claims(DOWN_ISS, AUD))))
    assert r.status_code == 503  # not tried again within jwks_min_refetch_seconds (30) ...
    assert 1 <= int(r.headers["retry-after"]) <= 30  # ... and Retry-After says when it is


# ------------------------------------------------------------------ scopes


def test_a_read_only_token_is_403_on_a_post(client: TestClient) -> None:
    tok = file_token(scope="lineup:read")
    assert client.get("/v1/meshes", headers=bearer(tok)).status_code == 200
    r = upload(client, bearer(tok), tetra_obj(), "t.obj")
    assert r.status_code == 403, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    assert r.json()["code"] == "insufficient-scope"
    assert r.headers["www-authenticate"] == (
        'Bearer realm="lineup", error="insufficient_scope", scope="lineup:write"'
    )
    r = client.delete("/v1/meshes/m_whatever", headers=bearer(tok))
    assert r.status_code == 403 and r.json()["code"] == "insufficient-scope"


def test_a_write_only_token_cannot_read_and_scp_lists_count(client: TestClient) -> None:
    r = client.get("/v1/meshes", headers=bearer(file_token(scope="lineup:write")))
    assert r.status_code == 403
    assert 'scope="lineup:read"' in r.headers["www-authenticate"]
    refused(client, file_token(scope="openid profile"), "insufficient-scope", 403)
    tok = file_token(scope=None, scp=["lineup:read"])
    assert client.get("/v1/meshes", headers=bearer(tok)).status_code == 200


def test_api_keys_keep_full_access(client: TestClient) -> None:
    assert client.get("/v1/meshes", headers=A).status_code == 200
    r = upload(client, A, tetra_obj(), "t.obj")
    assert r.status_code in (200, 201), r.text


# ------------------------------------------------------------------ tenants


def test_the_tenant_claim_reaches_that_tenants_data_only(client: TestClient) -> None:
    tok_a = sign(RSA_URL, claims(URL_ISS, AUD, tenant=None, org="tenant-a"))
    tok_b = file_token(tenant="tenant-b")
    obj = tetra_obj().replace(b"v 0 0 1", b"v 0 0 1.5")  # a mesh of its own
    r = upload(client, bearer(tok_a), obj, "mine.obj")
    assert r.status_code in (200, 201), r.text
    mesh_id = r.json()["id"]
    assert client.get(f"/v1/meshes/{mesh_id}", headers=bearer(tok_a)).status_code == 200
    # tenant-a's API key sees it: tokens and keys name the same tenants
    assert client.get(f"/v1/meshes/{mesh_id}", headers=A).status_code == 200
    # another tenant's token does not (404, like a mesh that does not exist)
    r = client.get(f"/v1/meshes/{mesh_id}", headers=bearer(tok_b))
    assert r.status_code == 404, r.text
    ids_b = [m["id"] for m in client.get("/v1/meshes", headers=bearer(tok_b)).json()["items"]]
    assert mesh_id not in ids_b


# ------------------------------------------------------------------ JWKS URL behaviour


def test_key_rotation_fetches_the_new_kid_once(client: TestClient, idp: Any) -> None:
    old = sign(RSA_URL, claims(URL_ISS, AUD, tenant=None, org="tenant-a"))
    assert client.get("/v1/meshes", headers=bearer(old)).status_code == 200
    before = idp.hits["/url/jwks"]
    idp.docs["/url/jwks"] = jwks(RSA_URL, RSA_URL_NEXT)  # the issuer rotates
    new = sign(RSA_URL_NEXT, claims(URL_ISS, AUD, tenant=None, org="tenant-a"))
    for _ in range(3):
        assert client.get("/v1/meshes", headers=bearer(new)).status_code == 200
    assert client.get("/v1/meshes", headers=bearer(old)).status_code == 200
    assert idp.hits["/url/jwks"] == before + 1


def test_unknown_kids_do_not_hammer_the_issuer(client: TestClient, idp: Any) -> None:
    ok = sign(RSA_RATE, claims(RATE_ISS, AUD))
    assert client.get("/v1/meshes", headers=bearer(ok)).status_code == 200
    before = idp.hits["/rate/jwks"]
    for i in range(5):
        refused(client, sign(RSA_RATE, claims(RATE_ISS, AUD), kid=f"guess-{i}"),
                "token-key-unknown")
    assert idp.hits["/rate/jwks"] == before  # min refetch 3600 s: no fetch at all


# ------------------------------------------------------------------ configuration


@pytest.mark.parametrize("entry, message", [
    ({"algorithms": ["none"]}, "not accepted"),
    ({"algorithms": ["HS256"]}, "explicit hmac_secret"),
    ({"algorithms": ["RS256", "HS256"], "hmac_secret": SECRET, "jwks_url": None},
     "must be HS"),
    ({"hmac_secret": SECRET}, "exactly one of"),
    ({"jwks_url": None}, "exactly one of"),
    ({"jwks_url": "file:///etc/jwks"}, "http(s) URL"),
    ({"algorithms": ["HS512"], "hmac_secret": SECRET, "jwks_url": None}, ">= 64 bytes"),
])
def test_unsafe_issuer_configurations_are_refused(entry: dict[str, Any], message: str) -> None:
    base = {"issuer": "https://x.test/", "audience": AUD, "jwks_url": "https://x.test/jwks"}
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        IssuerConfig.model_validate(base | entry)


def test_a_missing_jwks_file_fails_at_start(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="cannot read the JWKS file"):
        TokenVerifier([{"issuer": "https://x.test/", "audience": AUD,
                        "jwks_file": str(tmp_path / "missing.json")}])


def test_api_keys_that_look_like_jwts_are_refused() -> None:
    with pytest.raises(ValueError, match="taken for a JWT"):
        KeyRing({"part-one.two.three-0123": "tenant-a"})  # 16+ characters


def test_the_example_configuration_in_the_docs_is_valid() -> None:
    doc = (Path(__file__).resolve().parents[2] / "docs" / "api.md").read_text()
    example = doc.split("LINEUP_OAUTH_ISSUERS='", 1)[1].split("'", 1)[0]
    entries = json.loads(example)
    assert len(entries) == 2
    for entry in entries:
        IssuerConfig.model_validate(entry)


def test_a_jwks_url_is_kept_for_its_ttl_and_stale_keys_outlive_an_outage(idp: Any) -> None:
    now = [0.0]
    idp.docs["/ttl/jwks"] = jwks(RSA_URL)
    keys = _UrlKeys(url_of(idp, "/ttl/jwks"), ttl=300, min_refetch=30, timeout=2,
                    clock=lambda: now[0])
    assert keys.key(RSA_URL.kid, fetch=True)["kid"] == RSA_URL.kid
    now[0] = 299
    keys.key(RSA_URL.kid, fetch=False)  # cached: no fetch needed
    assert idp.hits["/ttl/jwks"] == 1
    now[0] = 301
    with pytest.raises(_FetchNeeded):  # the async path then fetches in a thread
        keys.key(RSA_URL.kid, fetch=False)
    del idp.docs["/ttl/jwks"]  # the issuer is down (404)
    assert keys.key(RSA_URL.kid, fetch=True)["kid"] == RSA_URL.kid  # stale keys keep serving
    assert idp.hits["/ttl/jwks"] == 2
    keys.key(RSA_URL.kid, fetch=False)  # and no new attempt within min_refetch
    with pytest.raises(TokenError) as te:
        keys.key("unknown", fetch=True)
    assert te.value.code == "token-key-unknown" and idp.hits["/ttl/jwks"] == 2
