"""The client itself; see :mod:`lineup_client` for an example."""

from __future__ import annotations

import base64
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import httpx

Job = dict[str, Any]
ProgressCallback = Callable[[Job], None]

TERMINAL = ("succeeded", "failed", "canceled")


class LineupAPIError(Exception):
    """An error answer of the service, with its RFC 9457 problem details.

    Attributes:
        status: HTTP status.
        problem: the problem object (``type``, ``title``, ``status``, ``detail``,
            ``code`` and any extension members).
    """

    def __init__(self, status: int, problem: Mapping[str, Any]) -> None:
        self.status = int(status)
        self.problem = dict(problem)
        super().__init__(f"{self.status} {self.code}: {self.detail}")

    @property
    def code(self) -> str:
        return str(self.problem.get("code") or "error")

    @property
    def detail(self) -> str:
        return str(self.problem.get("detail") or self.problem.get("title") or "")

    @property
    def type(self) -> str:
        return str(self.problem.get("type") or "about:blank")


class JobFailedError(LineupAPIError):
    """A job ended ``failed``; ``problem`` is its error, ``job`` the whole job."""

    def __init__(self, job: Job) -> None:
        self.job = job
        err = job.get("error") or {}
        super().__init__(int(err.get("status") or 500), err)

    @property
    def kind(self) -> str:
        """``input`` (the request's data is at fault) or ``internal``."""
        return str(self.problem.get("kind") or "internal")


def _job_id(job: Job | str) -> str:
    return job if isinstance(job, str) else str(job["id"])


class LineupClient:
    """Synchronous client; one ``httpx.Client`` with keep-alive underneath.

    Args:
        base_url: e.g. ``http://127.0.0.1:8000``.
        api_key: sent as ``Authorization: Bearer <key>``.
        timeout: seconds per request.
        transport: an ``httpx`` transport (e.g. ``httpx.ASGITransport`` in tests).
    """

    def __init__(
        self, base_url: str, api_key: str, *, timeout: float = 60.0,
        transport: httpx.BaseTransport | None = None, headers: Mapping[str, str] | None = None,
    ) -> None:
        hdrs = {"Authorization": f"Bearer {api_key}", "User-Agent": "lineup-client/0.1"}
        hdrs.update(headers or {})
        self._http = httpx.Client(
            base_url=base_url.rstrip("/"), headers=hdrs, timeout=timeout, transport=transport
        )

    # ------------------------------------------------------------------ plumbing
    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> LineupClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _request(self, method: str, url: str, **kw: Any) -> httpx.Response:
        resp = self._http.request(method, url, **kw)
        if resp.status_code >= 400:
            try:
                problem = resp.json()
                if not isinstance(problem, dict):
                    raise ValueError
            except ValueError:
                problem = {"status": resp.status_code, "code": "http-error",
                           "title": resp.reason_phrase, "detail": resp.text[:500]}
            raise LineupAPIError(resp.status_code, problem)
        return resp

    def _json(self, method: str, url: str, **kw: Any) -> Any:
        return self._request(method, url, **kw).json()

    def _post_job(self, url: str, body: dict[str, Any], idempotency_key: str | None) -> Job:
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else None
        return self._json("POST", url, json=body, headers=headers)

    # ------------------------------------------------------------------ meshes
    def upload_mesh(
        self, file: str | Path | bytes, *, filename: str | None = None,
        name: str | None = None, file_type: str | None = None,
    ) -> dict[str, Any]:
        """Upload a mesh (OBJ, PLY, STL, OFF, GLB/glTF); returns its record.

        The same file twice gives the same id (content-addressed).
        """
        if isinstance(file, bytes):
            data, fname = file, filename or f"mesh.{file_type or 'bin'}"
        else:
            data, fname = Path(file).read_bytes(), filename or Path(file).name
        form: dict[str, str] = {}
        if name:
            form["name"] = name
        if file_type:
            form["file_type"] = file_type
        return self._json("POST", "/v1/meshes", files={"file": (fname, data)}, data=form)

    def list_meshes(
        self, *, topology_id: str | None = None, builtin: bool = False, limit: int = 200
    ) -> list[dict[str, Any]]:
        params: dict[str, Any] = {"builtin": str(builtin).lower(), "limit": limit}
        if topology_id:
            params["topology_id"] = topology_id
        return list(self._json("GET", "/v1/meshes", params=params)["items"])

    def get_mesh(self, mesh_id: str) -> dict[str, Any]:
        return self._json("GET", f"/v1/meshes/{mesh_id}")

    def download_mesh(self, mesh_id: str, format: str = "glb") -> bytes:
        return self._request("GET", f"/v1/meshes/{mesh_id}/download",
                             params={"format": format}).content

    def delete_mesh(self, mesh_id: str) -> None:
        self._request("DELETE", f"/v1/meshes/{mesh_id}")

    # ------------------------------------------------------------------ prototype sets
    def list_prototype_sets(self) -> list[dict[str, Any]]:
        return list(self._json("GET", "/v1/prototype-sets")["items"])

    def get_prototype_set(self, name: str) -> dict[str, Any]:
        return self._json("GET", f"/v1/prototype-sets/{name}")

    def create_prototype_set(self, name: str, meshes: list[str]) -> dict[str, Any]:
        """A named set of uploaded meshes (one topology); its bases are computed once."""
        return self._json("POST", "/v1/prototype-sets", json={"name": name, "meshes": meshes})

    # ------------------------------------------------------------------ jobs
    def create_lineup(
        self, style: str, *, prototypes: list[str] | None = None,
        prototype_set: str | None = None, weights: Mapping[str, Any] | None = None,
        method: str = "spectral", solver: str | None = None,
        idempotency_key: str | None = None,
    ) -> Job:
        """Queue a line-up: ``style`` on every prototype (default: the built-in family)."""
        body: dict[str, Any] = {"style": style, "method": method}
        if prototypes is not None:
            body["prototypes"] = prototypes
        if prototype_set is not None:
            body["prototype_set"] = prototype_set
        if weights is not None:
            body["weights"] = dict(weights)
        if solver is not None:
            body["solver"] = solver
        return self._post_job("/v1/lineups", body, idempotency_key)

    def create_mix(
        self, content: str, style: str, *, weights: Mapping[str, Any] | None = None,
        method: str = "spectral", solver: str | None = None,
        idempotency_key: str | None = None,
    ) -> Job:
        body: dict[str, Any] = {"content": content, "style": style, "method": method}
        if weights is not None:
            body["weights"] = dict(weights)
        if solver is not None:
            body["solver"] = solver
        return self._post_job("/v1/mixes", body, idempotency_key)

    def create_basis(
        self, mesh_id: str, *, k: int | None = None, laplacian: str | None = None,
        mass: str | None = None, idempotency_key: str | None = None,
    ) -> Job:
        body = {k_: v for k_, v in (("k", k), ("laplacian", laplacian), ("mass", mass))
                if v is not None}
        return self._post_job(f"/v1/meshes/{mesh_id}/basis", body, idempotency_key)

    def create_stylization(
        self, content: str | list[str], style: str = "cube", *,
        idempotency_key: str | None = None, **overrides: Any,
    ) -> Job:
        """Neural stylization; ``overrides``: iterations, layer, style_weight, lr, ..."""
        body = {"content": content, "style": style, "overrides": overrides}
        return self._post_job("/v1/stylizations", body, idempotency_key)

    def get_job(self, job: Job | str) -> Job:
        return self._json("GET", f"/v1/jobs/{_job_id(job)}")

    def list_jobs(
        self, *, status: str | None = None, kind: str | None = None, limit: int = 50,
        offset: int = 0,
    ) -> list[Job]:
        params: dict[str, Any] = {"limit": limit, "offset": offset}
        if status:
            params["status"] = status
        if kind:
            params["kind"] = kind
        return list(self._json("GET", "/v1/jobs", params=params)["items"])

    def cancel_job(self, job: Job | str) -> Job:
        resp = self._request("DELETE", f"/v1/jobs/{_job_id(job)}")
        return resp.json() if resp.content else self.get_job(job)

    def wait(
        self, job: Job | str, *, timeout: float | None = None, poll_interval: float = 0.5,
        progress: ProgressCallback | bool | None = None, raise_on_failure: bool = True,
    ) -> Job:
        """Poll until the job is ``succeeded``, ``failed`` or ``canceled``.

        Args:
            progress: a callback given each polled job, or ``True`` for a tqdm bar.
            raise_on_failure: raise :class:`JobFailedError` for a failed job.

        Raises:
            TimeoutError: still running after ``timeout`` seconds.
        """
        bar = None
        if progress is True:
            try:
                from tqdm import tqdm

                bar = tqdm(total=100, unit="%", desc=_job_id(job))
            except ImportError:  # tqdm is optional
                bar = None
        deadline = None if timeout is None else time.monotonic() + timeout
        try:
            while True:
                cur = self.get_job(job)
                if bar is not None:
                    bar.n = round(100 * float(cur.get("progress", 0.0)))
                    bar.set_postfix_str(str(cur.get("stage", "")), refresh=False)
                    bar.refresh()
                elif callable(progress):
                    progress(cur)
                if cur["status"] in TERMINAL:
                    if cur["status"] == "failed" and raise_on_failure:
                        raise JobFailedError(cur)
                    return cur
                if deadline is not None and time.monotonic() > deadline:
                    raise TimeoutError(f"job {cur['id']} still {cur['status']} after {timeout} s")
                time.sleep(poll_interval)
        finally:
            if bar is not None:
                bar.close()

    def download_result(
        self, job: Job | str, path: str | Path | None = None, *, member: str | None = None,
        format: str | None = None,
    ) -> bytes:
        """The result GLB (or one member's, ``format``: glb | obj | ply); written to
        ``path`` when one is given."""
        jid = _job_id(job)
        url = f"/v1/jobs/{jid}/result.glb" if member is None else (
            f"/v1/jobs/{jid}/members/{member}.glb"
        )
        params = {"format": format} if format and member is not None else None
        data = self._request("GET", url, params=params).content
        if path is not None:
            Path(path).write_bytes(data)
        return data

    def preview(
        self, content: str, style: str, *, weights: Mapping[str, Any] | None = None,
        method: str = "spectral", **extra: Any,
    ) -> dict[str, Any]:
        """Synchronous re-mix from cached bases; ``positions`` decoded to ``(n, 3)`` floats.

        ``positions`` is a numpy array when numpy is installed, else a list of triples.
        A 409 :class:`LineupAPIError` means the bases are not cached yet (its problem
        says which basis job to run).
        """
        body: dict[str, Any] = {"content": content, "style": style, "method": method, **extra}
        if weights is not None:
            body["weights"] = dict(weights)
        out = self._json("POST", "/v1/preview", json=body)
        for field in ("positions", "displacement"):
            if isinstance(out.get(field), str):
                out[field] = _decode_f32(out[field], 3 if field == "positions" else 1)
        return out


def _decode_f32(b64: str, width: int) -> Any:
    raw = base64.b64decode(b64)
    try:
        import numpy as np

        arr = np.frombuffer(raw, dtype="<f4")
        return arr.reshape(-1, width) if width > 1 else arr
    except ImportError:  # pragma: no cover - numpy is optional for the client
        import struct

        vals = struct.unpack(f"<{len(raw) // 4}f", raw)
        if width == 1:
            return list(vals)
        return [vals[i : i + width] for i in range(0, len(vals), width)]
