"""Bearer tokens for the client: a token provider per request, OAuth2 client credentials.

``LineupClient(url, token_provider=provider)`` asks ``provider()`` for a token before
every request (so a provider can refresh it) and sends ``Authorization: Bearer <token>``.
:class:`AsyncLineupClient` also takes an ``async`` provider. When the service answers
401, a provider with an ``invalidate()`` method is told so and asked once more, and the
request is sent again with the new token.

:class:`ClientCredentials` is such a provider for the OAuth2 client-credentials grant
(RFC 6749 section 4.4) that integrations get from their identity provider::

    creds = ClientCredentials("https://idp.example.com/oauth2/token", client_id,
                              client_secret, scope="lineup:read lineup:write")
    lc = LineupClient("https://lineup.example.com", token_provider=creds)

It keeps the token until ``refresh_margin`` seconds before its ``expires_in`` runs out.
"""

from __future__ import annotations

import asyncio
import inspect
import threading
import time
from collections.abc import AsyncGenerator, Awaitable, Callable, Generator
from typing import Any
from urllib.parse import quote

import httpx

TokenProvider = Callable[[], str]
AsyncTokenProvider = Callable[[], "str | Awaitable[str]"]


class TokenRequestError(Exception):
    """The token endpoint refused: ``status``, OAuth2 ``error`` and ``description``."""

    def __init__(self, status: int, error: str, description: str = "") -> None:
        self.status, self.error, self.description = status, error, description
        super().__init__(f"token request failed: {status} {error}"
                         + (f": {description}" if description else ""))


class BearerAuth(httpx.Auth):
    """``httpx`` auth that asks a token provider for each request (retry once on 401)."""

    requires_request_body = True  # so the request can be sent again after a 401

    def __init__(self, provider: AsyncTokenProvider) -> None:
        self.provider = provider

    def _retry(self, response: httpx.Response) -> bool:
        invalidate = getattr(self.provider, "invalidate", None)
        if response.status_code != 401 or invalidate is None:
            return False
        invalidate()
        return True

    def sync_auth_flow(self, request: httpx.Request) -> Generator[httpx.Request, httpx.Response,
                                                                   None]:
        request.headers["Authorization"] = f"Bearer {_sync_token(self.provider)}"
        response = yield request
        if self._retry(response):
            request.headers["Authorization"] = f"Bearer {_sync_token(self.provider)}"
            yield request

    async def async_auth_flow(self, request: httpx.Request) -> AsyncGenerator[httpx.Request,
                                                                               httpx.Response]:
        request.headers["Authorization"] = f"Bearer {await _async_token(self.provider)}"
        response = yield request
        if self._retry(response):
            request.headers["Authorization"] = f"Bearer {await _async_token(self.provider)}"
            yield request


def _sync_token(provider: AsyncTokenProvider) -> str:
    token = provider()
    if inspect.isawaitable(token):
        close = getattr(token, "close", None)
        if close is not None:
            close()  # never awaited: no "coroutine was never awaited" warning
        raise TypeError("LineupClient needs a synchronous token provider; "
                        "use AsyncLineupClient for an async one")
    return _checked(token)


async def _async_token(provider: AsyncTokenProvider) -> str:
    atoken = getattr(provider, "atoken", None)  # ClientCredentials: without blocking the loop
    token = await atoken() if atoken is not None else provider()
    if inspect.isawaitable(token):
        token = await token
    return _checked(token)


def _checked(token: Any) -> str:
    if not isinstance(token, str) or not token or any(c in token for c in "\r\n "):
        raise ValueError("the token provider must return a non-empty token string")
    return token


class ClientCredentials:
    """OAuth2 client-credentials token provider with a cache (sync and async).

    Args:
        token_url: the identity provider's token endpoint.
        client_id / client_secret: the integration's credentials.
        scope: space-separated scopes to ask for (e.g. ``"lineup:read lineup:write"``).
        audience: sent as ``audience`` (some providers, e.g. Auth0, need it).
        auth_method: ``"basic"`` (HTTP Basic, RFC 6749 2.3.1, the default) or ``"post"``
            (``client_id`` / ``client_secret`` in the form).
        refresh_margin: get a new token this many seconds before the old one expires
            (at most half its lifetime).
        timeout: seconds per token request.
        transport / async_transport: ``httpx`` transports (tests).
    """

    def __init__(
        self, token_url: str, client_id: str, client_secret: str, scope: str | None = None,
        *, audience: str | None = None, auth_method: str = "basic",
        refresh_margin: float = 30.0, timeout: float = 10.0,
        extra_params: dict[str, str] | None = None,
        transport: httpx.BaseTransport | None = None,
        async_transport: httpx.AsyncBaseTransport | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if auth_method not in ("basic", "post"):
            raise ValueError("auth_method must be 'basic' or 'post'")
        self.token_url, self.client_id, self.scope = token_url, client_id, scope
        self._secret = client_secret
        self.audience, self.auth_method = audience, auth_method
        self.refresh_margin, self.timeout = refresh_margin, timeout
        self.extra_params = dict(extra_params or {})
        self._transport, self._async_transport = transport, async_transport
        self._clock = clock
        self._token: str | None = None
        self._refresh_at = 0.0
        self._lock = threading.Lock()
        self._alock: asyncio.Lock | None = None
        self._alock_loop: asyncio.AbstractEventLoop | None = None
        self.requests = 0  # token requests made (for tests and metrics)

    def __repr__(self) -> str:  # never the secret
        return f"ClientCredentials({self.token_url!r}, client_id={self.client_id!r})"

    # ------------------------------------------------------------------ provider
    def __call__(self) -> str:
        with self._lock:
            cached = self._cached()
            if cached is not None:
                return cached
            with httpx.Client(timeout=self.timeout, transport=self._transport) as http:
                resp = http.post(self.token_url, **self._request())
            return self._accept(resp)

    async def atoken(self) -> str:
        """The token, awaited (what :class:`AsyncLineupClient` calls)."""
        loop = asyncio.get_running_loop()
        if self._alock is None or self._alock_loop is not loop:  # a lock is per event loop
            self._alock, self._alock_loop = asyncio.Lock(), loop
        async with self._alock:
            cached = self._cached()
            if cached is not None:
                return cached
            async with httpx.AsyncClient(timeout=self.timeout,
                                         transport=self._async_transport) as http:
                resp = await http.post(self.token_url, **self._request())
            return self._accept(resp)

    def invalidate(self) -> None:
        """Forget the cached token (the service refused it); the next call fetches."""
        self._token, self._refresh_at = None, 0.0

    # ------------------------------------------------------------------ plumbing
    def _cached(self) -> str | None:
        if self._token is not None and self._clock() < self._refresh_at:
            return self._token
        return None

    def _request(self) -> dict[str, Any]:
        form = {"grant_type": "client_credentials", **self.extra_params}
        if self.scope:
            form["scope"] = self.scope
        if self.audience:
            form["audience"] = self.audience
        headers = {"Accept": "application/json"}
        if self.auth_method == "post":
            form.update(client_id=self.client_id, client_secret=self._secret)
            return {"data": form, "headers": headers}
        # RFC 6749 2.3.1: both parts form-urlencoded before they are joined
        user, pw = quote(self.client_id, safe=""), quote(self._secret, safe="")
        return {"data": form, "headers": headers, "auth": httpx.BasicAuth(user, pw)}

    def _accept(self, resp: httpx.Response) -> str:
        self.requests += 1
        try:
            body = resp.json()
        except ValueError:
            body = {}
        if not isinstance(body, dict):
            body = {}
        if resp.status_code != 200:
            raise TokenRequestError(resp.status_code, str(body.get("error", "http_error")),
                                    str(body.get("error_description", "")))
        token = body.get("access_token")
        token_type = str(body.get("token_type", "bearer"))
        if not isinstance(token, str) or not token or token_type.lower() != "bearer":
            raise TokenRequestError(resp.status_code, "invalid_response",
                                    "no bearer access_token in the answer")
        try:
            lifetime = float(body.get("expires_in", 60))
        except (TypeError, ValueError):
            lifetime = 60.0
        margin = min(self.refresh_margin, lifetime / 2)
        self._token, self._refresh_at = token, self._clock() + lifetime - margin
        return token


__all__ = ["AsyncTokenProvider", "BearerAuth", "ClientCredentials", "TokenProvider",
           "TokenRequestError"]
