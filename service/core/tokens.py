"""OAuth2 / OIDC bearer tokens: JWTs checked against the issuers the operator trusts.

An integration that gets access tokens from its identity provider (client credentials,
say) sends them like an API key, ``Authorization: Bearer <JWT>``. A token is accepted
when all of this holds:

* its ``iss`` is one of the configured issuers (``LINEUP_OAUTH_ISSUERS``, a JSON list of
  :class:`IssuerConfig`), compared exactly;
* its header's ``alg`` is one of *that issuer's* ``algorithms``. ``none`` is never one,
  and an HMAC algorithm (``HS256`` ...) only for an issuer configured with a shared
  ``hmac_secret`` (then it has no JWKS; the secret has at least the hash's size in
  bytes): a key from a JWKS is never used as an HMAC secret, so a token "signed" with an
  issuer's public key is refused;
* it is signed by a key of the issuer: the JWKS key named by the header's ``kid``
  (a JWKS with one key serves tokens without ``kid``), of a type that fits ``alg``, RSA
  keys of at least 2048 bits (the header's ``jwk`` / ``jku`` / ``x5u`` are ignored);
* ``exp`` is present and not passed, ``nbf`` / ``iat`` not in the future, both with
  ``leeway_seconds`` of clock skew; ``aud`` names the issuer's ``audience``;
* the claim ``tenant_claim`` (default ``"tenant"``) holds a tenant name (and one of the
  issuer's ``tenants`` when that list is given).

Its scopes come from ``scope`` (space-separated, RFC 9068) or ``scp`` (a list or a
string); the API asks for ``lineup:read`` on GET/HEAD and ``lineup:write`` on the rest.

JWKS come from a file (read when the app is built: a bad file fails the start) or a URL
(fetched with ``httpx`` on first use, kept ``jwks_cache_seconds``, fetched again early
when a token names a ``kid`` it does not hold -- at most once per
``jwks_min_refetch_seconds`` -- which is how a key rotation is picked up). When the URL
cannot be reached the keys already held keep serving; with none held the answer is a
503 ``token-keys-unavailable``.

Every refusal is a :class:`TokenError` with a stable problem ``code``; see
``docs/api.md`` for the table.
"""

from __future__ import annotations

import json
import logging
import re
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import jwt
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator
from starlette.concurrency import run_in_threadpool

log = logging.getLogger("lineup.api.tokens")

READ_SCOPE = "lineup:read"
WRITE_SCOPE = "lineup:write"

_ASYMMETRIC = {
    "RS256", "RS384", "RS512", "PS256", "PS384", "PS512",
    "ES256", "ES384", "ES512", "EdDSA",
}
_HMAC = {"HS256", "HS384", "HS512"}
# which JWK key types (and EC curves) may verify which algorithm
_EC_CURVE = {"ES256": "P-256", "ES384": "P-384", "ES512": "P-521"}
_TENANT_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$")


def looks_like_jwt(credential: str) -> bool:
    """A compact JWS has exactly three dot-separated parts (API keys have no two dots)."""
    return credential.count(".") == 2


class TokenError(Exception):
    """A token was refused: ``status`` (401, or 503), problem ``code``, ``detail``."""

    def __init__(self, code: str, detail: str, status: int = 401,
                 retry_after: float | None = None) -> None:
        super().__init__(detail)
        self.code = code
        self.detail = detail
        self.status = status
        self.retry_after = retry_after  # for a 503: seconds until the keys are tried again


class _FetchNeeded(Exception):  # noqa: N818 - control flow: "run me again, fetching allowed"
    pass


@dataclass(frozen=True)
class TokenPrincipal:
    """Who a valid token speaks for."""

    tenant: str
    scopes: frozenset[str]
    issuer: str
    subject: str | None


class IssuerConfig(BaseModel):
    """One trusted issuer (an entry of ``LINEUP_OAUTH_ISSUERS``)."""

    model_config = ConfigDict(extra="forbid")

    issuer: str = Field(min_length=1, description="The tokens' exact `iss`.")
    audience: str | list[str] = Field(
        description="The `aud` (one of them) a token must name: this API's identifier."
    )
    jwks_url: str | None = Field(None, description="Where the issuer publishes its JWKS.")
    jwks_file: Path | None = Field(None, description="A JWKS on disk (read at start).")
    hmac_secret: str | None = Field(
        None, description="A shared secret: only then may `algorithms` be HS256/384/512."
    )
    algorithms: list[str] = Field(
        default_factory=lambda: ["RS256"], min_length=1,
        description="The `alg`s accepted from this issuer (never `none`).",
    )
    tenant_claim: str = Field("tenant", min_length=1, description="Claim naming the tenant.")
    tenants: list[str] | None = Field(
        None, description="When given: the only tenants this issuer may name."
    )
    leeway_seconds: float = Field(30.0, ge=0, le=600, description="Clock skew allowed.")
    jwks_cache_seconds: float = Field(300.0, gt=0, description="How long a fetched JWKS is used.")
    jwks_min_refetch_seconds: float = Field(
        30.0, ge=0, description="At most one early fetch per this many seconds (unknown kid)."
    )
    jwks_timeout_seconds: float = Field(5.0, gt=0, le=60, description="Per JWKS fetch.")

    @field_validator("algorithms")
    @classmethod
    def _known_algorithms(cls, v: list[str]) -> list[str]:
        for alg in v:
            if alg not in _ASYMMETRIC | _HMAC:
                raise ValueError(
                    f"algorithm {alg!r} is not accepted; choose from "
                    f"{', '.join(sorted(_ASYMMETRIC | _HMAC))}"
                )
        return v

    @model_validator(mode="after")
    def _one_key_source(self) -> IssuerConfig:
        sources = [s for s in (self.jwks_url, self.jwks_file, self.hmac_secret) if s]
        if len(sources) != 1:
            raise ValueError(
                f"issuer {self.issuer!r}: give exactly one of jwks_url, jwks_file, hmac_secret"
            )
        hmac = [a for a in self.algorithms if a in _HMAC]
        if self.hmac_secret is not None:
            if len(hmac) != len(self.algorithms):
                raise ValueError(
                    f"issuer {self.issuer!r} has an hmac_secret: its algorithms must be HS*"
                )
            need = max(int(a[2:]) // 8 for a in self.algorithms)  # RFC 7518 3.2: >= hash size
            if len(self.hmac_secret.encode()) < need:
                raise ValueError(
                    f"issuer {self.issuer!r}: hmac_secret needs >= {need} bytes for "
                    f"{', '.join(self.algorithms)}"
                )
        elif hmac:
            raise ValueError(
                f"issuer {self.issuer!r}: {', '.join(hmac)} needs an explicit hmac_secret "
                "(a JWKS key is never used as an HMAC secret)"
            )
        if self.jwks_url is not None and not self.jwks_url.startswith(("https://", "http://")):
            raise ValueError(f"issuer {self.issuer!r}: jwks_url must be an http(s) URL")
        if self.tenants is not None:
            for t in self.tenants:
                if not _TENANT_RE.match(t):
                    raise ValueError(f"issuer {self.issuer!r}: bad tenant name {t!r}")
        return self


# ------------------------------------------------------------------ key sources


def _parse_jwks(doc: Any, where: str) -> dict[str, dict[str, Any]]:
    """``{kid: jwk}`` of the signing keys of a JWKS document (oct keys dropped)."""
    if not isinstance(doc, dict) or not isinstance(doc.get("keys"), list):
        raise ValueError(f"{where} is not a JWKS (an object with a 'keys' list)")
    keys: dict[str, dict[str, Any]] = {}
    for i, k in enumerate(doc["keys"]):
        if not isinstance(k, dict) or k.get("kty") not in ("RSA", "EC", "OKP"):
            continue  # symmetric ("oct") or malformed: never a verification key here
        if k.get("use", "sig") != "sig":
            continue
        keys[str(k.get("kid", f"#{i}"))] = k
    return keys


class _KeySource:
    """Keys of one issuer: ``key(kid, fetch)`` gives a JWK dict or raises."""

    def key(self, kid: str | None, *, fetch: bool) -> dict[str, Any]:
        raise NotImplementedError

    @staticmethod
    def _pick(keys: Mapping[str, dict[str, Any]], kid: str | None) -> dict[str, Any] | None:
        if kid is None:
            return next(iter(keys.values())) if len(keys) == 1 else None
        return keys.get(kid)


class _FileKeys(_KeySource):
    def __init__(self, path: Path) -> None:
        try:
            doc = json.loads(Path(path).expanduser().read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"cannot read the JWKS file {path}: {exc}") from exc
        self.keys = _parse_jwks(doc, str(path))
        if not self.keys:
            raise ValueError(f"the JWKS file {path} has no RSA/EC/OKP signing key")

    def key(self, kid: str | None, *, fetch: bool) -> dict[str, Any]:
        k = self._pick(self.keys, kid)
        if k is None:
            raise TokenError("token-key-unknown", _unknown_kid(kid))
        return k


class _UrlKeys(_KeySource):
    """A JWKS URL: cached for ``ttl`` s, fetched early on an unknown kid (rate-limited)."""

    def __init__(self, url: str, *, ttl: float, min_refetch: float, timeout: float,
                 clock: Callable[[], float] = time.monotonic,
                 http: httpx.Client | None = None) -> None:
        self.url, self.ttl, self.min_refetch, self.timeout = url, ttl, min_refetch, timeout
        self.clock = clock
        self._http = http
        self._lock = threading.Lock()
        self.keys: dict[str, dict[str, Any]] | None = None
        self.fetched_at = -float("inf")  # last successful fetch
        self.tried_at = -float("inf")  # last attempt, successful or not
        self.fetches = 0

    def key(self, kid: str | None, *, fetch: bool) -> dict[str, Any]:
        keys, now, seen = self.keys, self.clock(), self.tried_at
        recent = now - seen < self.min_refetch  # no fetch now: rate limit
        if keys is not None:
            k = self._pick(keys, kid)
            if k is not None and (recent or now - self.fetched_at < self.ttl):
                return k  # fresh, or stale while the issuer was just tried
            if k is None and recent:
                raise TokenError("token-key-unknown", _unknown_kid(kid))
        elif recent:
            raise self._unavailable(self.min_refetch - (now - seen))
        if not fetch:
            raise _FetchNeeded
        self._refresh(seen, stale_ok=keys is not None)
        k = self._pick(self.keys or {}, kid)
        if k is None:
            raise TokenError("token-key-unknown", _unknown_kid(kid))
        return k

    def _refresh(self, seen: float, *, stale_ok: bool) -> None:
        with self._lock:
            if self.tried_at != seen and self.keys is not None:
                return  # another request fetched while this one waited for the lock
            self.tried_at = self.clock()
            try:
                self.fetches += 1
                http = self._http or httpx.Client(timeout=self.timeout, follow_redirects=False)
                try:
                    resp = http.get(self.url, headers={"Accept": "application/json"})
                finally:
                    if self._http is None:
                        http.close()
                resp.raise_for_status()
                keys = _parse_jwks(resp.json(), self.url)
            except (httpx.HTTPError, ValueError) as exc:
                log.warning("fetching the JWKS %s failed: %s", self.url, exc)
                if not stale_ok:
                    raise self._unavailable(self.min_refetch) from exc
                return  # keep serving the keys already held
            self.keys, self.fetched_at = keys, self.clock()


    def _unavailable(self, wait: float) -> TokenError:
        return TokenError("token-keys-unavailable",
                          f"the issuer's keys could not be fetched from {self.url}", 503,
                          retry_after=max(1.0, wait))


def _unknown_kid(kid: str | None) -> str:
    if kid is None:
        return "the token names no key ('kid') and the issuer has more than one"
    return f"the issuer has no key with kid {kid!r}"


# ------------------------------------------------------------------ verification


def _key_fits(jwk_: Mapping[str, Any], alg: str) -> bool:
    kty = jwk_.get("kty")
    if "alg" in jwk_ and jwk_["alg"] != alg:
        return False
    if alg.startswith(("RS", "PS")):
        return kty == "RSA"
    if alg.startswith("ES"):
        return kty == "EC" and jwk_.get("crv") == _EC_CURVE.get(alg)
    if alg == "EdDSA":
        return kty == "OKP" and jwk_.get("crv") in ("Ed25519", "Ed448")
    return False


def _scopes(claims: Mapping[str, Any]) -> frozenset[str]:
    raw = claims.get("scope", claims.get("scp", ""))
    if isinstance(raw, str):
        return frozenset(raw.split())
    if isinstance(raw, list):
        return frozenset(s for s in raw if isinstance(s, str))
    return frozenset()


class _Issuer:
    def __init__(self, cfg: IssuerConfig) -> None:
        self.cfg = cfg
        self.source: _KeySource | None = None
        if cfg.jwks_file is not None:
            self.source = _FileKeys(cfg.jwks_file)
        elif cfg.jwks_url is not None:
            self.source = _UrlKeys(cfg.jwks_url, ttl=cfg.jwks_cache_seconds,
                                   min_refetch=cfg.jwks_min_refetch_seconds,
                                   timeout=cfg.jwks_timeout_seconds)
        self._pyjwk: dict[tuple[str, str], jwt.PyJWK] = {}

    def verification_key(self, header: Mapping[str, Any], *, fetch: bool) -> Any:
        alg = header["alg"]
        if self.source is None:  # a shared secret, explicitly configured
            return self.cfg.hmac_secret
        kid = header.get("kid")
        if kid is not None and not isinstance(kid, str):
            raise TokenError("token-invalid", "the token's 'kid' is not a string")
        jwk_ = self.source.key(kid, fetch=fetch)
        if not _key_fits(jwk_, alg):
            raise TokenError(
                "token-algorithm-refused",
                f"the token says alg {alg!r} but its key (kid {jwk_.get('kid')!r}) is a "
                f"{jwk_.get('kty')} key for {jwk_.get('alg') or jwk_.get('crv') or 'another alg'}",
            )
        cache_key = (json.dumps(jwk_, sort_keys=True), alg)
        pk = self._pyjwk.get(cache_key)
        if pk is None:
            try:
                pk = jwt.PyJWK(dict(jwk_), algorithm=alg)
            except jwt.PyJWTError as exc:
                raise TokenError("token-key-unknown",
                                 f"the issuer's key is unusable: {exc}") from exc
            if len(self._pyjwk) > 64:
                self._pyjwk.clear()
            self._pyjwk[cache_key] = pk
        return pk


class TokenVerifier:
    """Checks JWTs against the configured issuers (see the module docstring)."""

    def __init__(self, issuers: Iterable[IssuerConfig | Mapping[str, Any]]) -> None:
        self.issuers: dict[str, _Issuer] = {}
        for raw in issuers:
            cfg = raw if isinstance(raw, IssuerConfig) else IssuerConfig.model_validate(raw)
            if cfg.issuer in self.issuers:
                raise ValueError(f"issuer {cfg.issuer!r} is configured twice")
            self.issuers[cfg.issuer] = _Issuer(cfg)

    def __len__(self) -> int:
        return len(self.issuers)

    def verify(self, token: str, *, fetch: bool = True) -> TokenPrincipal:
        """The principal of a valid token; :class:`TokenError` otherwise.

        With ``fetch=False`` a JWKS that would have to be fetched raises the internal
        ``_FetchNeeded`` instead (the async caller then retries in a thread).
        """
        try:
            header = jwt.get_unverified_header(token)
            unverified = jwt.decode(token, options={"verify_signature": False})
        except jwt.PyJWTError as exc:
            raise TokenError("token-invalid", f"the token is not a well-formed JWT: {exc}") from exc
        alg = header.get("alg")
        if not isinstance(alg, str) or alg.lower() == "none":
            raise TokenError("token-algorithm-refused", "unsigned tokens (alg 'none') are refused")
        iss = unverified.get("iss")
        issuer = self.issuers.get(iss) if isinstance(iss, str) else None
        if issuer is None:
            raise TokenError(
                "token-issuer-unknown",
                f"the token's issuer {iss!r} is not one this service trusts"
                if iss is not None else "the token has no 'iss' claim",
            )
        cfg = issuer.cfg
        if alg not in cfg.algorithms:
            raise TokenError(
                "token-algorithm-refused",
                f"issuer {cfg.issuer!r} signs with {', '.join(cfg.algorithms)}, not {alg!r}",
            )
        key = issuer.verification_key(header, fetch=fetch)
        try:
            claims = jwt.decode(
                token, key, algorithms=[alg], audience=cfg.audience, issuer=cfg.issuer,
                leeway=cfg.leeway_seconds,
                # short RSA keys (< 2048 bits) are refused, not merely warned about
                options={"require": ["exp", "iss", "aud"], "verify_iat": True,
                         "enforce_minimum_key_length": True},
            )
        except jwt.ExpiredSignatureError as exc:
            raise TokenError("token-expired", "the token has expired") from exc
        except jwt.ImmatureSignatureError as exc:
            raise TokenError("token-not-yet-valid", f"the token is not valid yet: {exc}") from exc
        except jwt.InvalidAudienceError as exc:
            raise TokenError("token-audience-invalid",
                             f"the token is not meant for this service (aud must name "
                             f"{cfg.audience!r})") from exc
        except jwt.MissingRequiredClaimError as exc:
            code = "token-audience-invalid" if exc.claim == "aud" else "token-invalid"
            raise TokenError(code, f"the token has no {exc.claim!r} claim") from exc
        except jwt.InvalidIssuerError as exc:
            raise TokenError("token-issuer-unknown", str(exc)) from exc
        except jwt.InvalidAlgorithmError as exc:
            raise TokenError("token-algorithm-refused", str(exc)) from exc
        except jwt.InvalidKeyError as exc:
            raise TokenError("token-invalid", f"the issuer's key is refused: {exc}") from exc
        except jwt.PyJWTError as exc:  # bad signature, malformed claims
            raise TokenError("token-invalid", f"the token is not valid: {exc}") from exc
        tenant = claims.get(cfg.tenant_claim)
        if not isinstance(tenant, str) or not _TENANT_RE.match(tenant):
            raise TokenError(
                "token-tenant-missing",
                f"the token's {cfg.tenant_claim!r} claim must name a tenant "
                "(1-64 letters, digits, '.', '_' or '-')",
            )
        if cfg.tenants is not None and tenant not in cfg.tenants:
            raise TokenError(
                "token-tenant-missing",
                f"issuer {cfg.issuer!r} may not speak for tenant {tenant!r}",
            )
        sub = claims.get("sub")
        return TokenPrincipal(tenant=tenant, scopes=_scopes(claims), issuer=cfg.issuer,
                              subject=sub if isinstance(sub, str) else None)

    async def verify_async(self, token: str) -> TokenPrincipal:
        """:meth:`verify` without blocking the event loop on a JWKS fetch."""
        try:
            return self.verify(token, fetch=False)
        except _FetchNeeded:
            return await run_in_threadpool(self.verify, token)
