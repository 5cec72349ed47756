"""``/v1/meshes``: upload, list, get, download, delete.

Uploads are content-addressed: the id is derived from the tenant and the parsed
geometry (:func:`jobs.store.mesh_id_for` of ``Mesh.geometry_hash``), so the same
file uploaded twice is one mesh. The first upload answers **201 Created**, a repeat
**200 OK** with the same body.

Parsing never resolves a glTF's external buffer/image URIs (``lineup.meshio`` refuses
them with ``external-reference``), so an upload cannot make the server read its own
files or the network.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, File, Form, Query, Request, Response, UploadFile
from fastapi.concurrency import run_in_threadpool

from jobs.catalog import add_prepared
from jobs.contract import BasisParams, FitJobParams
from jobs.recovery import delete_witness
from jobs.store import BUILTIN_SET, BUILTIN_TENANT
from jobs.uploads import prepare_mesh, repair_report_max_faces, storage_budget
from lineup.cad import (
    ANGULAR_RANGE,
    DEFAULT_ANGULAR_TOLERANCE,
    DEFAULT_RELATIVE_TOLERANCE,
    MAX_RELATIVE_TOLERANCE,
    MIN_RELATIVE_TOLERANCE,
    CadParams,
    sniff_cad,
)
from lineup.errors import MeshError
from lineup.meshio import READ_FORMATS, MeshLimits, export_mesh, ingest_mesh
from service.api.builtin import ensure_builtin_once
from service.api.common import (
    DataLossHeader,
    load_record_mesh,
    mesh_public,
    resolve_mesh,
    resolve_set,
)
from service.api.deps import Ctx, Tenant
from service.api.submit import JOB_POST, Submit
from service.api.validation import check_k, spectrum_size
from service.core.downloads import content_disposition
from service.core.problems import ApiProblem, problem_responses
from service.models import BasisCreate, FitCreate, JobPublic, MeshList, MeshPublic

#: Uploads larger than this are parsed in a memory-capped child process.
ISOLATE_UPLOADS_ABOVE = 4 * 2**20
#: ... and so are uploads whose parse is estimated (from the header counts; glTF through
#: its node instances) above this, however small the file (~100k vertices)
ISOLATE_ESTIMATE_ABOVE = 32 * 2**20
#: The upload's repair report costs about 0.5 KB per face. Where the parse child does
#: an upload's per-mesh work (jobs.uploads; the store is one it can open), the report
#: is made up to what half the child's memory cap pays for (2.1 M faces at the default
#: 2 GiB); where this process does it itself (a file parsed here, or a store only it
#: can reach: in-memory), only up to this many faces (a 300-instance GLB of 3.6M faces
#: took the API to 2 GB, past the bound of 4 x the upload + 200 MB). A larger mesh is
#: stored with no report; the fit or stylization that repairs it reports it.
REPAIR_REPORT_MAX_FACES = 250_000


router = APIRouter(prefix="/v1/meshes", tags=["meshes"])

_CONTENT_TYPES = {
    "model/gltf-binary": "glb",
    "model/gltf+json": "gltf",
    "model/obj": "obj",
    "model/stl": "stl",
    "application/sla": "stl",
    "model/x-ply": "ply",
    "application/x-ply": "ply",
    "model/ply": "ply",
    "application/off": "off",
    "model/step": "step",
    "application/step": "step",
    "model/iges": "iges",
    "application/iges": "iges",
}
_DOWNLOAD_TYPES = {
    "glb": "model/gltf-binary",
    "obj": "model/obj",
    "ply": "application/octet-stream",
    "off": "text/plain",
    "stl": "model/stl",
}


def detect_format(filename: str | None, content_type: str | None, head: bytes) -> str:
    """Mesh format from the file name, else its Content-Type, else its first bytes.

    STEP and IGES content is recognised first, whatever the name says (their headers
    are unambiguous: a STEP named ``car.obj`` is still read as STEP); a file *named*
    .step that is not STEP is refused by :mod:`lineup.cad` with ``cad-unreadable``.
    """
    cad = sniff_cad(head)
    if cad is not None:
        return cad
    if filename and "." in filename:
        ext = filename.rsplit(".", 1)[1].lower()
        if ext in READ_FORMATS:
            return ext
        raise MeshError(
            f"unsupported file extension '.{ext}'; supported: {', '.join(READ_FORMATS)}",
            code="unsupported-format",
        )
    ct = (content_type or "").split(";", 1)[0].strip().lower()
    if ct in _CONTENT_TYPES:
        return _CONTENT_TYPES[ct]
    h = head[:256]
    if h.startswith(b"glTF"):
        return "glb"
    if h.startswith(b"ply"):
        return "ply"
    if h.lstrip().startswith(b"OFF"):
        return "off"
    if h.lstrip().startswith(b"{"):
        return "gltf"
    if b"\nv " in b"\n" + h or b"\nf " in b"\n" + h:
        return "obj"
    raise MeshError(
        "cannot tell the mesh format: give the file a name with an extension "
        f"({', '.join(READ_FORMATS)}) or a format field",
        code="unsupported-format",
    )


async def _require_multipart(request: Request) -> None:
    ctype = request.headers.get("content-type", "")
    if not ctype.lower().startswith("multipart/form-data"):
        raise ApiProblem(
            415,
            "unsupported-media-type",
            "upload the mesh as multipart/form-data with the file in the field 'file' "
            f"(got {ctype or 'no Content-Type'})",
        )


@router.post(
    "",
    status_code=201,
    response_model=MeshPublic,
    summary="Upload a mesh (OBJ, PLY, STL, OFF, GLB, glTF with embedded buffers) or a CAD "
    "model (STEP, IGES: tessellated)",
    dependencies=[Depends(_require_multipart)],
    responses={
        201: {"description": "Uploaded: a new mesh (Location: /v1/meshes/{id})."},
        200: {"description": "This tenant uploaded the same mesh before: the existing record.",
              "model": MeshPublic},
        # 503: cad-busy (every CAD tessellation slot of this process taken; Retry-After)
        **problem_responses(400, 401, 413, 415, 422, 429, 503),
    },
)
async def upload_mesh(
    request: Request,
    response: Response,
    tenant: Tenant,
    ctx: Ctx,
    file: Annotated[UploadFile, File(description="The mesh file.")],
    name: Annotated[str | None, Form(max_length=128, description="Label (default: file stem).")]
    = None,
    format: Annotated[
        Literal["obj", "ply", "stl", "off", "glb", "gltf", "step", "stp", "iges", "igs"] | None,
        Form(description="Format, when the file name has no extension."),
    ] = None,
    cad_tolerance: Annotated[
        float | None,
        Form(gt=0, description="STEP/IGES: chordal tolerance (largest distance of a triangle "
             "from the surface) in mm; default: cad_relative_tolerance x the bounding-box "
             "diagonal."),
    ] = None,
    cad_relative_tolerance: Annotated[
        float,
        Form(ge=MIN_RELATIVE_TOLERANCE, le=MAX_RELATIVE_TOLERANCE,
             description="STEP/IGES: chordal tolerance as a fraction of the diagonal."),
    ] = DEFAULT_RELATIVE_TOLERANCE,
    cad_angular_tolerance: Annotated[
        float,
        Form(ge=ANGULAR_RANGE[0], le=ANGULAR_RANGE[1],
             description="STEP/IGES: angular tolerance in radians."),
    ] = DEFAULT_ANGULAR_TOLERANCE,
) -> MeshPublic:
    """STEP and IGES are tessellated with OpenCASCADE (in a memory-capped child process)
    under the ``cad_*`` tolerances; the record's ``cad_report`` says into how many
    triangles, from how many solids and faces, and in which unit the file was. The
    mesh is stored as uploaded; its ``repair`` says what a fit or a stylization will
    repair (coincident vertices, zero-area, sliver and duplicate faces, orientation)."""
    settings = ctx.settings
    data = await file.read(settings.max_upload_bytes + 1)
    if len(data) > settings.max_upload_bytes:
        raise ApiProblem(
            413,
            "file-too-large",
            f"the file is larger than the limit of {settings.max_upload_bytes} bytes",
            limit=settings.max_upload_bytes,
        )
    ft = format or detect_format(file.filename, file.content_type, data[:256])
    label = (name or _stem(file.filename) or "mesh").strip()[:128] or "mesh"
    # counted from headers/JSON before anything is built; files above 4 MB, or whose
    # counts estimate a parse above 32 MiB, parsed and validated in a child with a capped
    # address space (lineup.meshio)
    limits = MeshLimits(max_vertices=settings.max_vertices, max_faces=settings.max_faces,
                        max_memory_bytes=settings.max_mesh_memory_bytes,
                        isolate_above_bytes=ISOLATE_UPLOADS_ABOVE,
                        isolate_estimate_above_bytes=ISOLATE_ESTIMATE_ABOVE)
    cad = CadParams(cad_tolerance, cad_relative_tolerance, cad_angular_tolerance)
    # the record and the blob are made where the mesh is parsed (jobs.uploads): a file
    # parsed in the capped child is hashed, reported (topology, repair: the mesh as
    # uploaded -- vertex order is the correspondence -- is what is stored), encoded and
    # stored there, and only its record comes back; the blob is written only if the
    # tenant's storage budget, read here first, has room for it
    budget = await run_in_threadpool(storage_budget, ctx.jobs, tenant, settings)
    location = ctx.store.location
    finish = partial(prepare_mesh, tenant=tenant, name=label, store=ctx.store, budget=budget,
                     repair_max_faces=REPAIR_REPORT_MAX_FACES)
    in_child = partial(prepare_mesh, tenant=tenant, name=label, store=location or ctx.store,
                       budget=budget,
                       repair_max_faces=repair_report_max_faces(limits.parse_memory_bytes))
    prepared = await run_in_threadpool(ingest_mesh, data, ft, name=label, limits=limits,
                                       cad=cad, finish=finish, child_finish=in_child,
                                       finish_in_child=location is not None)
    # SET NX decides who created the record, so concurrent identical uploads get one
    # 201; the quotas are checked again with the creation
    stored, created = await run_in_threadpool(add_prepared, ctx.jobs, ctx.store, prepared,
                                              quota=settings, budget=budget)
    if not created:
        response.status_code = 200
    response.headers["Location"] = f"/v1/meshes/{stored.id}"
    return mesh_public(stored)


def _stem(filename: str | None) -> str | None:
    if not filename:
        return None
    base = filename.replace("\\", "/").rsplit("/", 1)[-1]
    return base.rsplit(".", 1)[0] if "." in base else base


@router.get(
    "",
    response_model=MeshList,
    summary="List meshes",
    responses=problem_responses(401, 422),
    dependencies=[DataLossHeader],
)
def list_meshes(
    tenant: Tenant,
    ctx: Ctx,
    topology_id: Annotated[str | None, Query(max_length=64, description="Only this topology.")]
    = None,
    builtin: Annotated[bool, Query(description="Include the built-in car meshes.")] = False,
    limit: Annotated[int, Query(ge=1, le=1000)] = 200,
) -> MeshList:
    recs = ctx.jobs.list_meshes(tenant, topology_id, include_builtin=builtin, limit=limit)
    items = [mesh_public(r) for r in recs]
    return MeshList(items=items, count=len(items))


@router.get(
    "/{mesh_id}",
    response_model=MeshPublic,
    summary="Get a mesh's record",
    responses=problem_responses(401, 404, 410),
)
def get_mesh_record(mesh_id: str, tenant: Tenant, ctx: Ctx) -> MeshPublic:
    return mesh_public(resolve_mesh(ctx.jobs, tenant, mesh_id))


@router.get(
    "/{mesh_id}/download",
    summary="Download a mesh (vertex order exactly as uploaded)",
    response_class=Response,
    responses={
        200: {
            "description": "The mesh file.",
            "content": {ct: {"schema": {"type": "string", "format": "binary"}}
                        for ct in sorted(set(_DOWNLOAD_TYPES.values()))},
        },
        **problem_responses(401, 404, 410, 422),
    },
)
def download_mesh(
    mesh_id: str,
    tenant: Tenant,
    ctx: Ctx,
    format: Annotated[Literal["glb", "obj", "ply", "off", "stl"], Query()] = "glb",
) -> Response:
    rec = resolve_mesh(ctx.jobs, tenant, mesh_id)
    mesh = load_record_mesh(ctx.store, rec)
    data = export_mesh(mesh, format)
    return Response(
        data,
        media_type=_DOWNLOAD_TYPES[format],
        headers={"Content-Disposition": content_disposition(f"{_safe(rec.name)}.{format}")},
    )


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)[:64] or "mesh"


@router.delete(
    "/{mesh_id}",
    status_code=204,
    summary="Delete a mesh from this tenant's catalogue",
    response_class=Response,
    responses=problem_responses(401, 403, 404, 410),
)
def delete_mesh(mesh_id: str, tenant: Tenant, ctx: Ctx) -> Response:
    rec = resolve_mesh(ctx.jobs, tenant, mesh_id)
    if rec.tenant == BUILTIN_TENANT:
        raise ApiProblem(403, "builtin-read-only", "built-in meshes cannot be deleted")
    ctx.jobs.delete_mesh(rec.id, tenant)
    delete_witness(ctx.store, ctx.jobs.ns, tenant, "meshes", rec.id)
    return Response(status_code=204)


@router.post("/{mesh_id}/basis", summary="Compute (or reuse) a mesh's eigenbasis",
             **JOB_POST)
def create_basis(
    mesh_id: str, body: BasisCreate, tenant: Tenant, ctx: Ctx, submit: Submit
) -> JobPublic:
    rec = resolve_mesh(ctx.jobs, tenant, mesh_id)
    check_k(body.k, spectrum_size(rec))
    job = submit(
        kind="basis", inputs={"mesh": rec.key},
        params=BasisParams.from_fields(body, mesh_id=rec.id),
        body=body.model_dump(mode="json"),
    )
    return submit.public(job)


@router.post("/{mesh_id}/fit", summary="Fit a prototype set's connectivity onto a mesh",
             **JOB_POST)
def create_fit(
    mesh_id: str, body: FitCreate, tenant: Tenant, ctx: Ctx, submit: Submit
) -> JobPublic:
    """The job's result is a new mesh (``result.extra.mesh_id``, with ``fitted_from`` and
    the quality report) that has the template's connectivity; a fit that is clearly bad
    fails the job with ``fit-quality-too-low`` and the report. Cached by (input geometry,
    template, prior, parameters)."""
    rec = resolve_mesh(ctx.jobs, tenant, mesh_id)
    if body.prototype_set == BUILTIN_SET:
        ensure_builtin_once(ctx)
    pset = resolve_set(ctx.jobs, tenant, body.prototype_set)
    template = body.template or next(iter(pset.member_keys))
    if template not in pset.member_keys:
        raise ApiProblem(
            422, "invalid-template", f"prototype set {body.prototype_set!r} has no member "
            f"{template!r}; members: {', '.join(pset.member_keys)}",
        )
    n_template = ctx.jobs.get_mesh(pset.members[template], tenant)
    # JSON's NaN / Infinity literals parse to floats: refuse them here, not in the worker
    odd = [i for i, pt in (body.landmarks or {}).items() if not all(map(math.isfinite, pt))]
    if odd:
        raise ApiProblem(422, "invalid-landmarks", f"landmark {odd[0]}'s point must be three "
                         "finite numbers (not NaN or Infinity)")
    if body.landmarks and n_template is not None:
        bad = [i for i in body.landmarks if not 0 <= i < n_template.n_vertices]
        if bad:
            raise ApiProblem(422, "invalid-landmarks", f"landmark vertex {bad[0]} is not a "
                             f"vertex of {template!r} (0..{n_template.n_vertices - 1})")
    params = FitJobParams.from_fields(body, mesh_id=rec.id, template=template)
    inputs = {"mesh": rec.key, "template": pset.member_keys[template],
              "prototypes": dict(pset.member_keys)}
    job = submit(kind="fit", inputs=inputs, params=params, body=body.model_dump(mode="json"))
    return submit.public(job)
