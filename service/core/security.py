"""API keys and tenants.

Every request under ``/v1`` carries ``Authorization: Bearer <key>``; each key belongs
to one tenant (``LINEUP_API_KEYS="key1=tenant-a,key2=tenant-b"`` and/or a file named
by ``LINEUP_API_KEYS_FILE`` with one ``key=tenant`` per line, see
:meth:`jobs.config.Settings.api_key_map`).

Keys are kept only as SHA-256 digests, and a presented key is looked up by its digest:
the comparison of secrets therefore never runs over the raw key bytes, so response
times do not leak how much of a guessed key was right.

Tenant isolation is enforced by the routes (every lookup is scoped by tenant, and a
resource of another tenant is answered exactly like a missing one: 404, so ids cannot
be enumerated across tenants); this module only says *who* is asking.
"""

from __future__ import annotations

import hashlib
import re
import secrets
from collections.abc import Mapping
from pathlib import Path

from service.core.problems import ApiProblem

_TENANT_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$")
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
            if len(key) < 8:
                raise ValueError(f"API key for tenant {tenant!r} is shorter than 8 characters")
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
