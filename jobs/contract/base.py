"""What every model of the job contract shares: renamed keys, and the route info.

:class:`ContractModel` is the base of every params, options and result model. Its one
mechanism is :attr:`ContractModel.renamed`: an old JSON key and its new name
(``{"solver": "route"}``). The old key keeps working for one release (0.2.x): it is
mapped to the new one before validation -- in a request body and in a job record
written before the rename alike -- with a :class:`DeprecationWarning`, and the
validation schema (the OpenAPI document) lists it as a ``deprecated`` property, so
the document only grows. Giving both spellings is a 422, not a silent choice.
"""

from __future__ import annotations

import warnings
from typing import Any, ClassVar, Self

from pydantic import BaseModel, ConfigDict, Field, GetJsonSchemaHandler, model_validator
from pydantic.json_schema import JsonSchemaValue
from pydantic_core import CoreSchema

#: what a deprecated alias's schema does not copy from its new field's
_NOT_COPIED = ("title", "description", "default")


class ContractModel(BaseModel):
    """A model of the job contract: typed fields, renamed keys still accepted."""

    model_config = ConfigDict(extra="forbid")

    #: ``old key -> new name`` of this model (merged with its bases'): accepted with a
    #: DeprecationWarning for one release, documented as deprecated in the schema
    renamed: ClassVar[dict[str, str]] = {}

    @classmethod
    def renames(cls) -> dict[str, str]:
        """Every ``old -> new`` key of this model and its bases."""
        out: dict[str, str] = {}
        for base in reversed(cls.__mro__):
            out.update(getattr(base, "renamed", None) or {})
        return out

    @classmethod
    def from_fields(cls, source: BaseModel, **more: Any) -> Self:
        """This model from the fields of ``source`` it also declares, plus ``more``: a
        job's params from its request body and what the API resolved."""
        shared = set(cls.model_fields) & set(type(source).model_fields)
        return cls.model_validate({**source.model_dump(include=shared), **more})

    @model_validator(mode="before")
    @classmethod
    def _map_renamed_keys(cls, data: Any) -> Any:
        renames = cls.renames()
        if not isinstance(data, dict) or not renames.keys() & data.keys():
            return data
        data = dict(data)
        for old, new in renames.items():
            if old not in data:
                continue
            if new in data:
                raise ValueError(f"give {new!r} or its deprecated alias {old!r}, not both")
            warnings.warn(f"{cls.__name__}: {old!r} is deprecated; use {new!r}",
                          DeprecationWarning, stacklevel=2)
            data[new] = data.pop(old)
        return data

    @classmethod
    def __get_pydantic_json_schema__(
        cls, core_schema: CoreSchema, handler: GetJsonSchemaHandler
    ) -> JsonSchemaValue:
        schema = handler(core_schema)
        renames = cls.renames()
        if handler.mode != "validation" or not renames:
            return schema
        target = handler.resolve_ref_schema(schema)
        props = target.get("properties", {})
        required = target.get("required", [])
        for old, new in renames.items():
            if new not in props:
                continue
            alias = {k: v for k, v in props[new].items() if k not in _NOT_COPIED}
            props[old] = {
                **alias, "title": old.replace("_", " ").title(), "deprecated": True,
                "description": f"Deprecated alias of `{new}` (accepted in 0.2.x): use `{new}`.",
            }
            if new in required:  # either spelling satisfies it
                required.remove(new)
                target.setdefault("anyOf", []).extend(
                    [{"required": [new]}, {"required": [old]}])
        if "required" in target and not required:
            del target["required"]
        return schema


class RouteInfo(ContractModel):
    """How a line-up or mix reached its answer (docs/glossary.md, *route info*).

    Read from the library's info (:func:`lineup.spectral.mixing.mix`,
    ``return_info=True``, and each line-up member's extras), which has more keys than
    a result reports: the rest is dropped.
    """

    model_config = ConfigDict(extra="ignore")
    renamed: ClassVar[dict[str, str]] = {"tolerance": "route_tolerance"}

    route: str = Field(description="exact (eigenbases), fast (Chebyshev filters) or mean "
                       "(the vertex average, no spectrum).")
    reason: str | None = Field(
        None, description="Why this route: cached (auto found an exact basis covering the "
        "band in the cache), estimate (the fast route's estimate met the tolerance), "
        "estimate-above-tolerance (it did not: solved exactly), exact-unaffordable, ramp, "
        "few-modes (the band needs no filter) or requested.")
    error_estimate: float | None = Field(
        None, description="The fast route's estimated area-RMS deviation from the exact "
        "route, a fraction of the bounding-box diagonal (0 for exact).")
    route_tolerance: float | None = Field(
        None, description="The largest estimate route auto accepted from the fast route.")
    degree: int | None = Field(None, description="The fast route's polynomial degree.")
    filter: str | None = Field(None, description="The fast route's filter kind.")
    cut_exact: bool | None = Field(
        None, description="The band's upper cut eigenvalue was found exactly.")
    exact_unavailable: bool | None = Field(
        None, description="auto kept the fast route because the exact one is unaffordable.")
    fast_rejected: dict[str, Any] | None = Field(
        None, description="auto tried the fast route and rejected it: its degree and "
        "estimate.")
    level: dict[str, Any] | None = Field(
        None, description="A large family mixed on a coarse level: which one.")

    @classmethod
    def from_info(cls, info: dict[str, Any] | None) -> RouteInfo | None:
        """The route info of a library info dict (``None`` when it names no route)."""
        if not info or "route" not in info:
            return None
        if "route_tolerance" in info:  # a library that writes both spellings
            info = {k: v for k, v in info.items() if k != "tolerance"}
        with warnings.catch_warnings():  # the library's own key, not a caller's
            warnings.simplefilter("ignore", DeprecationWarning)
            return cls.model_validate(info)

    def public(self) -> dict[str, Any]:
        """The JSON form a result stores: the fields that apply (no nulls)."""
        return self.model_dump(mode="json", exclude_none=True)
