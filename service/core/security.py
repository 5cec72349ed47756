"""API keys, bearer tokens and tenants.

Every request under ``/v1`` carries ``Authorization: Bearer <key>``; each key belongs
to one tenant (``LINEUP_API_KEYS="<key>=tenant-a,<key>=tenant-b"``, keys of at least
16 characters, and/or a file named by ``LINEUP_API_KEYS_FILE`` with one
``key=tenant`` per line, see :meth:`jobs.config.Settings.api_key_map`).

Keys are kept only as SHA-256 digests, and a presented key is looked up by its digest:
the comparison of secrets therefore never runs over the raw key bytes, so response
times do not leak how much of a guessed key was right.

Beside the keys, OAuth2 / OIDC access tokens (JWTs) of the configured issuers are
accepted in the same header (:mod:`service.core.tokens`): a credential with exactly two
dots is a JWT, anything else an API key (keys with two dots are refused when configured,
and :func:`generate_key` never makes one). A key has full access; a token only its
scopes: ``lineup:read`` for GET/HEAD, ``lineup:write`` for every other method
(:class:`Authenticator`).

Tenant isolation is enforced by the routes (every lookup is scoped by tenant, and a
resource of another tenant is answered exactly like a missing one: 404, so ids cannot
be enumerated across tenants); this module only says *who* is asking.
"""

from __future__ import annotations

import hashlib
import math
import secrets
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from jobs.config import MIN_API_KEY_LENGTH, TENANT_RE
from service.core.problems import ApiProblem
from service.core.tokens import (
    READ_SCOPE,
    WRITE_SCOPE,
    TokenError,
    TokenVerifier,
    looks_like_jwt,
)

_TENANT_RE = TENANT_RE
_WWW_AUTH = {"WWW-Authenticate": 'Bearer realm="lineup"'}


def _digest(key: str) -> bytes:
    return hashlib.sha256(key.encode("utf-8")).digest()


class KeyRing:
    """Maps API keys to tenant names."""

    def __init__(self, keys: Mapping[str, str]) -> None:
        self._by_digest: dict[bytes, str] = {}
        for key, tenant in keys.items():
            if not _TENANT_RE.match(tenant):
                raise ValueError(
                    f"tenant name {tenant!r} must be 1-64 letters, digits, '.', '_' or '-'"
                )
            if len(key) < MIN_API_KEY_LENGTH:
                raise ValueError(f"API key for tenant {tenant!r} is shorter than "
                                 f"{MIN_API_KEY_LENGTH} characters")
            if looks_like_jwt(key):
                raise ValueError(
                    f"API key for tenant {tenant!r} has two '.' and would be taken for a JWT"
                )
            self._by_digest[_digest(key)] = tenant

    def __len__(self) -> int:
        return len(self._by_digest)

    @property
    def tenants(self) -> set[str]:
        return set(self._by_digest.values())

    def tenant_for(self, key: str) -> str | None:
        """The tenant owning ``key``, or ``None``."""
        return self._by_digest.get(_digest(key))

    def authenticate(self, authorization: str | None) -> str:
        """Tenant of an ``Authorization`` header value; raises a 401 problem otherwise."""
        if not authorization:
            raise ApiProblem(
                401,
                "missing-credentials",
                "send your API key as 'Authorization: Bearer <key>'",
                headers=_WWW_AUTH,
            )
        scheme, _, token = authorization.strip().partition(" ")
        token = token.strip()
        if scheme.lower() != "bearer" or not token:
            raise ApiProblem(
                401,
                "invalid-credentials",
                "the Authorization header must have the form 'Bearer <key>'",
                headers=_WWW_AUTH,
            )
        tenant = self.tenant_for(token)
        if tenant is None:
            raise ApiProblem(
                401, "invalid-credentials", "the API key is not valid", headers=_WWW_AUTH
            )
        return tenant


_READ_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


@dataclass(frozen=True)
class Principal:
    """Who is asking: the tenant, and the scopes (``None``: an API key, full access)."""

    tenant: str
    scopes: frozenset[str] | None = None
    via: str = "api-key"  # or "token"
    subject: str | None = None

    def allows(self, scope: str) -> bool:
        return self.scopes is None or scope in self.scopes


def required_scope(method: str) -> str:
    """``lineup:read`` for GET/HEAD(/OPTIONS), ``lineup:write`` for anything else."""
    return READ_SCOPE if method.upper() in _READ_METHODS else WRITE_SCOPE


class Authenticator:
    """API keys (:class:`KeyRing`) and bearer tokens (:class:`TokenVerifier`) together."""

    def __init__(self, keyring: KeyRing, tokens: TokenVerifier | None = None) -> None:
        self.keyring = keyring
        self.tokens = tokens if tokens is not None else TokenVerifier([])

    async def authenticate(self, authorization: str | None, method: str) -> Principal:
        """The principal of an ``Authorization`` header, allowed ``method``; else a problem.

        401 for missing or refused credentials (a token's problem code says why), 403
        ``insufficient-scope`` for a valid token without the method's scope.
        """
        credential = _bearer_credential(authorization)
        if not looks_like_jwt(credential):
            return Principal(self.keyring.authenticate(authorization))
        try:
            tok = await self.tokens.verify_async(credential)
        except TokenError as exc:
            if exc.status == 401:
                raise ApiProblem(401, exc.code, exc.detail, headers=_token_challenge(exc)) from None
            wait = math.ceil(exc.retry_after) if exc.retry_after is not None else 5
            raise ApiProblem(exc.status, exc.code, exc.detail,
                             headers={"Retry-After": str(wait)}) from None
        who = Principal(tok.tenant, tok.scopes, "token", tok.subject)
        scope = required_scope(method)
        if not who.allows(scope):
            raise ApiProblem(
                403,
                "insufficient-scope",
                f"this token lacks the scope {scope!r} that {method.upper()} requests need "
                f"(it has: {' '.join(sorted(tok.scopes)) or 'none'})",
                headers={"WWW-Authenticate":
                         f'Bearer realm="lineup", error="insufficient_scope", scope="{scope}"'},
                required_scope=scope,
            )
        return who


def _bearer_credential(authorization: str | None) -> str:
    """The credential of a ``Bearer`` header (the KeyRing answers the malformed cases)."""
    if not authorization:
        return ""
    scheme, _, credential = authorization.strip().partition(" ")
    return credential.strip() if scheme.lower() == "bearer" else ""


def _token_challenge(exc: TokenError) -> dict[str, str]:
    # RFC 6750 section 3: the reason travels in the challenge too
    desc = "".join(c if " " <= c <= "~" and c not in '"\\' else "'" for c in exc.detail)
    return {"WWW-Authenticate":
            f'Bearer realm="lineup", error="invalid_token", error_description="{desc}"'}


def generate_key() -> str:
    """A fresh random API key (URL-safe, 256 bits)."""
    return "lk_" + secrets.token_urlsafe(32)


def ensure_local_key_file(path: Path, tenant: str = "local") -> str:
    """Make sure ``path`` holds a key for ``tenant`` (the embedded default); return it.

    Used by ``lineup serve``: the file is created with mode 0600 on first start and
    reused afterwards, so the key a user copied keeps working across restarts.
    """
    path = Path(path)
    if path.is_file():
        for line in path.read_text().splitlines():
            key, sep, who = line.split("#", 1)[0].strip().partition("=")
            if sep and who.strip() == tenant and key.strip():
                return key.strip()
    key = generate_key()
    path.parent.mkdir(parents=True, exist_ok=True)
    existing = path.read_text() if path.is_file() else "# lineup API keys: key=tenant\n"
    path.write_text(existing + f"{key}={tenant}\n")
    path.chmod(0o600)
    return key
