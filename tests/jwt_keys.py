"""Signing keys, JWKS documents and tokens made in the tests (no identity provider).

Keys are minted with ``cryptography`` and tokens signed with PyJWT; :class:`JwksServer`
serves a (mutable) JWKS from 127.0.0.1 and counts how often it was fetched.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import jwt
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import ec, rsa
from jwt.algorithms import ECAlgorithm, RSAAlgorithm


@dataclass
class SigningKey:
    kid: str
    alg: str
    private: Any

    @property
    def public_pem(self) -> bytes:
        return self.private.public_key().public_bytes(
            serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo
        )

    def jwk(self) -> dict[str, Any]:
        algo = RSAAlgorithm if self.alg.startswith(("RS", "PS")) else ECAlgorithm
        d = algo.to_jwk(self.private.public_key(), as_dict=True)
        d.update(kid=self.kid, alg=self.alg, use="sig")
        return d


def rsa_key(kid: str | None = None, alg: str = "RS256", bits: int = 2048) -> SigningKey:
    priv = rsa.generate_private_key(public_exponent=65537, key_size=bits)
    return SigningKey(kid or f"rsa-{uuid.uuid4().hex[:8]}", alg, priv)


def ec_key(kid: str | None = None) -> SigningKey:
    return SigningKey(kid or f"ec-{uuid.uuid4().hex[:8]}", "ES256",
                      ec.generate_private_key(ec.SECP256R1()))


def jwks(*keys: SigningKey) -> dict[str, Any]:
    return {"keys": [k.jwk() for k in keys]}


def claims(issuer: str, audience: str | list[str], **over: Any) -> dict[str, Any]:
    """Ordinary access-token claims, valid for 5 minutes; ``None`` values are dropped."""
    now = int(time.time())
    base: dict[str, Any] = {
        "iss": issuer, "aud": audience, "sub": "client-1", "iat": now, "nbf": now,
        "exp": now + 300, "tenant": "tenant-a", "scope": "lineup:read lineup:write",
    }
    base.update(over)
    return {k: v for k, v in base.items() if v is not None}


def sign(key: SigningKey, payload: dict[str, Any], *, alg: str | None = None,
         kid: str | None | bool = True, headers: dict[str, Any] | None = None) -> str:
    h = dict(headers or {})
    if kid is True:
        h["kid"] = key.kid
    elif isinstance(kid, str):
        h["kid"] = kid
    return jwt.encode(payload, key.private, algorithm=alg or key.alg, headers=h)


def b64url(data: bytes) -> str:
    return base64.urlsafe_b64encode(data).rstrip(b"=").decode()


def b64url_decode(s: str) -> bytes:
    return base64.urlsafe_b64decode(s + "=" * (-len(s) % 4))


def unsigned(payload: dict[str, Any], kid: str | None = None, alg: str = "none") -> str:
    """An ``alg: none`` token (PyJWT will not make one for us)."""
    header = {"alg": alg, "typ": "JWT", **({"kid": kid} if kid else {})}
    return f"{b64url(json.dumps(header).encode())}.{b64url(json.dumps(payload).encode())}."


def hs256_with(secret: bytes, payload: dict[str, Any], kid: str | None = None) -> str:
    """HS256 by hand: PyJWT refuses a PEM public key as an HMAC secret, an attacker won't."""
    header = {"alg": "HS256", "typ": "JWT", **({"kid": kid} if kid else {})}
    signing_input = f"{b64url(json.dumps(header).encode())}.{b64url(json.dumps(payload).encode())}"
    mac = hmac.new(secret, signing_input.encode(), hashlib.sha256).digest()
    return f"{signing_input}.{b64url(mac)}"


class _Handler(BaseHTTPRequestHandler):
    server: _Server

    def do_GET(self) -> None:  # noqa: N802
        doc = self.server.docs.get(self.path)
        self.server.hits[self.path] = self.server.hits.get(self.path, 0) + 1
        if doc is None:
            self.send_response(404)
            self.end_headers()
            return
        body = json.dumps(doc).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def do_POST(self) -> None:  # noqa: N802
        handler = self.server.post.get(self.path)
        length = int(self.headers.get("Content-Length") or 0)
        body = self.rfile.read(length)
        self.server.hits[self.path] = self.server.hits.get(self.path, 0) + 1
        if handler is None:
            self.send_response(404)
            self.end_headers()
            return
        status, doc = handler(dict(self.headers), body)
        out = json.dumps(doc).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(out)))
        self.end_headers()
        self.wfile.write(out)

    def log_message(self, *args: Any) -> None:
        pass


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    docs: dict[str, Any]
    post: dict[str, Callable[[dict[str, str], bytes], tuple[int, Any]]]
    hits: dict[str, int]


@contextmanager
def local_server() -> Iterator[_Server]:
    """An HTTP server on 127.0.0.1: ``docs[path]`` answers GET, ``post[path]`` POST."""
    srv = _Server(("127.0.0.1", 0), _Handler)
    srv.docs, srv.post, srv.hits = {}, {}, {}
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    try:
        yield srv
    finally:
        srv.shutdown()
        srv.server_close()


def url_of(srv: _Server, path: str) -> str:
    return f"http://127.0.0.1:{srv.server_address[1]}{path}"
