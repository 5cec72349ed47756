"""The committed ``openapi/openapi.json`` is the app's document, and it is complete."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
SPEC = REPO / "openapi" / "openapi.json"


def _exporter() -> Any:
    spec = importlib.util.spec_from_file_location("export_openapi",
                                                  REPO / "scripts" / "export_openapi.py")
    mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


@pytest.fixture(scope="module")
def committed() -> dict[str, Any]:
    return json.loads(SPEC.read_text())


def test_committed_spec_has_not_drifted() -> None:
    exp = _exporter()
    fresh = exp.render(exp.build_spec())
    assert SPEC.read_text() == fresh, (
        "openapi/openapi.json is out of date: run `python scripts/export_openapi.py`"
    )


def test_every_error_response_is_problem_json(committed) -> None:
    n = 0
    for path, item in committed["paths"].items():
        for method, op in item.items():
            for status, resp in op["responses"].items():
                if status.startswith(("4", "5")):
                    n += 1
                    assert list(resp["content"]) == ["application/problem+json"], (path, method)
                    assert resp["content"]["application/problem+json"]["schema"] == {
                        "$ref": "#/components/schemas/Problem"}
    assert n > 40
    problem = committed["components"]["schemas"]["Problem"]
    assert set(problem["required"]) == {"type", "title", "status", "detail", "code"}
    assert "HTTPValidationError" not in committed["components"]["schemas"]


def test_every_v1_operation_needs_the_api_key_and_documents_401(committed) -> None:
    assert committed["components"]["securitySchemes"]["ApiKey"]["scheme"] == "bearer"
    for path, item in committed["paths"].items():
        for method, op in item.items():
            if path.startswith("/v1/"):
                assert op.get("security") == [{"ApiKey": []}], (method, path)
                assert "401" in op["responses"], (method, path)


def test_every_model_has_an_example_and_job_posts_are_202(committed) -> None:
    schemas = committed["components"]["schemas"]
    for name in ("MeshPublic", "PrototypeSetPublic", "PrototypeSetCreate", "LineupCreate",
                 "MixCreate", "BasisCreate", "StylizationCreate", "JobPublic", "PreviewRequest",
                 "PreviewResponse", "Readiness", "Problem"):
        assert schemas[name].get("examples"), name
    for path in ("/v1/lineups", "/v1/mixes", "/v1/stylizations", "/v1/meshes/{mesh_id}/basis",
                 "/v1/prototype-sets"):
        responses = committed["paths"][path]["post"]["responses"]
        assert "202" in responses and "Location" in responses["202"]["headers"], path
    assert set(schemas["StylizeParams"]["properties"]) >= {"iterations", "layer", "style_weight"}


def test_examples_validate_against_their_models() -> None:
    """The examples shown in the document are accepted by the request models."""
    from service import models

    for cls in (models.LineupCreate, models.MixCreate, models.BasisCreate,
                models.StylizationCreate, models.PrototypeSetCreate, models.PreviewRequest,
                models.MeshPublic, models.JobPublic, models.PreviewResponse,
                models.PrototypeSetPublic):
        for ex in cls.model_config["json_schema_extra"]["examples"]:
            cls.model_validate(ex)
