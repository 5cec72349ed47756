"""Every endpoint once, as a :class:`Call`: what to send and how to read the answer.

The synchronous and the asynchronous clients both execute these, so a route, its
body and its result parsing are written in one place.
"""

from __future__ import annotations

import base64
import uuid
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from .types import Delivery, Job, Mesh, PrototypeSet, Webhook

JobRef = Mapping[str, Any] | str


def job_id(job: JobRef) -> str:
    return job if isinstance(job, str) else str(job["id"])


def _json(resp: httpx.Response) -> Any:
    return resp.json()


def _items(resp: httpx.Response) -> list[Any]:
    return list(resp.json()["items"])


def _content(resp: httpx.Response) -> bytes:
    return resp.content


def _nothing(resp: httpx.Response) -> None:
    return None


@dataclass(frozen=True)
class Call:
    """One request: ``idempotent`` says whether a retry after a send error is safe."""

    method: str
    url: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    parse: Callable[[httpx.Response], Any] = _json
    idempotent: bool = True


def _job_post(url: str, body: dict[str, Any], idempotency_key: str | None) -> Call:
    # a generated key makes the POST safe to retry: the service answers a replay with
    # the job the first attempt created instead of creating a second one
    key = idempotency_key or f"lc-{uuid.uuid4().hex}"
    return Call("POST", url, {"json": body, "headers": {"Idempotency-Key": key}})


def _drop_none(**fields: Any) -> dict[str, Any]:
    return {k: v for k, v in fields.items() if v is not None}


# ---------------------------------------------------------------------- meshes
def upload_mesh(
    file: str | Path | bytes, *, filename: str | None = None, name: str | None = None,
    file_type: str | None = None,
) -> Call:
    if isinstance(file, bytes):
        data, fname = file, filename or f"mesh.{file_type or 'bin'}"
    else:
        data, fname = Path(file).read_bytes(), filename or Path(file).name
    form = _drop_none(name=name, file_type=file_type)
    # content-addressed: the same bytes twice give the same mesh, so retries are safe
    return Call("POST", "/v1/meshes", {"files": {"file": (fname, data)}, "data": form})


def list_meshes(*, topology_id: str | None = None, builtin: bool = False,
                limit: int = 200) -> Call:
    params = _drop_none(builtin=str(builtin).lower(), limit=limit, topology_id=topology_id)
    return Call("GET", "/v1/meshes", {"params": params}, _items)


def get_mesh(mesh_id: str) -> Call:
    return Call("GET", f"/v1/meshes/{mesh_id}")


def download_mesh(mesh_id: str, format: str = "glb") -> Call:
    return Call("GET", f"/v1/meshes/{mesh_id}/download", {"params": {"format": format}},
                _content)


def delete_mesh(mesh_id: str) -> Call:
    return Call("DELETE", f"/v1/meshes/{mesh_id}", parse=_nothing)


# ---------------------------------------------------------------------- prototype sets
def list_prototype_sets() -> Call:
    return Call("GET", "/v1/prototype-sets", parse=_items)


def get_prototype_set(name: str) -> Call:
    return Call("GET", f"/v1/prototype-sets/{name}")


def _renamed(new: Any, old: Any, new_name: str, old_name: str) -> Any:
    """``new``, or the deprecated ``old`` spelling's value with a warning (one release)."""
    if old is None:
        return new
    if new is not None:
        raise TypeError(f"give {new_name}, not both {new_name} and {old_name}")
    warnings.warn(f"{old_name}= is deprecated; use {new_name}=", DeprecationWarning,
                  stacklevel=3)
    return old


def create_prototype_set(name: str, members: list[str] | None = None, *,
                         meshes: list[str] | None = None) -> Call:
    members = _renamed(members, meshes, "members", "meshes")
    return Call("POST", "/v1/prototype-sets", {"json": {"name": name, "members": members}})


# ---------------------------------------------------------------------- jobs
def create_lineup(
    style: str, *, prototypes: list[str] | None = None, prototype_set: str | None = None,
    weights: Mapping[str, Any] | None = None, method: str = "spectral",
    route: str | None = None, route_tolerance: float | None = None,
    callback_url: str | None = None, idempotency_key: str | None = None,
    solver: str | None = None,
) -> Call:
    route = _renamed(route, solver, "route", "solver")
    body = {"style": style, "method": method, **_drop_none(
        prototypes=prototypes, prototype_set=prototype_set, route=route,
        route_tolerance=route_tolerance,
        weights=dict(weights) if weights is not None else None, callback_url=callback_url)}
    return _job_post("/v1/lineups", body, idempotency_key)


def create_mix(
    content: str, style: str, *, weights: Mapping[str, Any] | None = None,
    method: str = "spectral", route: str | None = None,
    route_tolerance: float | None = None, callback_url: str | None = None,
    idempotency_key: str | None = None, solver: str | None = None,
) -> Call:
    route = _renamed(route, solver, "route", "solver")
    body = {"content": content, "style": style, "method": method, **_drop_none(
        route=route, route_tolerance=route_tolerance,
        weights=dict(weights) if weights is not None else None,
        callback_url=callback_url)}
    return _job_post("/v1/mixes", body, idempotency_key)


def create_basis(
    mesh_id: str, *, k: int | None = None, laplacian: str | None = None,
    mass: str | None = None, callback_url: str | None = None,
    idempotency_key: str | None = None,
) -> Call:
    body = _drop_none(k=k, laplacian=laplacian, mass=mass, callback_url=callback_url)
    return _job_post(f"/v1/meshes/{mesh_id}/basis", body, idempotency_key)


def create_stylization(
    content: str | list[str], style: str = "cube", *, callback_url: str | None = None,
    idempotency_key: str | None = None, overrides: Mapping[str, Any] | None = None,
) -> Call:
    body = {"content": content, "style": style, "overrides": dict(overrides or {}),
            **_drop_none(callback_url=callback_url)}
    return _job_post("/v1/stylizations", body, idempotency_key)


def get_job(job: JobRef) -> Call:
    return Call("GET", f"/v1/jobs/{job_id(job)}")


def list_jobs(*, status: str | None = None, kind: str | None = None, limit: int = 50,
              offset: int = 0) -> Call:
    params = _drop_none(limit=limit, offset=offset, status=status, kind=kind)
    return Call("GET", "/v1/jobs", {"params": params}, _items)


def cancel_job(job: JobRef) -> Call:
    return Call("DELETE", f"/v1/jobs/{job_id(job)}",
                parse=lambda r: r.json() if r.content else None)


def download_result(job: JobRef, *, member: str | None = None,
                    format: str | None = None) -> Call:
    jid = job_id(job)
    if member is None:
        return Call("GET", f"/v1/jobs/{jid}/result.glb", parse=_content)
    params = {"format": format} if format else {}
    return Call("GET", f"/v1/jobs/{jid}/members/{member}.glb", {"params": params}, _content)


def preview(content: str, style: str, *, weights: Mapping[str, Any] | None = None,
            method: str = "spectral", **extra: Any) -> Call:
    body: dict[str, Any] = {"content": content, "style": style, "method": method, **extra}
    if weights is not None:
        body["weights"] = dict(weights)
    # a pure function of its inputs: safe to retry
    return Call("POST", "/v1/preview", {"json": body}, _parse_preview)


def _parse_preview(resp: httpx.Response) -> dict[str, Any]:
    out = dict(resp.json())
    for name, width in (("positions", 3), ("displacement", 1)):
        if isinstance(out.get(name), str):
            out[name] = decode_f32(out[name], width)
    return out


def decode_f32(b64: str, width: int) -> Any:
    """base64 little-endian float32 -> numpy ``(n, width)`` (list of tuples without numpy)."""
    raw = base64.b64decode(b64)
    try:
        import numpy as np  # optional: the client itself depends on httpx only
    except ImportError:
        import struct

        vals = struct.unpack(f"<{len(raw) // 4}f", raw)
        if width == 1:
            return list(vals)
        return [vals[i : i + width] for i in range(0, len(vals), width)]
    arr = np.frombuffer(raw, dtype="<f4")
    return arr.reshape(-1, width) if width > 1 else arr


# ---------------------------------------------------------------------- webhooks
def create_webhook(url: str, events: list[str] | None = None, *,
                   description: str | None = None) -> Call:
    body = {"url": url, **_drop_none(events=events, description=description)}
    # not idempotent: a second webhook with a second secret would be created
    return Call("POST", "/v1/webhooks", {"json": body}, idempotent=False)


def list_webhooks() -> Call:
    return Call("GET", "/v1/webhooks", parse=_items)


def get_webhook(webhook_id: str) -> Call:
    return Call("GET", f"/v1/webhooks/{webhook_id}")


def delete_webhook(webhook_id: str) -> Call:
    return Call("DELETE", f"/v1/webhooks/{webhook_id}", parse=_nothing)


def list_deliveries(webhook_id: str, *, limit: int = 50) -> Call:
    return Call("GET", f"/v1/webhooks/{webhook_id}/deliveries", {"params": {"limit": limit}},
                _items)


def redeliver(webhook_id: str, delivery_id: str) -> Call:
    return Call("POST", f"/v1/webhooks/{webhook_id}/deliveries/{delivery_id}/redeliver")


# the result types of the calls above, for the clients' annotations
__all__ = ["Call", "Delivery", "Job", "Mesh", "PrototypeSet", "Webhook", "job_id"]
