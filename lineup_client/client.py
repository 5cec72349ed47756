"""The synchronous client; see :mod:`lineup_client` for an example."""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import httpx

from . import calls
from .auth import BearerAuth, TokenProvider
from .calls import Call, JobRef
from .errors import LineupAPIError
from .retry import RetryPolicy
from .types import Delivery, Job, Mesh, PrototypeSet, Webhook
from .waiting import (
    Deadline,
    EventStreamUnavailableError,
    Progress,
    ProgressCallback,
    StreamState,
    finished,
)

USER_AGENT = "lineup-client/0.2"


def client_headers(api_key: str | None, extra: Mapping[str, str] | None) -> dict[str, str]:
    headers = {"User-Agent": USER_AGENT}
    if api_key is not None:
        headers["Authorization"] = f"Bearer {api_key}"
    headers.update(extra or {})
    return headers


def client_auth(api_key: str | None, token_provider: object) -> BearerAuth | None:
    """The ``httpx`` auth of a client: ``None`` for an API key (a fixed header)."""
    if (api_key is None) == (token_provider is None):
        raise ValueError("give either api_key or token_provider (not both)")
    if token_provider is not None and not callable(token_provider):
        raise TypeError("token_provider must be a callable returning a token")
    return BearerAuth(token_provider) if token_provider is not None else None  # type: ignore[arg-type]


class LineupClient:
    """Synchronous client; one ``httpx.Client`` with keep-alive underneath.

    Args:
        base_url: e.g. ``http://127.0.0.1:8000``.
        api_key: sent as ``Authorization: Bearer <key>``.
        token_provider: instead of ``api_key``: a callable returning an OAuth2 access
            token, called before every request (so it can refresh; e.g.
            :class:`~lineup_client.auth.ClientCredentials`). After a 401 a provider with
            ``invalidate()`` is asked once more and the request sent again.
        timeout: seconds per request.
        retry: when and how long to retry (:class:`~lineup_client.retry.RetryPolicy`;
            ``RetryPolicy(max_retries=0)`` turns retrying off).
        transport: an ``httpx`` transport (e.g. ``httpx.MockTransport`` in tests).
    """

    def __init__(
        self, base_url: str, api_key: str | None = None, *,
        token_provider: TokenProvider | None = None, timeout: float = 60.0,
        retry: RetryPolicy | None = None, transport: httpx.BaseTransport | None = None,
        headers: Mapping[str, str] | None = None,
    ) -> None:
        self.retry = retry or RetryPolicy()
        auth = client_auth(api_key, token_provider)
        self._http = httpx.Client(base_url=base_url.rstrip("/"),
                                  headers=client_headers(api_key, headers),
                                  timeout=timeout, transport=transport,
                                  auth=auth)

    # ------------------------------------------------------------------ plumbing
    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> LineupClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _send(self, call: Call) -> httpx.Response:
        attempt = 0
        while True:
            resp, error = None, None
            try:
                resp = self._http.request(call.method, call.url, **call.kwargs)
            except httpx.TransportError as exc:
                error = exc
            delay = self.retry.after_attempt(attempt, idempotent=call.idempotent,
                                             response=resp, error=error)
            if delay is None:
                assert resp is not None
                return resp
            time.sleep(delay)
            attempt += 1

    def call(self, call: Call) -> Any:
        """Send one :class:`~lineup_client.calls.Call` (with retries) and parse it."""
        return call.parse(self._send(call))

    # ------------------------------------------------------------------ meshes
    def upload_mesh(self, file: str | Path | bytes, *, filename: str | None = None,
                    name: str | None = None, file_type: str | None = None) -> Mesh:
        """Upload a mesh (OBJ, PLY, STL, OFF, GLB/glTF); the same file twice gives the
        same id (content-addressed)."""
        return self.call(calls.upload_mesh(file, filename=filename, name=name,
                                           file_type=file_type))

    def list_meshes(self, *, topology_id: str | None = None, builtin: bool = False,
                    limit: int = 200) -> list[Mesh]:
        return self.call(calls.list_meshes(topology_id=topology_id, builtin=builtin,
                                           limit=limit))

    def get_mesh(self, mesh_id: str) -> Mesh:
        return self.call(calls.get_mesh(mesh_id))

    def download_mesh(self, mesh_id: str, format: str = "glb") -> bytes:
        return self.call(calls.download_mesh(mesh_id, format))

    def delete_mesh(self, mesh_id: str) -> None:
        self.call(calls.delete_mesh(mesh_id))

    # ------------------------------------------------------------------ prototype sets
    def list_prototype_sets(self) -> list[PrototypeSet]:
        return self.call(calls.list_prototype_sets())

    def get_prototype_set(self, name: str) -> PrototypeSet:
        return self.call(calls.get_prototype_set(name))

    def create_prototype_set(self, name: str, members: list[str] | None = None, *,
                             meshes: list[str] | None = None) -> PrototypeSet:
        """A named set of uploaded meshes (one topology); its bases are computed once."""
        return self.call(calls.create_prototype_set(name, members, meshes=meshes))

    # ------------------------------------------------------------------ jobs
    def create_lineup(self, style: str, **kw: Any) -> Job:
        """Queue a line-up: ``style`` on every prototype (default: the built-in family).

        Keywords: ``prototypes``, ``prototype_set``, ``weights``, ``method``, ``route``,
        ``route_tolerance``, ``callback_url``, ``idempotency_key`` (generated when not
        given, so retries never create a second job).
        """
        return self.call(calls.create_lineup(style, **kw))

    def create_mix(self, content: str, style: str, **kw: Any) -> Job:
        return self.call(calls.create_mix(content, style, **kw))

    def create_basis(self, mesh_id: str, **kw: Any) -> Job:
        return self.call(calls.create_basis(mesh_id, **kw))

    def create_stylization(self, content: str | list[str], style: str = "cube", *,
                           callback_url: str | None = None,
                           idempotency_key: str | None = None, **overrides: Any) -> Job:
        """Neural stylization; ``overrides``: iterations, layer, style_weight, lr, ..."""
        return self.call(calls.create_stylization(
            content, style, callback_url=callback_url, idempotency_key=idempotency_key,
            overrides=overrides))

    def get_job(self, job: JobRef) -> Job:
        return self.call(calls.get_job(job))

    def list_jobs(self, **kw: Any) -> list[Job]:
        """Keywords: ``status``, ``kind``, ``limit``, ``offset``."""
        return self.call(calls.list_jobs(**kw))

    def cancel_job(self, job: JobRef) -> Job:
        return self.call(calls.cancel_job(job)) or self.get_job(job)

    def download_result(self, job: JobRef, path: str | Path | None = None, *,
                        member: str | None = None, format: str | None = None) -> bytes:
        """The result GLB (or one member's, ``format``: glb | obj | ply); written to
        ``path`` when one is given."""
        data: bytes = self.call(calls.download_result(job, member=member, format=format))
        if path is not None:
            Path(path).write_bytes(data)
        return data

    def preview(self, content: str, style: str, **kw: Any) -> dict[str, Any]:
        """Synchronous re-mix from cached bases; ``positions`` decoded to ``(n, 3)``.

        A 409 :class:`LineupAPIError` means the bases are not cached yet (its problem
        says which basis job to run).
        """
        return self.call(calls.preview(content, style, **kw))

    # ------------------------------------------------------------------ following a job
    def events(self, job: JobRef, *, timeout: float | None = None) -> Iterator[Job]:
        """Job snapshots from ``GET /v1/jobs/{id}/events`` (Server-Sent Events) until
        the job ends; reconnects with ``Last-Event-ID`` when the connection drops.

        Raises:
            EventStreamUnavailableError: the service has no event stream, or it keeps failing.
            TimeoutError: ``timeout`` seconds passed.
        """
        state, deadline = StreamState(calls.job_id(job)), Deadline(timeout)
        while True:
            try:
                with self._http.stream(
                    "GET", state.url, headers=state.request_headers(),
                    timeout=httpx.Timeout(10.0, read=deadline.read_timeout()),
                ) as resp:
                    state.check_response(resp)
                    if resp.status_code == 200:
                        for line in resp.iter_lines():
                            snap = state.feed(line)
                            if snap is not None:
                                yield snap
                                if finished(snap, raise_on_failure=False):
                                    return
                            if deadline.expired():
                                raise deadline.error({"id": calls.job_id(job)})
                        state.connection_failed()  # closed before the terminal event
            except httpx.TransportError:
                if deadline.expired():
                    raise deadline.error({"id": calls.job_id(job)}) from None
                state.connection_failed()
            time.sleep(state.reconnect_delay())

    def wait(
        self, job: JobRef, *, timeout: float | None = None, poll_interval: float = 0.5,
        progress: ProgressCallback | bool | None = None, raise_on_failure: bool = True,
        stream: bool = True,
    ) -> Job:
        """Follow the job until it is ``succeeded``, ``failed`` or ``canceled``.

        Follows the event stream (one connection, updates as they happen); polls
        ``GET /v1/jobs/{id}`` every ``poll_interval`` seconds when the service has no
        stream or it keeps failing (or ``stream=False``).

        Args:
            progress: a callback given each job snapshot, or ``True`` for a tqdm bar.
            raise_on_failure: raise :class:`JobFailedError` for a failed job.

        Raises:
            TimeoutError: still running after ``timeout`` seconds.
        """
        jid = calls.job_id(job)
        deadline, report = Deadline(timeout), Progress(jid, progress)
        try:
            if stream:
                try:
                    for snap in self.events(jid, timeout=deadline.remaining()):
                        report.update(snap)
                except EventStreamUnavailableError:
                    pass
            while True:  # the final state in full (and the fallback: polling)
                cur = self.get_job(jid)
                report.update(cur)
                if finished(cur, raise_on_failure):
                    return cur
                if deadline.expired():
                    raise deadline.error(cur)
                time.sleep(poll_interval)
        finally:
            report.close()

    # ------------------------------------------------------------------ webhooks
    def create_webhook(self, url: str, events: list[str] | None = None, *,
                       description: str | None = None) -> Webhook:
        """Register a webhook; the answer's ``secret`` is shown this once: keep it."""
        return self.call(calls.create_webhook(url, events, description=description))

    def list_webhooks(self) -> list[Webhook]:
        return self.call(calls.list_webhooks())

    def get_webhook(self, webhook_id: str) -> Webhook:
        return self.call(calls.get_webhook(webhook_id))

    def delete_webhook(self, webhook_id: str) -> None:
        self.call(calls.delete_webhook(webhook_id))

    def list_deliveries(self, webhook_id: str, *, limit: int = 50) -> list[Delivery]:
        return self.call(calls.list_deliveries(webhook_id, limit=limit))

    def redeliver(self, webhook_id: str, delivery_id: str) -> Delivery:
        return self.call(calls.redeliver(webhook_id, delivery_id))


__all__ = ["LineupAPIError", "LineupClient"]
