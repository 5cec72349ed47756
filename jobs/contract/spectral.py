"""The spectral kinds: ``lineup``, ``mix``, ``basis``, ``prototype-set``.

Each kind has *options* (what a caller chooses: the request body's fields and the
job record's alike), *params* (the options plus what the API resolved: mesh ids,
the set's name; what the record stores and the worker reads) and a *result*.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

from pydantic import Field, model_validator

from jobs.contract.base import ContractModel, RouteInfo
from lineup.spectral.laplacian import LaplacianKind, MassKind
from lineup.spectral.mixing import AUTO_TOLERANCE, BASIS_OF_METHOD, Method, Route
from lineup.spectral.weights import MixWeights
from lineup.surface import MaterialsSource

FitMode = Literal["auto", "never"]
Eigensolver = Literal["auto", "eigsh", "dense"]

WEIGHTS_DOC = (
    "Frequency bands and gains (lineup.spectral.weights.MixWeights); the default is the "
    "paper's split: content = modes [0, 100), style = modes [100, 3000)."
)
FIT_DOC = ("A style of another connectivity: auto = fit the family's connectivity onto it "
           "first (a stage of this job); never = 422 topology-mismatch.")
ROUTE_DOC = (
    "auto: the fast route when its a-posteriori estimate of the area-RMS deviation from "
    "the exact route is within route_tolerance of the bbox diagonal, else exact (the "
    "job's result says which ran, with the estimate, in its route_info); exact: "
    "eigenbases; fast: Chebyshev filters for the style band's upper cut."
)


class SpectralOptions(ContractModel):
    """What a line-up and a mix share: weights, method, route, fit."""

    renamed: ClassVar[dict[str, str]] = {"solver": "route"}

    weights: MixWeights = Field(default_factory=MixWeights, description=WEIGHTS_DOC)
    method: Method = "spectral"
    route: Route = Field("auto", description=ROUTE_DOC)
    route_tolerance: float = Field(
        AUTO_TOLERANCE, gt=0, le=0.1, allow_inf_nan=False,
        description="Route auto: the largest estimated deviation of the fast route "
        "(a fraction of the bbox diagonal) it accepts.")
    fit: FitMode = Field("auto", description=FIT_DOC)


class LineupOptions(SpectralOptions):
    """What a line-up adds to the shared spectral options."""

    materials: MaterialsSource = Field(
        "prototype", description="What the members wear: their prototype's UVs and "
        "materials, or the style car's (same connectivity, so its UVs fit every member; "
        "a fitted style wears the template's).")


class LineupParams(LineupOptions):
    """A line-up job: one style onto every prototype."""

    prototype_set: str | None = Field(None, description="The set's name; None: ad-hoc "
                                      "prototypes.")
    style_mesh: str | None = Field(None, description="Mesh id of the style.")
    prototype_meshes: dict[str, str] = Field(
        default_factory=dict, description="Member name -> mesh id, in line-up order.")
    displacement_colors: bool = Field(
        False, description="Colour each member's vertices by their displacement.")


class MixParams(SpectralOptions):
    """A mix job: one content, one style."""

    basis: str | None = Field(
        None, description="Derived from method (lineup.spectral.mixing.BASIS_OF_METHOD); "
        "kept in the record for readers of old records.")
    content_mesh: str | None = Field(None, description="Mesh id of the content.")
    style_mesh: str | None = Field(None, description="Mesh id of the style.")

    @model_validator(mode="after")
    def _derive_basis(self) -> MixParams:
        self.basis = BASIS_OF_METHOD[self.method]
        return self


class BasisOptions(ContractModel):
    """How a basis is computed (a basis job, a prototype set's bases)."""

    laplacian: LaplacianKind = "cotangent"
    mass: MassKind = "voronoi"
    eigensolver: Eigensolver = Field(
        "auto", description="auto: dense for small meshes, else eigsh; eigsh: shift-invert "
        "Lanczos; dense: LAPACK on the whole matrix.")


class BasisJobOptions(BasisOptions):
    """A basis job's options (``POST /v1/meshes/{id}/basis``)."""

    k: int = Field(300, ge=1, le=5000, description="Number of eigenpairs (capped at n).")
    level: Literal["auto", "fine"] = Field(
        "auto",
        description="auto: for a mesh above 20000 vertices with a coarse level, the basis "
        "of the level that line-ups and previews whose bands end at band_top run on (what "
        "POST /v1/preview reads; the result's basis.level); fine: the mesh itself.",
    )
    band_top: int | None = Field(
        None, ge=1, le=100_000, description="With level auto: the highest mode of the bands "
        "the basis serves (of a band to the top: its lower edge, the only modes it reads), "
        "which picks the coarse level (default k). A preview's 409 bases-not-cached gives "
        "the whole request in its basis_request.",
    )


class BasisParams(BasisJobOptions):
    """A basis job."""

    mesh_id: str | None = Field(None, description="The mesh's id (its key is the input).")


class PrototypeSetParams(BasisOptions):
    """A prototype set's bases: every member's, ``k`` modes (``None``: the server's
    ``prototype_basis_k``)."""

    set: str | None = Field(None, description="The set's name.")
    owner: str | None = Field(None, description="The set's tenant (default: the job's).")
    k: int | None = Field(None, ge=1, le=5000)


# ------------------------------------------------------------------ results


class BasisCacheUse(ContractModel):
    """How many bases a job read from the cache, and how many it computed."""

    hits: int = 0
    misses: int = 0


class Artifacts(ContractModel):
    """Every succeeded job's files: the whole result and each member (store keys)."""

    glb: str
    members: dict[str, str] = Field(default_factory=dict)


class SpectralResult(Artifacts):
    """A line-up's or mix's result."""

    basis_cache: BasisCacheUse
    route_info: RouteInfo | None = None
    fit_report: dict[str, Any] | None = Field(
        None, description="The style was fitted first (fit auto): the fit's report.")
    weights_clamped: dict[str, list[int]] | None = Field(
        None, description="Bands whose upper end lay past the spectrum, as they were used "
        "({\"style_band\": [60, 6082]}; MixWeights.clamped); absent when none was.")


class BasisSummary(ContractModel):
    """One computed (or cached) basis."""

    key: str
    k: int
    n: int
    laplacian: str
    mass: str
    eigensolver: str = Field("", description="The eigensolver that computed it.")
    solver: str = Field("", description="Deprecated: the same as eigensolver (0.2.x).")
    seconds: float = 0.0
    eigenvalues_head: list[float] = Field(default_factory=list)
    level: dict[str, Any] | None = None

    @classmethod
    def of(cls, basis: Any, level: dict[str, Any] | None = None) -> BasisSummary:
        """The summary of a :class:`lineup.spectral.basis.Basis`."""
        used = str(getattr(basis, "solver", "") or "")
        return cls(
            key=basis.key, k=int(basis.k), n=int(basis.n), laplacian=basis.laplacian,
            mass=basis.mass_kind, eigensolver=used, solver=used,
            seconds=float(getattr(basis, "seconds", 0.0)),
            eigenvalues_head=[float(x) for x in basis.eigenvalues[:10]], level=level,
        )


class BasisResult(ContractModel):
    basis: BasisSummary
    basis_cache: BasisCacheUse


class PrototypeSetResult(ContractModel):
    bases: dict[str, BasisSummary]
    basis_cache: BasisCacheUse
