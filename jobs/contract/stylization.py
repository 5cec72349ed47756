"""The ``stylization`` kind: neural (MeshNet Gram matrices) or cubic stylization.

The method's settings are :class:`lineup.neural.params.StylizeParams` (neural) or
:class:`lineup.cubic.CubicParams` (cubic); neither module imports torch, so the API
validates a request without it. A job record keeps only the settings the caller
gave, flat beside ``style``, ``method`` and ``content_meshes`` (the presets' values
may change with the network's weights version, and the record's shape is what
``GET /v1/jobs/{id}`` has always shown as ``params``).
"""

from __future__ import annotations

from typing import Any

from pydantic import ConfigDict, Field, PrivateAttr, model_validator

from jobs.contract.base import ContractModel
from jobs.contract.spectral import Artifacts
from lineup.cubic import CubicParams
from lineup.neural.params import StylizeParams
from lineup.neural.styles import StylizeMethod

StylizeSettings = StylizeParams | CubicParams


def settings_class(method: str) -> type[StylizeParams] | type[CubicParams]:
    """The settings model of a stylization method."""
    return CubicParams if method == "cubic" else StylizeParams


class StylizationParams(ContractModel):
    """A stylization job. Its extra keys are the method's settings the caller gave,
    validated with the record (:meth:`settings` returns them typed)."""

    model_config = ConfigDict(extra="allow")

    style: str = Field("cube", description="A built-in style's name, or mesh (the "
                       "input's style key).")
    method: StylizeMethod = "neural"
    content_meshes: dict[str, str] = Field(
        default_factory=dict, description="Member name -> mesh id (what each result is "
        "shown over).")

    _settings: StylizeSettings = PrivateAttr()

    @model_validator(mode="after")
    def _validate_settings(self) -> StylizationParams:
        self._settings = settings_class(self.method).model_validate(self.model_extra or {})
        return self

    @classmethod
    def of(cls, style: str, method: str, content_meshes: dict[str, str],
           settings: StylizeSettings) -> StylizationParams:
        """The params of a request: only the settings the caller set are kept."""
        given = settings.model_dump(mode="json", include=settings.model_fields_set)
        return cls(style=style, method=method, content_meshes=content_meshes, **given)

    def settings(self) -> StylizeSettings:
        """The method's settings (defaults filled in)."""
        return self._settings


class StylizationResult(Artifacts):
    """Each member's quality metrics, the loss (neural) or energy (cubic) curves."""

    metrics: dict[str, dict[str, Any]]
    losses: str = Field(description="Store key of losses.json: member -> curve.")
    losses_png: str | None = Field(None, description="Store key of the first member's "
                                   "curve as a plot.")
