"""The asynchronous client: :class:`AsyncLineupClient`, the same calls awaited.

Every method has the signature and meaning of its :class:`~lineup_client.LineupClient`
namesake (the requests themselves are built once, in :mod:`lineup_client.calls`)::

    async with AsyncLineupClient(url, api_key) as lc:
        job = await lc.create_lineup(style_id)
        async for snap in lc.events(job):
            print(snap["progress"], snap["stage"])
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Mapping
from pathlib import Path
from typing import Any

import httpx

from . import calls
from .auth import AsyncTokenProvider
from .calls import Call, JobRef
from .client import client_auth, client_headers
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


class AsyncLineupClient:
    """Asynchronous client over one ``httpx.AsyncClient`` (arguments as LineupClient).

    ``token_provider`` may be a plain or an ``async`` callable (or a
    :class:`~lineup_client.auth.ClientCredentials`, fetched without blocking the loop).
    """

    def __init__(
        self, base_url: str, api_key: str | None = None, *,
        token_provider: AsyncTokenProvider | None = None, timeout: float = 60.0,
        retry: RetryPolicy | None = None, transport: httpx.AsyncBaseTransport | None = None,
        headers: Mapping[str, str] | None = None,
    ) -> None:
        self.retry = retry or RetryPolicy()
        auth = client_auth(api_key, token_provider)
        self._http = httpx.AsyncClient(base_url=base_url.rstrip("/"),
                                       headers=client_headers(api_key, headers),
                                       timeout=timeout, transport=transport,
                                       auth=auth)

    async def aclose(self) -> None:
        await self._http.aclose()

    async def __aenter__(self) -> AsyncLineupClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def call(self, call: Call) -> Any:
        attempt = 0
        while True:
            resp, error = None, None
            try:
                resp = await self._http.request(call.method, call.url, **call.kwargs)
            except httpx.TransportError as exc:
                error = exc
            delay = self.retry.after_attempt(attempt, idempotent=call.idempotent,
                                             response=resp, error=error)
            if delay is None:
                assert resp is not None
                return call.parse(resp)
            await asyncio.sleep(delay)
            attempt += 1

    # meshes and prototype sets
    async def upload_mesh(self, file: str | Path | bytes, **kw: Any) -> Mesh:
        return await self.call(calls.upload_mesh(file, **kw))

    async def list_meshes(self, **kw: Any) -> list[Mesh]:
        return await self.call(calls.list_meshes(**kw))

    async def get_mesh(self, mesh_id: str) -> Mesh:
        return await self.call(calls.get_mesh(mesh_id))

    async def download_mesh(self, mesh_id: str, format: str = "glb") -> bytes:
        return await self.call(calls.download_mesh(mesh_id, format))

    async def delete_mesh(self, mesh_id: str) -> None:
        await self.call(calls.delete_mesh(mesh_id))

    async def list_prototype_sets(self) -> list[PrototypeSet]:
        return await self.call(calls.list_prototype_sets())

    async def get_prototype_set(self, name: str) -> PrototypeSet:
        return await self.call(calls.get_prototype_set(name))

    async def create_prototype_set(self, name: str, members: list[str] | None = None, *,
                                   meshes: list[str] | None = None) -> PrototypeSet:
        return await self.call(calls.create_prototype_set(name, members, meshes=meshes))

    # jobs
    async def create_lineup(self, style: str, **kw: Any) -> Job:
        return await self.call(calls.create_lineup(style, **kw))

    async def create_mix(self, content: str, style: str, **kw: Any) -> Job:
        return await self.call(calls.create_mix(content, style, **kw))

    async def create_basis(self, mesh_id: str, **kw: Any) -> Job:
        return await self.call(calls.create_basis(mesh_id, **kw))

    async def create_stylization(self, content: str | list[str], style: str = "cube", *,
                                 callback_url: str | None = None,
                                 idempotency_key: str | None = None, **overrides: Any) -> Job:
        return await self.call(calls.create_stylization(
            content, style, callback_url=callback_url, idempotency_key=idempotency_key,
            overrides=overrides))

    async def get_job(self, job: JobRef) -> Job:
        return await self.call(calls.get_job(job))

    async def list_jobs(self, **kw: Any) -> list[Job]:
        return await self.call(calls.list_jobs(**kw))

    async def cancel_job(self, job: JobRef) -> Job:
        return await self.call(calls.cancel_job(job)) or await self.get_job(job)

    async def download_result(self, job: JobRef, path: str | Path | None = None, *,
                              member: str | None = None, format: str | None = None) -> bytes:
        data: bytes = await self.call(calls.download_result(job, member=member, format=format))
        if path is not None:
            Path(path).write_bytes(data)
        return data

    async def preview(self, content: str, style: str, **kw: Any) -> dict[str, Any]:
        return await self.call(calls.preview(content, style, **kw))

    # following a job
    async def events(self, job: JobRef, *, timeout: float | None = None) -> AsyncIterator[Job]:
        state, deadline = StreamState(calls.job_id(job)), Deadline(timeout)
        while True:
            try:
                async with self._http.stream(
                    "GET", state.url, headers=state.request_headers(),
                    timeout=httpx.Timeout(10.0, read=deadline.read_timeout()),
                ) as resp:
                    state.check_response(resp)
                    if resp.status_code == 200:
                        async for line in resp.aiter_lines():
                            snap = state.feed(line)
                            if snap is not None:
                                yield snap
                                if finished(snap, raise_on_failure=False):
                                    return
                            if deadline.expired():
                                raise deadline.error({"id": calls.job_id(job)})
                        state.connection_failed()
            except httpx.TransportError:
                if deadline.expired():
                    raise deadline.error({"id": calls.job_id(job)}) from None
                state.connection_failed()
            await asyncio.sleep(state.reconnect_delay())

    async def wait(
        self, job: JobRef, *, timeout: float | None = None, poll_interval: float = 0.5,
        progress: ProgressCallback | bool | None = None, raise_on_failure: bool = True,
        stream: bool = True,
    ) -> Job:
        jid = calls.job_id(job)
        deadline, report = Deadline(timeout), Progress(jid, progress)
        try:
            if stream:
                try:
                    async for snap in self.events(jid, timeout=deadline.remaining()):
                        report.update(snap)
                except EventStreamUnavailableError:
                    pass
            while True:
                cur = await self.get_job(jid)
                report.update(cur)
                if finished(cur, raise_on_failure):
                    return cur
                if deadline.expired():
                    raise deadline.error(cur)
                await asyncio.sleep(poll_interval)
        finally:
            report.close()

    # webhooks
    async def create_webhook(self, url: str, events: list[str] | None = None, *,
                             description: str | None = None) -> Webhook:
        return await self.call(calls.create_webhook(url, events, description=description))

    async def list_webhooks(self) -> list[Webhook]:
        return await self.call(calls.list_webhooks())

    async def get_webhook(self, webhook_id: str) -> Webhook:
        return await self.call(calls.get_webhook(webhook_id))

    async def delete_webhook(self, webhook_id: str) -> None:
        await self.call(calls.delete_webhook(webhook_id))

    async def list_deliveries(self, webhook_id: str, *, limit: int = 50) -> list[Delivery]:
        return await self.call(calls.list_deliveries(webhook_id, limit=limit))

    async def redeliver(self, webhook_id: str, delivery_id: str) -> Delivery:
        return await self.call(calls.redeliver(webhook_id, delivery_id))
