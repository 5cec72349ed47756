"""``POST /v1/preview``: synchronous re-mix from cached bases, for sliders.

No queue and no eigensolve: the content and style bases must be in the basis cache
already (a line-up, a prototype-set job or ``POST /v1/meshes/{id}/basis`` puts them
there); otherwise the answer is 409 ``bases-not-cached`` with the request to make
that computes them. The mix is :func:`lineup.spectral.mixing.mix_from_bases` on
bases looked up once per process (:mod:`service.api.preview_cache`; memory-mapped
read-only from a local store, so a hit reads no eigenvectors), a few milliseconds for
a 6k-vertex car; the server time is in ``Server-Timing``. The pair's spectral
coefficients are kept too (:class:`lineup.spectral.mixing.Remixer`, equal to
``mix_from_bases``), so a slider move costs only the reconstruction -- and a move of
a gain alone not even that (the parts are kept at gain 1).

Bands that stop below the top of the spectrum need that many modes (the paper's
``[100, 3000)`` needs 3000); for live previews use an open band (``[100, null]`` --
"everything above 100", computed as ``V - low-pass``), which needs only the modes
below its lower edge. A large family (above ``MULTILEVEL_MIN_N`` vertices) re-mixes
on its coarse level either way: an open band's low modes come from the level's bases
and its detail from the fine meshes (:func:`lineup.spectral.multilevel.lift`), so
the 409s ask for bases on that level (``band_top`` = the heads' top), never the
fine mesh's.

The answer is compact: the mixed positions as base64 of little-endian float32
``x0 y0 z0 x1 ...`` in the content mesh's vertex order (a three.js
``BufferAttribute`` takes it as is), optionally the displacement magnitudes
``|V_mix - V_content|`` per vertex for a heat map. ``Accept: application/octet-stream``
returns the raw float32 positions instead.
"""

from __future__ import annotations

import base64
import json
import time
from typing import Any

import numpy as np
from fastapi import APIRouter, Request, Response
from fastapi.concurrency import run_in_threadpool

from jobs.store import BUILTIN_TENANT, MeshRecord
from lineup.spectral import multilevel
from service.api.common import resolve_mesh
from service.api.deps import AppContext, Ctx, JsonBody, Tenant
from service.api.validation import check_same_topology, spectrum_size
from service.core.problems import ApiProblem, problem_responses
from service.models import PreviewRequest, PreviewResponse

router = APIRouter(prefix="/v1", tags=["preview"])


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f4").tobytes()).decode("ascii")


def _needed_modes(body: PreviewRequest, n: int) -> int:
    return max(1, body.weights.content(n).k, body.weights.style(n).k)


def _operator(body: PreviewRequest) -> tuple[str, str]:
    if body.method == "spectral-combinatorial":
        return "combinatorial", body.mass
    return body.laplacian, body.mass


def _prepared(ctx: AppContext, rec: MeshRecord) -> bool:
    """Prepared by this mesh's tenant (a succeeded job of it) or built in."""
    return rec.tenant == BUILTIN_TENANT or ctx.jobs.is_prepared(rec.tenant, rec.key)


def _basis_or_409(ctx: AppContext, rec: MeshRecord, role: str, k: int, body: PreviewRequest,  # noqa: ANN202
                  level: multilevel.Level | None = None, band_top: int | None = None):
    mesh = ctx.preview.mesh(rec.key)
    if level is not None:
        # a large family re-mixes on the coarse level its line-ups ran on
        mesh = level.restrict(mesh)
    lap, mass = _operator(body)
    # only what this tenant (or the built-in set) prepared counts as cached: the basis
    # cache is shared by content, and "another tenant computed it" must look like
    # "nobody did" (no cross-tenant oracle)
    basis = ctx.preview.basis(mesh, k, lap, mass) if _prepared(ctx, rec) else None
    if basis is None:
        # the basis job that computes exactly this basis: on the level of bands whose
        # heads end at `band_top` (the level this preview restricts to; a band to the
        # top included), or on the fine mesh where a large mesh has no such level
        request: dict[str, Any] = {"k": k, "laplacian": lap, "mass": mass}
        if level is not None:
            request["band_top"] = band_top
        elif mesh.n_vertices > multilevel.MULTILEVEL_MIN_N:
            request["level"] = "fine"
        raise ApiProblem(
            409,
            "bases-not-cached",
            f"the {role} mesh {rec.id!r} has no cached basis with {k} modes yet "
            f"({lap}/{mass}); compute it first with POST /v1/meshes/{rec.id}/basis "
            f"{json.dumps(request)} (or run a line-up with these meshes) and retry "
            "when that job has succeeded",
            hint=f"POST /v1/meshes/{rec.id}/basis",
            mesh_id=rec.id,
            k=k,
            basis_request=request,
        )
    return mesh, basis


def _compute(ctx: AppContext, content: MeshRecord, style: MeshRecord, body: PreviewRequest):  # noqa: ANN202
    n = spectrum_size(content)
    fine = ctx.preview.mesh(content.key)
    level = ctx.preview.level(fine, body.weights, n)
    decimated = level is None or level.kind == "decimated"
    if decimated and multilevel.wants_level(fine, body.weights, n) and (
        level is None or not _prepared(ctx, content)
    ):
        # a large non-nested family: its decimated level (and the bases on it) come
        # from the job that prepares the family. Not stored yet, or stored but not by
        # this tenant's doing: the same answer both ways (no cross-tenant oracle on
        # whether anyone prepared this connectivity)
        raise ApiProblem(
            409,
            "level-not-prepared",
            f"the content mesh {content.id!r} has {fine.n_vertices} vertices and is mixed "
            "on a coarse level of its family that has not been prepared yet; create a "
            "prototype set with these meshes (POST /v1/prototype-sets) or run a line-up "
            "with them, and retry when that job has succeeded",
            hint="POST /v1/prototype-sets",
            mesh_id=content.id,
        )
    nl = level.coarse.n_vertices if level is not None else n
    shared = body.method == "spectral-shared"
    # each mesh needs the modes of its own band only (a prepared prototype's k = 100
    # serves the paper's content band); the shared basis carries both bands
    kc = max(1, body.weights.content(nl).k) if not shared else _needed_modes(body, nl)
    ks = max(1, body.weights.style(nl).k)
    top = max(1, multilevel.head_top(body.weights, n)) if level is not None else None
    mc, bc = _basis_or_409(ctx, content, "content", max(kc, body.k or 0), body, level, top)
    if shared:
        ms, bs = ctx.preview.mesh(style.key), bc
        if level is not None:
            ms = level.restrict(ms)
    else:
        ms, bs = _basis_or_409(ctx, style, "style", max(ks, body.k or 0), body, level, top)
    t0 = time.perf_counter()
    P = level.P if level is not None else None
    # a band to the top keeps the fine meshes' detail (multilevel.lift): the remixer
    # adds it back from the fine vertices
    fine_pair = (fine, ctx.preview.mesh(style.key)) if level is not None else None
    V = ctx.preview.remixer(mc, bc, ms, bs, P, fine_pair).mix(body.weights)
    disp = np.linalg.norm(V - fine.vertices, axis=1) if body.displacement else None
    return V, disp, min(bc.k, bs.k), (time.perf_counter() - t0) * 1000.0


@router.post(
    "/preview",
    response_model=PreviewResponse,
    summary="Real-time re-mix from cached bases (no queue)",
    dependencies=[JsonBody],
    responses={
        200: {
            "description": "The mixed vertex positions (JSON, or raw float32 with "
            "Accept: application/octet-stream).",
            "headers": {"Server-Timing": {"schema": {"type": "string"},
                                          "description": "mix;dur=<ms>, total;dur=<ms>"}},
            "content": {"application/octet-stream": {"schema": {"type": "string",
                                                                "format": "binary"}}},
        },
        **problem_responses(400, 401, 404, 409, 413, 415, 422),
    },
)
async def preview(
    body: PreviewRequest, request: Request, tenant: Tenant, ctx: Ctx
) -> Response | PreviewResponse:
    t0 = time.perf_counter()
    content = resolve_mesh(ctx.jobs, tenant, body.content)
    style = resolve_mesh(ctx.jobs, tenant, body.style)
    check_same_topology(content, "content", {"style mesh": style})
    # in the thread pool: a cold basis is read from the store, and BLAS releases the GIL
    V, disp, k, mix_ms = await run_in_threadpool(_compute, ctx, content, style, body)
    total_ms = (time.perf_counter() - t0) * 1000.0
    timing = f"mix;dur={mix_ms:.2f}, total;dur={total_ms:.2f}"
    if "application/octet-stream" in request.headers.get("accept", ""):
        return Response(
            np.ascontiguousarray(V, dtype="<f4").tobytes(),
            media_type="application/octet-stream",
            headers={"Server-Timing": timing, "X-Vertex-Count": str(V.shape[0]),
                     "X-Basis-K": str(k)},
        )
    out = PreviewResponse(
        n_vertices=int(V.shape[0]),
        positions=_b64(V),
        displacement=_b64(disp) if disp is not None else None,
        displacement_max=float(disp.max()) if disp is not None and disp.size else None,
        k=k,
        server_ms=round(total_ms, 3),
    )
    return Response(
        out.model_dump_json(), media_type="application/json", headers={"Server-Timing": timing}
    )
