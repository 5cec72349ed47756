"""The typed job contract (jobs.contract): renamed keys, the registry, the route info.

No Redis, no worker: the models alone.
"""

from __future__ import annotations

import warnings

import pytest
from pydantic import ValidationError

from jobs import contract
from jobs.dispatch import cache_key
from lineup.errors import LineupInputError


def test_every_public_kind_has_params_and_a_result() -> None:
    assert set(contract.PARAMS_OF_KIND) == set(contract.JOB_KINDS) == set(
        contract.RESULT_OF_KIND)
    assert "sleep" not in contract.JOB_KINDS
    # a record's sparse params are enough: every field has a default
    for kind, model in contract.PARAMS_OF_KIND.items():
        assert model.model_validate({}), kind


def test_test_kinds_exist_only_where_registered() -> None:
    assert "sleep" not in contract.job_kinds()
    assert contract.job_kinds(test_tasks=True)["sleep"] is contract.SleepParams
    with pytest.raises(LineupInputError) as exc:
        contract.check_kind("sleep")
    assert exc.value.code == "unknown-kind"
    contract.check_kind("sleep", test_tasks=True)


@pytest.mark.parametrize(("model", "old", "new", "value"), [
    (contract.LineupParams, "solver", "route", "exact"),
    (contract.MixParams, "solver", "route", "fast"),
    (contract.RouteInfo, "tolerance", "route_tolerance", 1e-4),
])
def test_a_renamed_key_is_a_deprecated_alias(model, old, new, value) -> None:
    base = {"route": "fast"} if model is contract.RouteInfo else {}
    with pytest.warns(DeprecationWarning, match=f"'{old}' is deprecated; use '{new}'"):
        got = model.model_validate({**base, old: value})
    assert getattr(got, new) == value and old not in got.model_dump()
    with pytest.raises(ValidationError, match="not both"):
        model.model_validate({**base, old: value, new: value})


def test_the_schema_lists_an_alias_as_deprecated() -> None:
    props = contract.SpectralOptions.model_json_schema()["properties"]
    assert props["solver"]["deprecated"] is True and "route" in props["solver"]["description"]
    assert props["solver"]["enum"] == props["route"]["enum"]
    assert "deprecated" not in props["route"]
    # a response (serialization) schema has no aliases: they are input only
    assert "solver" not in contract.SpectralOptions.model_json_schema(
        mode="serialization")["properties"]


def test_old_and_new_spellings_hash_alike() -> None:
    inputs = {"content": "meshes/a.npz", "style": "meshes/b.npz"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        old = cache_key("mix", {"solver": "exact"}, inputs)
    assert old == cache_key("mix", {"route": "exact", "weights": {}}, inputs)
    assert old != cache_key("mix", {"route": "fast"}, inputs)


def test_stylization_params_keep_only_the_settings_given() -> None:
    from lineup.neural.params import StylizeParams

    settings = StylizeParams.model_validate({"preset": "paper", "iterations": 20})
    assert settings.style_weight == 0.01  # the preset filled in ...
    params = contract.StylizationParams.of("cube", "neural", {"a": "m_1"}, settings)
    # ... but only what the caller set is stored, flat beside style and method
    assert params.model_dump() == {"style": "cube", "method": "neural",
                                   "content_meshes": {"a": "m_1"}, "preset": "paper",
                                   "iterations": 20}
    again = contract.StylizationParams.model_validate(params.model_dump())
    assert again.settings() == settings
    with pytest.raises(ValidationError, match="layer"):
        contract.StylizationParams.model_validate({"method": "cubic", "layer": "L2"})


def test_route_info_reads_the_librarys_info() -> None:
    info = {"route": "fast", "error_estimate": 2e-5, "tolerance": 1e-4, "degree": 40,
            "error_estimate_abs": 1e-4, "solver": "auto"}
    assert contract.RouteInfo.from_info(info).public() == {
        "route": "fast", "error_estimate": 2e-5, "route_tolerance": 1e-4, "degree": 40}
    assert contract.RouteInfo.from_info({}) is None
    both = {"route": "exact", "tolerance": 1.0, "route_tolerance": 2.0}
    assert contract.RouteInfo.from_info(both).route_tolerance == 2.0


def test_lineup_materials_default_to_the_prototypes_and_refuse_other_values() -> None:
    from pydantic import ValidationError

    from jobs.contract import LineupParams

    assert LineupParams().materials == "prototype"
    assert LineupParams.model_validate({"materials": "style"}).materials == "style"
    with pytest.raises(ValidationError):
        LineupParams.model_validate({"materials": "paint"})
