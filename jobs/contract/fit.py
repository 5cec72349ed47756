"""The ``fit`` kind: a prototype set's connectivity fitted onto a mesh (docs/fit.md)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from jobs.contract.base import ContractModel
from jobs.contract.spectral import Artifacts
from lineup.fit.frame import Axis, Unit
from lineup.fit.pipeline import FitParams


class FitOptions(ContractModel):
    """What a caller says about the input mesh (the request's and the record's fields;
    a subset of :class:`lineup.fit.pipeline.FitParams`, the rest stays at its default)."""

    up_axis: Axis = Field("auto", description="The input's up axis, e.g. 'z' or '-y'.")
    forward_axis: Axis = Field("auto", description="The input's forward (front) axis.")
    unit: Unit = Field("auto", description="The input's length unit.")
    landmarks: dict[int, tuple[float, float, float]] | None = Field(
        None, max_length=200,
        description="Template vertex index -> point in the mesh's own coordinates.")

    def fit_params(self) -> FitParams:
        """The library's parameters of these options."""
        return FitParams.model_validate(self.model_dump(include=set(FitOptions.model_fields)))


class FitJobParams(FitOptions):
    """A fit job: the options and what the API resolved."""

    mesh_id: str | None = Field(None, description="The mesh fitted onto.")
    prototype_set: str = Field("builtin", description="The set whose connectivity is used.")
    template: str | None = Field(None, description="The member whose faces the result gets.")


class FitJobResult(Artifacts):
    """The fitted mesh: a new catalogue mesh, its report, whether the fit was cached."""

    mesh_id: str
    report: dict[str, Any]
    fit_cache: Literal["hit", "miss"]
