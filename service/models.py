"""Request (``...Create``) and response (``...Public``) models of the HTTP API.

A job request is its kind's *options* from :mod:`jobs.contract` (declared there once,
shared with the job record the worker reads) plus what names the inputs (mesh ids,
a prototype set). Requests forbid unknown fields (a typo such as ``"wieghts"`` is a 422 naming the
field, not silently ignored). Every model carries an example, which ends up in the
OpenAPI document (``openapi/openapi.json``) and in schemathesis' test cases.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any, ClassVar, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationInfo,
    ValidatorFunctionWrapHandler,
    field_validator,
)

from jobs.contract import (
    WEIGHTS_DOC,
    BasisJobOptions,
    ContractModel,
    FitOptions,
    LineupOptions,
    SpectralOptions,
    StylizeSettings,
    settings_class,
)
from jobs.views import JOB_ID_EXAMPLE, JobPublic
from lineup.meshio.repair import RepairReport
from lineup.neural.params import StylizeParams
from lineup.neural.styles import StylizeMethod
from lineup.spectral.laplacian import LaplacianKind, MassKind
from lineup.spectral.mixing import SpectralMethod
from lineup.spectral.weights import MixWeights

MESH_ID_EXAMPLE = "m_3f2a9c0d41b7e85a6c21"
MESH_ID_EXAMPLE_2 = "m_0a1b2c3d4e5f60718293"
TOPOLOGY_EXAMPLE = "t0f3c9a1b2d4e5f60718"


_ID = {"min_length": 1, "max_length": 64, "pattern": r"^[A-Za-z0-9_\-]+$"}


class _Request(ContractModel):
    """A request body: unknown fields are a 422; renamed fields still accepted."""


class _JobRequest(_Request):
    callback_url: str | None = Field(
        None,
        description="A one-off webhook for this job: POSTed (signed, Standard Webhooks) when "
        "the job ends, like a webhook subscribed to job.succeeded/failed/canceled. Must "
        "resolve to an allowed network (LINEUP_WEBHOOK_ALLOWED_NETWORKS; default: public "
        "addresses only). The 202 answer holds its secret, callback_secret, once.",
        examples=["https://plm.example.com/hooks/lineup"],
    )


# ------------------------------------------------------------------ meshes


class MeshPublic(BaseModel):
    """An uploaded (or built-in) mesh and what we found out about it."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "id": MESH_ID_EXAMPLE,
                    "name": "sedan",
                    "n_vertices": 6146,
                    "n_faces": 12288,
                    "topology_id": TOPOLOGY_EXAMPLE,
                    "bounds": [[-2.2, 0.0, -0.9], [2.2, 1.4, 0.9]],
                    "watertight": True,
                    "components": 1,
                    "boundary_edges": 0,
                    "non_manifold_edges": 0,
                    "unreferenced_vertices": 0,
                    "builtin": False,
                    "created_at": "2026-01-01T12:00:00Z",
                    "links": {
                        "self": f"/v1/meshes/{MESH_ID_EXAMPLE}",
                        "download": f"/v1/meshes/{MESH_ID_EXAMPLE}/download?format=glb",
                    },
                }
            ]
        }
    )

    id: str = Field(description="Content-addressed id: the same file uploaded twice has one id.")
    name: str
    n_vertices: int
    n_faces: int
    topology_id: str = Field(description="Meshes with equal topology ids can be mixed.")
    bounds: list[list[float]] = Field(
        description="Bounding box [[xmin, ymin, zmin], [xmax, ymax, zmax]]."
    )
    watertight: bool
    components: int
    boundary_edges: int
    non_manifold_edges: int
    unreferenced_vertices: int
    builtin: bool = Field(description="Part of the built-in car family (read-only).")
    created_at: datetime
    fitted_from: str | None = Field(
        None, description="A fitted mesh: the id of the mesh it was fitted onto.")
    fit_report: dict[str, Any] | None = Field(
        None, description="A fitted mesh: the fit's quality report (docs/fit.md).")
    cad_report: dict[str, Any] | None = Field(
        None, description="A mesh tessellated from STEP / IGES: format, file unit, solids, "
        "shells, faces, the tolerances used, triangles and vertices (docs/fit.md, CAD in).")
    repair: RepairReport | None = Field(
        None, description="What the input stage found on this mesh (docs/fit.md, Repair on "
        "the way in): welded vertices, degenerate / sliver / duplicate faces, unreferenced "
        "vertices, faces to flip, components and watertightness before and after, a "
        "one-line summary. `applied` is false: the mesh is stored as uploaded (its vertex "
        "order kept for prototype sets and `fit: never`); a fit or a stylization applies "
        "this repair when it uses the mesh.")
    links: dict[str, str]


class MeshList(BaseModel):
    items: list[MeshPublic]
    count: int


# ------------------------------------------------------------------ prototype sets


class PrototypeSetCreate(_Request):
    """A named family of meshes with one connectivity; its bases are computed once."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [{"name": "my-family", "members": [MESH_ID_EXAMPLE, MESH_ID_EXAMPLE_2]}]
        },
    )
    renamed: ClassVar[dict[str, str]] = {"meshes": "members"}

    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_\-]*$")
    members: list[str] = Field(min_length=1, max_length=32,
                               description="Mesh ids of the members (one topology).")


class PrototypeMember(BaseModel):
    name: str
    mesh_id: str


class PrototypeSetPublic(BaseModel):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "name": "builtin",
                    "builtin": True,
                    "topology_id": TOPOLOGY_EXAMPLE,
                    "members": [{"name": "sedan", "mesh_id": MESH_ID_EXAMPLE}],
                    "basis_status": "ready",
                    "basis_job_id": JOB_ID_EXAMPLE,
                    "basis_k": 300,
                    "created_at": "2026-01-01T12:00:00Z",
                    "links": {"self": "/v1/prototype-sets/builtin"},
                }
            ]
        }
    )

    name: str
    builtin: bool
    topology_id: str
    members: list[PrototypeMember]
    basis_status: str = Field(description="pending | queued | running | ready | failed")
    basis_job_id: str | None
    basis_k: int | None
    created_at: datetime
    links: dict[str, str]


class PrototypeSetCreated(BaseModel):
    """The new set and the job that computes its bases."""

    prototype_set: PrototypeSetPublic
    job: JobPublic


class PrototypeSetList(BaseModel):
    items: list[PrototypeSetPublic]
    count: int


# ------------------------------------------------------------------ jobs: requests


class LineupCreate(_JobRequest, LineupOptions):
    """One style mesh applied to every prototype of a set (the paper's portfolio)."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {"style": MESH_ID_EXAMPLE, "prototype_set": "builtin", "method": "spectral"},
                {
                    "style": MESH_ID_EXAMPLE,
                    "prototypes": [MESH_ID_EXAMPLE_2],
                    "weights": {"content_band": [0, 60], "style_band": [60, None], "ramp": 10},
                    "method": "spectral-shared",
                    "route": "auto",
                    "route_tolerance": 1e-4,
                },
            ]
        },
    )

    style: str = Field(description="Mesh id of the style car.", **_ID)
    prototypes: list[str] | None = Field(
        None, min_length=1, max_length=32, description="Mesh ids; instead of prototype_set."
    )
    prototype_set: str | None = Field(
        None, max_length=64, description='Name of a prototype set (default "builtin").'
    )


class MixCreate(_JobRequest, SpectralOptions):
    """One content mesh, one style mesh, same connectivity."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {"content": MESH_ID_EXAMPLE, "style": MESH_ID_EXAMPLE_2, "method": "spectral"}
            ]
        },
    )

    content: str = Field(**_ID)
    style: str = Field(**_ID)


class FitCreate(_JobRequest, FitOptions):
    """Fit a prototype set's connectivity onto a mesh of any connectivity (docs/fit.md)."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [
            {"prototype_set": "builtin"},
            {"prototype_set": "builtin", "template": "sedan", "up_axis": "z", "unit": "mm"},
        ]},
    )

    prototype_set: str = Field("builtin", max_length=64,
                               description="The family whose connectivity and prior are used.")
    template: str | None = Field(None, max_length=128,
                                 description="Member whose faces the result gets (default: "
                                 "the set's first member).")


class BasisCreate(_JobRequest, BasisJobOptions):
    """Compute (or reuse) the first k eigenpairs of a mesh's Laplacian."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [
            {"k": 300, "laplacian": "cotangent", "mass": "voronoi"},
            {"k": 300, "eigensolver": "eigsh", "level": "fine"},
        ]},
    )


class StylizationCreate(_JobRequest):
    """Stylization of one or several meshes, each result on that mesh's own vertices.

    ``method``: ``neural`` (MeshNet Gram-matrix style transfer, any style; the loss
    weights come from ``overrides.preset``, ``balanced`` unless given) or ``cubic``
    (cubic stylization, Liu & Jacobson 2019; the cube style only).
    """

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {"content": MESH_ID_EXAMPLE, "style": "cube"},
                {
                    "content": [MESH_ID_EXAMPLE, MESH_ID_EXAMPLE_2],
                    "style": "icosahedron",
                    "overrides": {"preset": "paper", "iterations": 200, "layer": "L3",
                                  "target_faces": 2000},
                },
                {"content": MESH_ID_EXAMPLE, "style": "cube", "method": "cubic",
                 "overrides": {"cubeness": 0.4}},
            ]
        },
    )

    content: str | list[str] = Field(
        description="One mesh id, or several (-> a line-up GLB with one member each)."
    )
    style: str = Field(
        description="cube | octahedron | decahedron | icosahedron, or a mesh id (method "
        "cubic: cube only).", max_length=64,
    )
    method: StylizeMethod = Field(
        "neural", description="neural (MeshNet Gram-matrix style transfer) or cubic "
        "(cubic stylization, Liu & Jacobson 2019)")
    overrides: StylizeSettings = Field(
        default_factory=StylizeParams, validate_default=True,
        description="The method's settings that differ from its defaults: method neural, "
        "StylizeParams (preset balanced|paper, iterations, layer, style_weight, lr, "
        "target_faces, ...); method cubic, CubicParams (cubeness, iterations, ...). "
        "Unknown fields are a 422 invalid-overrides.",
    )

    @field_validator("overrides", mode="wrap")
    @classmethod
    def _overrides_of_the_method(
        cls, value: Any, handler: ValidatorFunctionWrapHandler, info: ValidationInfo
    ) -> StylizeSettings:
        """Validate ``overrides`` with the settings model of ``method`` (given before it):
        the two models share field names (``iterations``), so the union alone cannot."""
        if isinstance(value, BaseModel):  # the default, or a model built in Python
            value = value.model_dump(include=value.model_fields_set)
        if not isinstance(value, dict):
            return handler(value)  # the union's own type error
        return settings_class(info.data.get("method", "neural")).model_validate(value)


# ------------------------------------------------------------------ jobs: responses


class JobList(BaseModel):
    items: list[JobPublic]
    count: int


# ------------------------------------------------------------------ preview


class PreviewRequest(_Request):
    """Re-mix from cached bases, synchronously (the studio's sliders)."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "content": MESH_ID_EXAMPLE,
                    "style": MESH_ID_EXAMPLE_2,
                    "weights": {
                        "content_band": [0, 40], "style_band": [40, None], "style_gain": 1.5
                    },
                    "displacement": True,
                }
            ]
        },
    )

    content: str = Field(**_ID)
    style: str = Field(**_ID)
    weights: MixWeights = Field(default_factory=MixWeights, description=WEIGHTS_DOC)
    method: SpectralMethod = Field(
        "spectral", description="spectral: each mesh in its own basis; spectral-shared: the "
        "style projected on the content's basis (only the content basis is needed); "
        "spectral-combinatorial: the family's graph-Laplacian basis (laplacian is ignored).",
    )
    k: int | None = Field(
        None, ge=1, le=5000, description="Use at least this many modes (default: what each "
        "mesh's band needs: the content band's end for the content, the style band's for "
        "the style; both for spectral-shared, whose one basis carries both).",
    )
    laplacian: LaplacianKind = "cotangent"
    mass: MassKind = "voronoi"
    displacement: bool = Field(
        False, description="Also return |mixed - content| per vertex (for a heat map)."
    )


class PreviewResponse(BaseModel):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "n_vertices": 3,
                    "encoding": "base64-float32-le",
                    "positions": "AACAPwAAAEAAAEBAAACAQAAAoEAAAMBAAADgQAAAAEEAABBB",
                    "displacement": None,
                    "displacement_max": None,
                    "k": 300,
                    "server_ms": 4.2,
                    "route": "exact",
                    "reason": "cached",
                }
            ]
        }
    )

    n_vertices: int
    encoding: Literal["base64-float32-le"] = Field(
        "base64-float32-le",
        description="positions: base64 of n*3 little-endian float32 (x0,y0,z0,x1,...), in "
        "the content mesh's vertex order; feed it to a three.js BufferAttribute.",
    )
    positions: str
    displacement: str | None = Field(
        None, description="base64 of n little-endian float32 |mixed - content| values."
    )
    displacement_max: float | None = None
    k: int = Field(description="Basis size used.")
    server_ms: float = Field(description="Server time of the re-mix (also in Server-Timing).")
    route: Literal["exact"] = Field(
        "exact", description="The route of the preview: always exact, from cached bases "
        "that cover the bands (route auto's first choice; a band no cached basis covers "
        "is a 409 bases-not-cached, never a filter).")
    reason: Literal["cached"] = Field(
        "cached", description="Why: the cached bases cover the bands (as route info's reason).")


# ------------------------------------------------------------------ operations


class Health(BaseModel):
    status: Literal["ok"] = "ok"


class Readiness(BaseModel):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [{"status": "ready", "checks": {"redis": True, "store": True}}]
        }
    )

    status: Literal["ready", "unavailable"]
    checks: dict[str, bool]
    epoch: str | None = Field(
        None, description="Id of the Redis data epoch (a new one when Redis lost its data).")
    redis_data_lost_at: str | None = Field(
        None, description="When the service noticed that Redis had lost its data (ISO "
        "8601); null if it never did.")
    threads: dict[str, Any] | None = Field(
        None, description="The thread policy: `api`, this API process's (usable `cores` "
        "from the affinity and the cgroup quota, `reserved`, `jobs_at_once`, `threads` per "
        "job, `source` policy or override, the BLAS / OpenMP `pools` and `torch` as set), "
        "and `worker`, what a worker of LINEUP_WORKER_CONCURRENCY processes on this "
        "machine sets in each pool process.")


JobPublic.model_rebuild()
PrototypeSetCreated.model_rebuild()
