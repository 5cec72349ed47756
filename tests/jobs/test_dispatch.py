"""The computation cache key: what makes two requests the same computation."""

from __future__ import annotations

import pytest

from jobs import dispatch
from jobs.dispatch import cache_key

A, B, C = "meshes/aaaa.npz", "meshes/bbbb.npz", "meshes/cccc.npz"


def _lineup(weights: dict | None = None, protos: dict | None = None, **p: object) -> str:
    params = {"method": "spectral", **p}
    if weights is not None:
        params["weights"] = weights
    return cache_key("lineup", params, {"style": A, "prototypes": protos or {"x": B, "y": C}})


def test_equal_requests_share_a_key() -> None:
    assert _lineup() == _lineup()
    # parameter order and int/float spelling do not matter
    assert cache_key("mix", {"a": 1, "b": 2.0}, {"content": A, "style": B}) == cache_key(
        "mix", {"b": 2, "a": 1.0}, {"content": A, "style": B}
    )


def test_default_weights_written_out_are_the_default() -> None:
    from lineup.spectral.weights import MixWeights

    explicit = MixWeights().model_dump(mode="json")
    assert _lineup() == _lineup({}) == _lineup(explicit)
    assert _lineup({"content_band": [0, 50]}) != _lineup()


def test_anything_that_changes_the_result_changes_the_key() -> None:
    base = _lineup()
    assert _lineup(method="mean") != base
    assert _lineup(protos={"x": B, "y": A}) != base          # other geometry
    assert _lineup(protos={"y": C, "x": B}) != base          # other order: other layout
    assert _lineup(protos={"x": B, "z": C}) != base          # other member name
    assert cache_key("mix", {}, {"content": A, "style": B}) != cache_key(
        "mix", {}, {"content": B, "style": A}
    )
    assert cache_key("basis", {"k": 10}, {"mesh": A}) != cache_key("basis", {"k": 11}, {"mesh": A})


def test_code_version_is_part_of_the_key(monkeypatch: pytest.MonkeyPatch) -> None:
    before = _lineup()
    monkeypatch.setattr(dispatch, "JOBS_VERSION", "999")
    assert _lineup() != before


def test_invalid_weights_still_hash() -> None:
    # the job then fails with an input problem; the key must not raise at submit time
    assert _lineup({"content_band": [50, 10]}) != _lineup()
