"""The typed job contract between the API, which builds job records, and the worker,
which runs them: per kind, the pydantic model of its *params* (the normalized
parameters a record stores) and of its *result*, plus one :class:`RouteInfo`.

==================  ==============================  ===============================
kind                params                          result
==================  ==============================  ===============================
``lineup``          :class:`LineupParams`           :class:`SpectralResult`
``mix``             :class:`MixParams`              :class:`SpectralResult`
``basis``           :class:`BasisParams`            :class:`BasisResult`
``prototype-set``   :class:`PrototypeSetParams`     :class:`PrototypeSetResult`
``fit``             :class:`FitJobParams`           :class:`FitJobResult`
``stylization``     :class:`StylizationParams`      :class:`StylizationResult`
==================  ==============================  ===============================

A record's ``inputs`` hold artifact-store keys (:func:`lineup.store.mesh_key`):
``lineup`` ``style``, ``prototypes`` {name: key}; ``mix`` ``content``, ``style``;
``basis`` ``mesh``; ``prototype-set`` ``members`` {name: key}; ``fit`` ``mesh``,
``template``, ``prototypes`` {name: key}; ``stylization`` ``content`` {name: key},
``style`` (key or None).

The API's request models derive from the *options* models here, so a field is
declared once and the OpenAPI document comes from it. Renamed keys are accepted as
deprecated aliases (:class:`ContractModel`), in requests and in records written before
the rename. Test-only kinds (:mod:`.testing`) are known only
where a test setting registers them (:func:`job_kinds`).

Only pydantic and torch-free library models are imported: the API validates every
kind, stylization included, without torch.
"""

from __future__ import annotations

from typing import Any, Literal, get_args

from jobs.contract.base import ContractModel, RouteInfo
from jobs.contract.fit import FitJobParams, FitJobResult, FitOptions
from jobs.contract.spectral import (
    FIT_DOC,
    WEIGHTS_DOC,
    Artifacts,
    BasisCacheUse,
    BasisJobOptions,
    BasisOptions,
    BasisParams,
    BasisResult,
    BasisSummary,
    Eigensolver,
    FitMode,
    LineupOptions,
    LineupParams,
    MixParams,
    PrototypeSetParams,
    PrototypeSetResult,
    SpectralOptions,
    SpectralResult,
)
from jobs.contract.stylization import (
    StylizationParams,
    StylizationResult,
    StylizeSettings,
    settings_class,
)
from jobs.contract.testing import TEST_PARAMS_OF_KIND, SleepParams, SleepResult
from lineup.errors import LineupInputError

#: The public job kinds (the API's schema; docs/glossary.md, *kind*).
JobKind = Literal["lineup", "mix", "basis", "prototype-set", "stylization", "fit"]
JOB_KINDS: tuple[str, ...] = get_args(JobKind)

PARAMS_OF_KIND: dict[str, type[ContractModel]] = {
    "lineup": LineupParams,
    "mix": MixParams,
    "basis": BasisParams,
    "prototype-set": PrototypeSetParams,
    "stylization": StylizationParams,
    "fit": FitJobParams,
}
RESULT_OF_KIND: dict[str, type[ContractModel]] = {
    "lineup": SpectralResult,
    "mix": SpectralResult,
    "basis": BasisResult,
    "prototype-set": PrototypeSetResult,
    "stylization": StylizationResult,
    "fit": FitJobResult,
}


def job_kinds(test_tasks: bool = False) -> dict[str, type[ContractModel]]:
    """``kind -> params model`` of the kinds this deployment runs: the public ones,
    plus the test-only ones where ``test_tasks`` (``Settings.enable_test_tasks``)."""
    return {**PARAMS_OF_KIND, **TEST_PARAMS_OF_KIND} if test_tasks else dict(PARAMS_OF_KIND)


def check_kind(kind: str, test_tasks: bool = False) -> None:
    """Refuse a kind this deployment does not run (``unknown-kind``, an input error)."""
    if kind not in job_kinds(test_tasks):
        raise LineupInputError(f"unknown job kind {kind!r}", code="unknown-kind")


def parse_params(kind: str, params: dict[str, Any], test_tasks: bool = False) -> ContractModel:
    """A record's params as its kind's model (a ``ValidationError`` when they do not fit)."""
    check_kind(kind, test_tasks)
    return job_kinds(test_tasks)[kind].model_validate(params)


__all__ = [
    "FIT_DOC", "JOB_KINDS", "PARAMS_OF_KIND", "RESULT_OF_KIND", "TEST_PARAMS_OF_KIND",
    "WEIGHTS_DOC", "Artifacts", "BasisCacheUse", "BasisJobOptions",
    "BasisOptions", "BasisParams", "BasisResult", "BasisSummary", "ContractModel",
    "Eigensolver", "FitJobParams", "FitJobResult", "FitMode", "FitOptions", "JobKind",
    "LineupOptions", "LineupParams", "MixParams", "PrototypeSetParams", "PrototypeSetResult",
    "RouteInfo", "SleepParams", "SleepResult", "SpectralOptions", "SpectralResult",
    "StylizationParams",
    "StylizationResult", "StylizeSettings", "check_kind", "job_kinds", "parse_params",
    "settings_class",
]
